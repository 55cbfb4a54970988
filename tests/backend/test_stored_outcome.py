"""The stored solve outcome is the one source of truth (issue 13, done-when test).

Every solve option combination (method × lift × corrections × fit-board) is solved over the API
and over the CLI; every export format, the report and ``/transform`` must agree with what the
solve stored: to 1e-12 mm where the format prints that many digits (json, yaml-opencv, csv,
matrix, /transform), else to the format's printed precision (ros2: 1e-9 m; conventions: 1e-6
mm; the report: its 4–6 decimals). An accepted calibration's exports are byte-identical after a
restart (a new app on the same data dir).

Kept fast: one small simulated session (364×272 px, paper stations) analysed once per lift and
board fit and reused (memoised ``analyse_station``: solving, verifying, storing and exporting
run for real; the analysis has its own tests), read from its bundle once. Over the API one
session is re-solved with every combination; a session can be accepted once, so ``/transform``
and the restart use two accepted sessions: uncorrected (the rigid cam2tool) and with both
corrections (the affine map), on different methods, lifts and board fits.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import re
from datetime import UTC, datetime, timedelta

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import Settings
from calib_core import exports as exports_module
from calib_core import pipeline
from calib_core import report as report_module
from calib_core.exports import EXPORT_FORMATS, RIGID_ONLY_FORMATS
from calib_core.formats import bundle_to_zip_bytes, write_bundle
from calib_core.options import LIFTS, METHODS
from calib_core.outcome import verification_from_dict
from calib_core.report import _matrix_table, _verdict, find_chromium
from calib_core.simulate import RigConfig, simulate_session
from calib_core.transforms import nearest_rotation, quat_from_rotation

# corrections: off, both on, and each alone for one method/lift pair (4 settings in all)
CORRECTIONS = ((False, False), (True, True))
COMBOS = [
    {"method": m, "lift": lift, "correct_sensor_scale": c[0], "correct_axes": c[1],
     "fit_board": f}
    for m, lift, c, f in itertools.product(METHODS, LIFTS, CORRECTIONS, (False, True))
] + [
    {"method": "lsq", "lift": "plane", "correct_sensor_scale": True, "correct_axes": False,
     "fit_board": False},
    {"method": "lsq", "lift": "plane", "correct_sensor_scale": False, "correct_axes": True,
     "fit_board": False},
]
TOL = 1e-12


@pytest.fixture(scope="module")
def analysed_once():
    """``analyse_station`` once per (station data, board, lift, fit) and ``read_bundle`` once
    per path: the tests here are about what is stored and exported, not about analysis."""
    from backend import analysis
    from calib_core import formats

    real, real_read = pipeline.analyse_station, formats.read_bundle
    seen: dict = {}

    def analyse(station, board, *, lift="plane", fit_board=False):
        key = (station.name, tuple(np.asarray(station.tcp, float).tolist()),
               hashlib.blake2b(np.ascontiguousarray(station.cloud).tobytes()).hexdigest(),
               json.dumps(board.to_dict(), sort_keys=True), lift, fit_board)
        if key not in seen:
            seen[key] = real(station, board, lift=lift, fit_board=fit_board)
        return seen[key]

    def read(path, **kw):
        key = ("bundle", str(path))
        if key not in seen:
            seen[key] = real_read(path, **kw)
        return seen[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pipeline, "analyse_station", analyse)
        mp.setattr(analysis, "analyse_station", analyse)
        mp.setattr(formats, "read_bundle", read)
        yield


@pytest.fixture(scope="module")
def small_session():
    # a 300 ppm sensor scale and 0.2° out-of-square Y: the corrections have something to do
    cfg = RigConfig(width=364, height=272, fx=700.0, fy=700.0, sensor_scale_ppm=300.0,
                    squareness_deg=0.2)
    session, truth = simulate_session(13, config=cfg)
    # the nearest lift at this resolution misses 0.2 mm: a loose tolerance lets every combo
    # be accepted (the figures are what is compared, not the verdict)
    session.meta.update({"tolerance_mm": 5.0, "robot_id": "r1", "camera_id": "c1",
                         "operator": "test"})
    return session, truth


def _flags(o: dict) -> list[str]:
    out = ["--method", o["method"], "--lift", o["lift"]]
    out += [f"--{k.replace('_', '-')}" for k in ("correct_sensor_scale", "correct_axes",
                                                  "fit_board") if o[k]]
    return out


def _corrected(result: dict) -> bool:
    return not np.array_equal(result["camera_to_commanded"], result["cam2tool"])


def _close(a, b, tol: float = TOL) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and float(np.abs(a - b).max(initial=0.0)) <= tol


def check_exports(texts: dict[str, str | int], result: dict, verification: dict | None,
                  *, solved_at: float | None = None) -> None:
    """Every format in ``texts`` (text, or the refusal's HTTP status) against the stored
    ``result`` / ``verification`` dicts."""
    M = np.asarray(result["cam2tool"], float)
    C = np.asarray(result["camera_to_commanded"], float)
    corrected = _corrected(result)
    opts = result["options"]
    d = json.loads(texts["json"])
    assert d["method"] == result["method"] and d["lift"] == opts["lift"]
    assert d["corrections"] == opts["corrections"]
    assert _close(d["cam2tool"], M) and _close(d["camera_to_commanded"], C)
    assert _close(d["translation_mm"], M[:3, 3])
    if solved_at is not None:  # dated by the solve, not by the download
        assert d["created"] == datetime.fromtimestamp(solved_at, UTC).isoformat(
            timespec="seconds")
    v = verification_from_dict(verification)
    assert (d["verification"] is None) == (v is None)
    if v is not None:
        assert d["verification"]["max_mm"] == v.max_mm
        assert _close([p["error_mm"] for p in d["verification"]["points"]],
                      [p.error_mm for p in v.points])
    fs = cv2.FileStorage(texts["yaml-opencv"], cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    assert _close(fs.getNode("cam2tool").mat(), M)
    assert fs.getNode("method").string() == result["method"]
    if corrected:
        assert _close(fs.getNode("camera_to_commanded").mat(), C)
    else:
        assert fs.getNode("camera_to_commanded").empty()
    rows = list(csv.DictReader(io.StringIO(texts["csv"])))
    assert len(rows) == len(v.points)
    for row, p in zip(rows, v.points, strict=True):
        assert (row["station"], row["corner"]) == (p.station, p.label)
        assert _close([float(row[f"error_{a}_mm"]) for a in "xyz"], p.error_mm)
    if corrected:  # rigid-only formats cannot carry the affine map: refused, never wrong
        assert all(texts[f] == 422 for f in RIGID_ONLY_FORMATS), texts
        return
    assert _close(np.loadtxt(io.StringIO(texts["matrix"])), M)
    q = quat_from_rotation(nearest_rotation(M[:3, :3]))
    ros = dict(re.findall(r"--(\w+) (-?[\d.]+)", texts["ros2"].splitlines()[2]))
    assert _close([float(ros[k]) for k in ("x", "y", "z")], M[:3, 3] / 1e3, 5e-10)
    assert _close([float(ros[k]) for k in ("qw", "qx", "qy", "qz")], q, 5e-13)
    conv = dict(line.split(" = ", 1) for line in texts["conventions"].splitlines()
                if " = " in line and not line.startswith("#"))
    assert _close([float(x) for x in conv["translation_mm"].split("#")[0].split()],
                  M[:3, 3], 5e-7)
    assert _close([float(x) for x in conv["quaternion_wxyz"].split("#")[0].split()], q, 5e-13)


def _api_exports(client, url: str) -> dict[str, str | int]:
    out = {}
    for fmt in EXPORT_FORMATS:
        r = client.get(url, params={"format": fmt})
        if r.status_code == 422:
            assert r.json()["code"] == "affine_not_exportable", r.text
            out[fmt] = 422
        else:
            assert r.status_code == 200, (fmt, r.text)
            out[fmt] = r.text
    return out


def _import(client, bundle: bytes) -> str:
    r = client.post("/api/v1/bundles", content=bundle,
                    headers={"content-type": "application/zip"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _solve_verify(client, sid: str, opts: dict) -> dict:
    r = client.post(f"/api/v1/sessions/{sid}/solve", json=opts)
    assert r.status_code == 200, (opts, r.text)
    r = client.post(f"/api/v1/sessions/{sid}/verify")
    assert r.status_code == 200, r.text
    s = r.json()  # the session as stored, with the verification
    result = s["result"]
    assert result["options"]["solve_options"] == opts
    assert result["method"] == opts["method"] and result["options"]["lift"] == opts["lift"]
    assert (result["options"]["corrections"] is not None) == (
        opts["correct_sensor_scale"] or opts["correct_axes"])
    return s


@pytest.fixture(scope="module")
def api(tmp_path_factory, small_session, analysed_once):
    session, _ = small_session
    settings = Settings(data_dir=tmp_path_factory.mktemp("data"), source="upload",
                        viewer=False, analysis_timeout_s=None)
    return settings, bundle_to_zip_bytes(session)


def test_every_option_combination_over_the_api(api):
    settings, bundle = api
    with TestClient(create_app(settings)) as client:
        sid = _import(client, bundle)
        for i, opts in enumerate(COMBOS):
            s = _solve_verify(client, sid, opts)
            result, verification = s["result"], s["verification"]["result"]
            texts = _api_exports(client, f"/api/v1/sessions/{sid}/export")
            check_exports(texts, result, verification, solved_at=s["result_info"]["solved_at"])
            if i == len(COMBOS) - 3:  # corrected (a report costs ~1 s; the CLI's: uncorrected)
                html = client.get(f"/api/v1/sessions/{sid}/report").text
                assert _matrix_table(np.asarray(result["cam2tool"], float)) in html
                assert _verdict(verification_from_dict(verification)) in html
        # export answers from the stored outcome only: a redone touch makes it stale
        base = s["touches"]["A"]["base"]
        r = client.put(f"/api/v1/sessions/{sid}/touches/A",
                       json={"base": [base[0] + 0.05, base[1], base[2]]})
        assert r.status_code == 200, r.text
        r = client.get(f"/api/v1/sessions/{sid}/export")
        assert r.status_code == 409 and r.json()["code"] == "result_stale", r.text
        r = client.post("/api/v1/sessions", json={})
        r = client.get(f"/api/v1/sessions/{r.json()['id']}/report")
        assert r.status_code == 409 and r.json()["code"] == "not_solved", r.text


class _Tomorrow(datetime):
    """``datetime`` whose ``now`` is a day ahead: what is dated by "now" changes."""

    @classmethod
    def now(cls, tz=None):
        return datetime.now(tz) + timedelta(days=1)


def _report(client, sid: str) -> dict[str, bytes]:
    out = {"html": client.get(f"/api/v1/sessions/{sid}/report").content}
    if find_chromium() is not None:  # PDF: dated by the acceptance too (CreationDate, ModDate)
        r = client.get(f"/api/v1/sessions/{sid}/report", params={"format": "pdf"})
        assert r.status_code == 200, r.text
        out["pdf"] = r.content
    return out


def test_accepted_calibrations_transform_and_survive_a_restart(api, monkeypatch):
    """Accepted sessions (rigid and affine map): /transform applies the stored map, and after
    a restart, a day later, every export of every accepted calibration and the report (HTML,
    and PDF where Chromium is installed) are byte-identical: dated by the acceptance."""
    settings, bundle = api
    picks = [COMBOS[0], COMBOS[-3]]  # lsq/plane uncorrected; paper/nearest/fit, both on
    assert [(o["correct_sensor_scale"], o["correct_axes"]) for o in picks] == [
        (False, False), (True, True)]
    raw = np.random.default_rng(0).normal(size=(5, 3)) * 50 + [0, 0, 500]  # camera mm
    tcp = [310.0, 205.0, 150.0]
    accepted: dict[int, dict[str, str | int]] = {}
    sessions: dict[str, dict[str, str | int]] = {}
    with TestClient(create_app(settings)) as client:
        for i, opts in enumerate(picks):
            sid = _import(client, bundle)
            s = _solve_verify(client, sid, opts)
            texts = _api_exports(client, f"/api/v1/sessions/{sid}/export")
            r = client.post(f"/api/v1/sessions/{sid}/accept", json={"name": f"pick-{i}"})
            assert r.status_code == 200, r.text
            cal_id = r.json()["calibration"]["id"]
            cal_texts = _api_exports(client, f"/api/v1/calibrations/{cal_id}/export")
            assert cal_texts == texts  # the accepted record exports what the session did
            r = client.post("/api/v1/transform", json={"points": raw.tolist(), "tcp": tcp,
                                                        "calibration_id": cal_id})
            assert r.status_code == 200, r.text
            C = np.asarray(s["result"]["camera_to_commanded"], float)
            assert _corrected(s["result"]) == (opts["correct_sensor_scale"]
                                               or opts["correct_axes"])
            want = np.array([C[:3, :3] @ p + C[:3, 3] + tcp for p in raw])
            assert _close(r.json()["points_base"], want)
            accepted[cal_id] = cal_texts
            sessions[sid] = texts
            if i == 0:
                report_sid, report = sid, _report(client, sid)
                accepted_at = client.get(f"/api/v1/calibrations/{cal_id}").json()["accepted_at"]
    stamp = datetime.fromtimestamp(accepted_at, UTC)
    assert f"report generated {stamp:%Y-%m-%d %H:%M} UTC".encode() in report["html"]
    if "pdf" in report:
        assert f"/CreationDate (D:{stamp:%Y%m%d%H%M%S}+00'00')".encode() in report["pdf"]
    for mod in (report_module, exports_module):  # a day later
        monkeypatch.setattr(mod, "datetime", _Tomorrow)
    with TestClient(create_app(settings)) as client:  # a restart on the same data dir
        for cal_id, texts in accepted.items():
            assert _api_exports(client, f"/api/v1/calibrations/{cal_id}/export") == texts
        for sid, texts in sessions.items():
            assert _api_exports(client, f"/api/v1/sessions/{sid}/export") == texts
        assert _report(client, report_sid) == report
        r = client.post("/api/v1/transform", json={"points": raw.tolist(), "tcp": tcp,
                                                    "calibration_id": cal_id})
        assert _close(r.json()["points_base"], want)


def test_every_option_combination_over_the_cli(tmp_path, small_session, analysed_once,
                                               capsys):
    from cli.main import main

    session, _ = small_session
    bundle = str(write_bundle(session, tmp_path / "bundle"))
    for i, opts in enumerate(COMBOS):
        assert main(["solve", bundle, "--json", *_flags(opts)]) == 0
        stored = json.loads(capsys.readouterr().out)
        assert stored["options"]["solve_options"] == opts
        path = tmp_path / f"result-{i}.json"
        path.write_text(json.dumps(stored))
        texts: dict[str, str | int] = {}
        for fmt in EXPORT_FORMATS:
            code = main(["export", bundle, "--result", str(path), "--format", fmt])
            out, err = capsys.readouterr()
            if code == 2 and "affine camera_to_commanded" in err:
                texts[fmt] = 422
            else:
                assert code == 0, err
                texts[fmt] = out
        check_exports(texts, stored, stored["verification"])
        if i == len(COMBOS) - 3:  # corrections on: the export's own solve gives the same
            assert main(["export", bundle, "--format", "json", *_flags(opts)]) == 0
            d = json.loads(capsys.readouterr().out)
            assert d["cam2tool"] == stored["cam2tool"]
            assert d["camera_to_commanded"] == stored["camera_to_commanded"]
        if i == 0:  # uncorrected (the API's report: corrected)
            out = tmp_path / "report.html"
            assert main(["report", bundle, "--result", str(path), "--out", str(out)]) == 0
            html = out.read_text("utf-8")
            assert _matrix_table(np.asarray(stored["cam2tool"], float)) in html
            assert _verdict(verification_from_dict(stored["verification"])) in html
