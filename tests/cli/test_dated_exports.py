"""``gantrycal export`` / ``report`` of a bundle are dated by the session, never by the clock:
the same folder gives the same bytes every run (every export format, the HTML report), also
with the output written into the bundle folder itself (calib_core/formats/bundle_date.py)."""

from __future__ import annotations

import contextlib
import io
import json
import os
from datetime import UTC, datetime

import pytest

from calib_core.exports import EXPORT_FORMATS
from calib_core.formats import write_bundle
from calib_core.simulate import RigConfig, simulate_session
from cli.main import main

STAMP = 1_765_000_000  # 2025-12-06 05:46:40 UTC: the bundle files' time (no meta.created)
DATE = datetime.fromtimestamp(STAMP, UTC)


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    """A simulated bundle (half-size camera: read and analysed fast) with every file dated
    STAMP, and its solve result (``solve --json``)."""
    session, _ = simulate_session(5, config=RigConfig(width=364, height=272, fx=700.0,
                                                      fy=700.0))
    dst = write_bundle(session, tmp_path_factory.mktemp("dated") / "bundle")
    for f in dst.rglob("*"):
        if f.is_file():
            os.utime(f, (STAMP, STAMP))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["solve", str(dst), "--json"]) == 0
    result = dst.parent / "result.json"
    result.write_text(out.getvalue(), encoding="utf-8")
    return dst, result


@pytest.mark.parametrize("fmt", EXPORT_FORMATS)
def test_every_export_format_is_byte_identical_run_after_run(bundle, fmt):
    folder, result = bundle
    out = folder / f"calibration.{fmt}"  # inside the bundle: must not re-date the next run
    runs = []
    for _ in range(2):
        assert main(["export", str(folder), "--result", str(result), "--format", fmt,
                     "--out", str(out)]) == 0
        runs.append(out.read_bytes())
    assert runs[0] == runs[1]
    if fmt == "json":
        assert json.loads(runs[0])["created"] == DATE.isoformat(timespec="seconds")
    if fmt == "yaml-opencv":
        assert DATE.isoformat(timespec="seconds").encode() in runs[0]


def test_the_report_is_byte_identical_and_dated_by_the_session(bundle):
    folder, result = bundle
    out = folder / "report.html"
    runs = []
    for _ in range(2):
        assert main(["report", str(folder), "--result", str(result), "--out", str(out)]) == 0
        runs.append(out.read_bytes())
    assert runs[0] == runs[1]
    assert DATE.strftime("%Y-%m-%d %H:%M UTC").encode() in runs[0]


def test_a_solving_export_is_dated_by_the_session_too(bundle, capsys):
    folder, _ = bundle
    assert main(["export", str(folder), "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["created"] == DATE.isoformat(timespec="seconds")
