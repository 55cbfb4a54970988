"""The sentence catalog over HTTP, the report and exports in the operator's language, and bundle
upload errors that name the uploaded file and list every missing file."""

from __future__ import annotations

import io
import json
import zipfile

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import Settings
from calib_core import catalog
from calib_core.formats import bundle_to_zip_bytes
from calib_core.simulate import simulate_session

API = "/api/v1"


@pytest.fixture()
def client(tmp_path):
    with TestClient(create_app(Settings(data_dir=tmp_path, source="upload", viewer=False))) as c:
        yield c


@pytest.fixture(scope="module")
def sim_zip() -> bytes:
    session, _ = simulate_session(3)
    return bundle_to_zip_bytes(session)


def test_catalog_endpoint_serves_both_languages_and_revalidates(client):
    r = client.get(f"{API}/catalog/zh-CN")
    assert r.status_code == 200 and r.headers["content-language"] == "zh-CN"
    assert r.json() == catalog.templates("zh-CN")
    assert client.get(f"{API}/catalog/en").json()["err_bundle_file_missing"] == \
        "{name}: file not found in the bundle"
    again = client.get(f"{API}/catalog/zh-CN", headers={"if-none-match": r.headers["etag"]})
    assert again.status_code == 304
    assert client.get(f"{API}/catalog/xx").headers["content-language"] == "en"


def _without(data: bytes, drop: set[str]) -> bytes:
    src = zipfile.ZipFile(io.BytesIO(data))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for info in src.infolist():
            if info.filename not in drop:
                z.writestr(info, src.read(info))
    return out.getvalue()


def test_bundle_errors_name_the_upload_and_list_every_missing_file(client, sim_zip):
    doc = json.loads(zipfile.ZipFile(io.BytesIO(sim_zip)).read("session.json"))
    st = doc["calibration"]["stations"]
    drop = {st[0]["image"], st[0]["cloud"], st[1]["cloud"]}
    r = client.post(f"{API}/bundles", params={"filename": "line-3 calib.zip"},
                    content=_without(sim_zip, drop), headers={"content-type": "application/zip"})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["message"].startswith("line-3 calib.zip/session.json: 3 problems")
    assert "<zip bytes>" not in r.text
    missing = {p["params"]["name"] for p in body["problems"]
               if p.get("code") == "err_bundle_file_missing"}
    assert missing == drop  # the image and both clouds, not only the first file
    paths = {p["path"] for p in body["problems"]}
    assert {"calibration.stations[0].image", "calibration.stations[0].cloud",
            "calibration.stations[1].cloud"} <= paths
    # multipart uploads take the file's own name; a non-zip names it too
    r = client.post(f"{API}/bundles", files={"bundle": ("cell7.zip", b"not a zip")})
    assert r.status_code == 422 and r.json()["message"].startswith("cell7.zip: ")
    assert catalog.render_item(r.json(), "zh-CN").startswith("cell7.zip：")


def test_report_and_exports_in_the_operators_language(client, sim_zip):
    r = client.post(f"{API}/bundles", content=sim_zip, headers={"content-type": "application/zip"})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    zh = client.get(f"{API}/sessions/{sid}/report", params={"lang": "zh-CN"})
    assert zh.status_code == 200 and "<html lang='zh-CN'>" in zh.text
    assert catalog.render("report_diagnostics_title", lang="zh-CN") in zh.text
    m_en = client.get(f"{API}/sessions/{sid}/export", params={"format": "matrix"}).text
    m_zh = client.get(f"{API}/sessions/{sid}/export",
                      params={"format": "matrix", "lang": "zh-CN"}).text
    assert m_zh.splitlines()[2:] == m_en.splitlines()[2:]
    assert m_zh.splitlines()[0] == "# " + catalog.render("export_matrix_head", lang="zh-CN")
