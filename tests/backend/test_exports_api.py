"""Export, report and printable-board endpoints over a bundle imported through the API."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import Settings
from calib_core import report as core_report
from calib_core.formats import bundle_to_zip_bytes
from calib_core.simulate import simulate_session


@pytest.fixture()
def client(tmp_path):
    with TestClient(create_app(Settings(data_dir=tmp_path, source="upload"))) as c:
        yield c


def test_export_report_and_board(client, tmp_path):
    session, truth = simulate_session(3)
    r = client.post("/api/v1/bundles", content=bundle_to_zip_bytes(session),
                    headers={"content-type": "application/zip"})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    r = client.get(f"/api/v1/sessions/{sid}/export", params={"format": "yaml-opencv"})
    assert r.status_code == 200
    p = tmp_path / "c.yaml"
    p.write_text(r.text)
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    M = fs.getNode("cam2tool").mat()
    assert np.abs(M[:3, :3] - np.array(truth["cam2tool"])[:3, :3]).max() < 1e-3
    r = client.get(f"/api/v1/sessions/{sid}/export", params={"format": "csv"})
    assert r.status_code == 200 and r.text.count("\n") >= 17
    r = client.get(f"/api/v1/sessions/{sid}/export", params={"format": "bogus"})
    assert r.status_code == 422
    r = client.get(f"/api/v1/sessions/{sid}/report")
    assert r.status_code == 200 and "PASS" in r.text and "http://" not in r.text
    assert client.get("/api/v1/sessions/nope/export").status_code == 404
    r = client.get("/api/v1/board", params={"format": "svg", "paper": "A3"})
    assert r.status_code == 200 and r.text.lstrip().startswith("<")
    assert client.get("/api/v1/board", params={"cols": 1}).status_code == 422


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """(client, session id) of one imported, solved and verified bundle, shared by the
    report tests below: they only read it (one import instead of one per test)."""
    settings = Settings(data_dir=tmp_path_factory.mktemp("reports"), source="upload")
    with TestClient(create_app(settings)) as c:
        session, _ = simulate_session(3)
        r = c.post("/api/v1/bundles", content=bundle_to_zip_bytes(session),
                   headers={"content-type": "application/zip"})
        assert r.status_code == 201, r.text
        yield c, r.json()["id"]


@pytest.mark.skipif(core_report.find_chromium() is None, reason="no Chromium on this machine")
def test_report_as_pdf(solved):
    client, solved_id = solved
    r = client.get(f"/api/v1/sessions/{solved_id}/report", params={"format": "pdf"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/pdf" and r.content.startswith(b"%PDF-")
    assert f"gantrycal-report-{solved_id}.pdf" in r.headers["content-disposition"]
    assert len(r.content) > 10_000


def test_report_pdf_without_chromium_is_503(solved, monkeypatch):
    client, solved_id = solved
    monkeypatch.setattr(core_report, "find_chromium", lambda: None)
    r = client.get(f"/api/v1/sessions/{solved_id}/report", params={"format": "pdf"})
    assert r.status_code == 503
    body = r.json()
    assert body["code"] == "pdf_renderer_missing" and "no Chromium" in body["message"]
    assert "format=html" in body["hint"] and "apt-get install chromium" in body["hint"]
    # the HTML report does not need it
    assert client.get(f"/api/v1/sessions/{solved_id}/report").status_code == 200


def test_report_pdf_render_failure_is_a_specific_500(solved, monkeypatch):
    client, solved_id = solved
    monkeypatch.setenv("GANTRYCAL_CHROMIUM", "/bin/false")  # runs, writes no PDF
    r = client.get(f"/api/v1/sessions/{solved_id}/report", params={"format": "pdf"})
    assert r.status_code == 500
    body = r.json()
    assert body["code"] == "pdf_render_failed"
    assert "could not be rendered" in body["message"] and "wrote no PDF" in body["message"]
    assert "format=html" in body["hint"]


def test_report_unknown_format_is_422(solved):
    client, solved_id = solved
    r = client.get(f"/api/v1/sessions/{solved_id}/report", params={"format": "docx"})
    assert r.status_code == 422 and r.json()["code"] == "invalid_request"


def test_station_plan_from_the_first_capture(client):
    session, _ = simulate_session(4, verification=False)
    r = client.post("/api/v1/bundles", content=bundle_to_zip_bytes(session),
                    headers={"content-type": "application/zip"})
    sid = r.json()["id"]
    r = client.get(f"/api/v1/sessions/{sid}/plan")
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["kind"] == "recommended" and len(d["stations"]) == 14
    assert 25 < d["max_step_mm"] < 60
    names = [s["name"] for s in d["stations"]]
    assert names[:3] == ["P0", "PX", "PY"]
    p0 = np.array(d["stations"][0]["tcp"])
    assert np.allclose(np.array(d["stations"][1]["tcp"]) - p0, [d["step_mm"], 0, 0])
    r = client.get(f"/api/v1/sessions/{sid}/plan", params={"kind": "paper"})
    assert r.status_code == 200 and len(r.json()["stations"]) == 3
    assert client.get(f"/api/v1/sessions/{sid}/plan", params={"kind": "x"}).status_code == 422
    r = client.post("/api/v1/sessions", json={"operator": "ada"})
    if r.status_code in (200, 201):
        r2 = client.get(f"/api/v1/sessions/{r.json()['id']}/plan")
        assert r2.status_code == 422 and "capture P0 first" in r2.json()["message"]


def test_sensor_scale_correction_reaches_verify_and_transform(client):
    """A cloud 300 ppm too large: solve with the correction, accept, /transform raw points."""
    from calib_core.simulate import RigConfig

    session, truth = simulate_session(6, config=RigConfig(sensor_scale_ppm=300.0))
    r = client.post("/api/v1/bundles", content=bundle_to_zip_bytes(session),
                    headers={"content-type": "application/zip"})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    X = np.array(truth["cam2tool"])
    corners = np.array([truth["verification_corners_base"][k] for k in "ABCD"])
    tcp = np.array(truth["verification_tcp_centred"])
    # what the (too large) camera reports for the verification corners seen from `tcp`
    raw = (corners - tcp - X[:3, 3]) @ X[:3, :3] * (1 + 300e-6)
    errs, verified = {}, {}
    for corr in (False, True):
        r = client.post(f"/api/v1/sessions/{sid}/solve", json={"correct_sensor_scale": corr})
        assert r.status_code == 200, r.text
        assert r.json()["state"] in ("solved", "ready_to_verify"), r.json()["state"]
        r = client.post(f"/api/v1/sessions/{sid}/verify")
        assert r.status_code == 200, r.text
        res = client.get(f"/api/v1/sessions/{sid}").json()
        result = res["result"]
        verified[corr] = res["verification"]["result"]["max_mm"]
        if not corr:
            # nothing corrected: the stored run-time map is cam2tool itself (a session is
            # accepted once, so the map /transform would apply is taken from the stored
            # result); the solve absorbs much of the 300 ppm scale into T at the calibration
            # pose, what is left shows at the moved board
            assert result["options"]["corrections"] is None
            assert result["camera_to_commanded"] == result["cam2tool"]
            M = np.asarray(result["camera_to_commanded"], float)
            errs[corr] = np.abs(raw @ M[:3, :3].T + M[:3, 3] + tcp - corners).max()
            continue
        assert result["options"]["corrections"]["sensor_scale_ppm"] == pytest.approx(
            300, abs=10)
        r = client.post(f"/api/v1/sessions/{sid}/accept",
                        json={"name": "scaled", "accepted_by": "ada"})
        assert r.status_code == 200, r.text
        r = client.post("/api/v1/transform", json={"points": raw.tolist(), "tcp": tcp.tolist(),
                                                    "calibration_name": "scaled"})
        assert r.status_code == 200, r.text
        errs[corr] = np.abs(np.array(r.json()["points_base"]) - corners).max()
    # seed 6: uncorrected 0.048 mm max at the four corners, corrected 0.032 mm; eq. 21
    # 0.070 → 0.045 mm. The correction must win by more than 10 µm in both.
    assert errs[True] < 0.06
    assert errs[False] - errs[True] > 0.01
    assert verified[False] - verified[True] > 0.01

