"""Export, report and printable-board endpoints over a bundle imported through the API."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import Settings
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
