"""A touch and a cloud are validated once where they enter the service (issue 13, point 4).

The one point validator and the one cloud validator of ``calib_core.values`` are counted while
a small simulated session enters over HTTP (typed touches, uploaded stations) and as an
imported bundle, then is solved, verified and exported: every touch, TCP and cloud is
validated exactly once (the analysis runs in this process so its checks are counted too).
"""

from __future__ import annotations

from collections import Counter

import pytest

from calib_core import values
from calib_core.formats import bundle_to_zip_bytes, write_npy
from calib_core.formats.images import encode_png

from .conftest import API, make_client, new_session, small_sim_session, upload_station


@pytest.fixture(scope="module")
def small():
    return small_sim_session(5)


@pytest.fixture
def counted(monkeypatch):
    calls: Counter = Counter()
    real_p, real_c = values._validate_point3, values._validate_cloud

    def point(value, name, label):
        calls["point"] += 1
        return real_p(value, name, label)

    def cloud(c, name, label):
        calls["cloud"] += 1
        return real_c(c, name, label)

    monkeypatch.setattr(values, "_validate_point3", point)
    monkeypatch.setattr(values, "_validate_cloud", cloud)
    return calls


def _finish(c, sid: str) -> None:
    for step in ("solve", "verify"):
        r = c.post(f"{API}/sessions/{sid}/{step}")
        assert r.status_code == 200, r.text
    assert c.get(f"{API}/sessions/{sid}/export").status_code == 200


def test_http_touches_and_uploads_are_validated_once(tmp_path, small, counted):
    with make_client(tmp_path, source="upload", analysis_timeout_s=None,
                     upload_parse_timeout_s=None) as c:
        sid = new_session(c, board=small.board.to_dict(), tolerance_mm=5.0)["id"]
        for phase, touches, stations in (
                ("calibration", small.touches, small.stations),
                ("verification", small.verification_touches, small.verification_stations)):
            prefix = "" if phase == "calibration" else "verification/"
            if phase == "verification":
                r = c.post(f"{API}/sessions/{sid}/solve")
                assert r.status_code == 200, r.text
            for t in touches:
                r = c.put(f"{API}/sessions/{sid}/{prefix}touches/{t.corner}",
                          json={"base": t.base.tolist()})
                assert r.status_code == 200, r.text
            for s in stations:
                files = (s.tcp.tolist(), encode_png(s.image), write_npy(s.cloud))
                r = upload_station(c, sid, s.name, files, phase=phase)
                assert r.status_code == 200, r.text
        _finish(c, sid)
    n_touch = len(small.touches) + len(small.verification_touches)
    n_station = len(small.stations) + len(small.verification_stations)
    assert counted == {"point": n_touch + n_station, "cloud": n_station}


def test_an_imported_bundle_is_validated_once(tmp_path, small, counted):
    bundle = bundle_to_zip_bytes(small)
    counted.clear()
    with make_client(tmp_path, source="upload", analysis_timeout_s=None,
                     upload_parse_timeout_s=None) as c:
        r = c.post(f"{API}/bundles", content=bundle,
                   headers={"content-type": "application/zip"})
        assert r.status_code == 201, r.text
        _finish(c, r.json()["id"])
    n_touch = len(small.touches) + len(small.verification_touches)
    n_station = len(small.stations) + len(small.verification_stations)
    assert counted == {"point": n_touch + n_station, "cloud": n_station}
