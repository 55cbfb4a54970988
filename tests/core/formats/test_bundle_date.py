"""calib_core/formats/bundle_date.py: a bundle's date is meta.created (UTC when zoneless), else
its own files' newest time (folder) or member time (zip), never the clock."""

from __future__ import annotations

import json
import os
import zipfile
from datetime import UTC, datetime

from calib_core.formats.bundle_date import bundle_date

DOC = {"meta": {}, "calibration": {"stations": [{"name": "P0", "image": "cal/P0.png",
                                                 "cloud": "cal/P0.npy"}]}}


def _folder(tmp_path, times: dict[str, int]):
    for rel, t in times.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(DOC) if rel == "session.json" else "x")
        os.utime(p, (t, t))
    return tmp_path


def test_meta_created_wins_and_a_zoneless_time_is_utc(tmp_path):
    meta = {"created": "2026-03-01T08:30:00"}
    assert bundle_date(tmp_path, meta) == datetime(2026, 3, 1, 8, 30, tzinfo=UTC)
    meta = {"created": "2026-03-01T10:30:00.75+02:00"}
    assert bundle_date(tmp_path, meta) == datetime(2026, 3, 1, 8, 30, tzinfo=UTC)


def test_a_folder_is_dated_by_the_newest_file_it_names_only(tmp_path):
    root = _folder(tmp_path, {"session.json": 1_700_000_000, "cal/P0.png": 1_700_000_500,
                              "cal/P0.npy": 1_700_000_100, "report.html": 1_800_000_000})
    want = datetime.fromtimestamp(1_700_000_500, UTC)
    assert bundle_date(root) == want
    assert bundle_date(root / "session.json") == want
    assert bundle_date(tmp_path / "absent") is None


def test_a_zip_is_dated_by_its_members_whatever_its_file_time(tmp_path):
    z = tmp_path / "s.zip"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr(zipfile.ZipInfo("session.json", (2026, 1, 2, 3, 4, 6)), json.dumps(DOC))
        zf.writestr(zipfile.ZipInfo("cal/P0.npy", (2026, 1, 2, 3, 0, 0)), "x")
    os.utime(z, (1_900_000_000, 1_900_000_000))
    assert bundle_date(z) == datetime(2026, 1, 2, 3, 4, 6, tzinfo=UTC)
