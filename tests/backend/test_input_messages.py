"""The core's input checks as sentences: each error's ``message_code`` + ``params`` (and its
``hint_items``), filled into the wizard's English template, give back exactly the English
``message`` / ``hint`` the server sends; the 简体中文 template has every placeholder filled.

Each case calls the function that raises (readers, session checks, bundle, capture folder), so
a change of wording on either side fails here (see tests/backend/test_messages.py).
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from calib_core.errors import CalibError, TooLargeError
from calib_core.formats import (
    load_cloud,
    load_image,
    read_bundle,
    write_npy,
    write_pcd,
    write_ply,
    write_tiff_depth,
)
from calib_core.formats.clouds import check_image_shape, check_units, check_units_match
from calib_core.formats.limits import check_pixels
from calib_core.session import Station, check_cloud, check_image, check_point3

from .test_messages import catalog, render

SAMPLE = Path(__file__).resolve().parents[2] / "sample_sessions" / "nominal"


def _xyz(h=6, w=8, z=500.0):
    xyz = np.zeros((h, w, 3), np.float32)
    xyz[..., 0], xyz[..., 1] = np.meshgrid(np.arange(w), np.arange(h))
    xyz[..., 2] = z
    return xyz


def _png(h=6, w=8):
    import cv2

    return cv2.imencode(".png", np.full((h, w), 128, np.uint8))[1].tobytes()


def _npy_header(shape) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "<f4", "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _pcd_unorganized() -> bytes:
    return (b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
            b"WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n"
            b"1 2 500\n2 2 500\n3 2 500\n")


CASES = {
    # the operator's usual mistakes first
    "err_cloud_image_size": lambda: load_cloud(write_npy(_xyz(6, 8)), name="c.npy",
                                               image_shape=(5, 8)),
    "err_station_image_size": lambda: Station("PX", [0, 0, 0], _xyz(6, 8),
                                              np.zeros((6, 7), np.uint8)),
    "err_cloud_no_valid": lambda: load_cloud(write_npy(np.full((4, 4, 3), np.nan, np.float32)),
                                             name="c.npy"),
    "err_check_cloud_all_nan": lambda: Station("P0", [0, 0, 0],
                                               np.full((4, 4, 3), np.nan, np.float32)),
    "err_cloud_units_m": lambda: load_cloud(write_npy(_xyz(z=0.5)), name="c.npy"),
    "err_cloud_units_mm": lambda: load_cloud(write_npy(_xyz(z=500.0)), name="c.npy", units="m"),
    "err_units_unsupported": lambda: check_units("cm", name="c.npy"),
    "err_cloud_unknown_format": lambda: load_cloud(b"hello", name="c.xyz"),
    "err_image_unknown_format": lambda: load_image(b"hello", name="i.gif"),
    "err_npy_truncated": lambda: load_cloud(write_npy(_xyz())[:-10], name="c.npy"),
    "err_npy_invalid": lambda: load_cloud(b"\x93NUMPYjunk", name="c.npy"),
    "err_npy_too_large": lambda: load_cloud(_npy_header((20000, 20000, 3)), name="c.npy"),
    "err_pcd_truncated": lambda: load_cloud(write_pcd(_xyz(), data="binary")[:-7], name="c.pcd"),
    "err_pcd_truncated_block": lambda: load_cloud(write_pcd(_xyz())[:-7], name="c.pcd"),
    "err_pcd_unorganized": lambda: load_cloud(_pcd_unorganized(), name="c.pcd"),
    "err_pcd_not_pcd": lambda: load_cloud(b"# not a pcd", name="c.pcd"),
    "err_ply_truncated": lambda: load_cloud(write_ply(_xyz())[:-5], name="c.ply"),
    "err_ply_no_size": lambda: load_cloud(write_ply(_xyz(), size_lines=None), name="c.ply"),
    "err_ply_image_count": lambda: load_cloud(write_ply(_xyz(), size_lines=None), name="c.ply",
                                              image_shape=(5, 5)),
    "err_ply_not_ply": lambda: load_cloud(b"nope", name="c.ply"),
    "err_tiff_needs_intrinsics": lambda: load_cloud(
        write_tiff_depth(np.full((4, 5), 500, np.float32)), name="d.tiff"),
    "err_image_decode": lambda: load_image(b"\x89PNG\r\n\x1a\nbroken", name="i.png"),
    "err_too_many_pixels": lambda: check_pixels(10_000, 6_000, name="c.pcd"),
    "err_npz_no_xyz": lambda: load_cloud(_npz_without_xyz(), name="c.npz"),
    "err_point3": lambda: check_point3("abc", name="tcp"),
    "err_point3_finite": lambda: check_point3([1, 2], name="tcp"),
    "err_check_cloud_shape": lambda: check_cloud(np.zeros((4, 4), np.float32)),
    "err_check_image_dtype": lambda: check_image(np.zeros((4, 4), np.float32)),
    "err_check_image_shape": lambda: check_image(np.zeros((4, 4, 2), np.uint8)),
    "err_cloud_shape": lambda: load_cloud(write_npy(np.zeros((4, 4), np.float32)), name="c.npy"),
    "err_image_dtype": lambda: load_image(write_tiff_depth(np.ones((4, 5), np.float32)),
                                          name="i.tiff"),
    "err_units_mismatch_direct": lambda: check_units_match(np.full((3, 3), 0.4), "mm", name="z"),
    "err_image_shape_direct": lambda: check_image_shape((2, 3), (3, 3), name="c.npy"),
}
# two cases call the helpers directly: the code is the helpers' own
EXPECTED_CODE = {"err_units_mismatch_direct": "err_cloud_units_m",
                 "err_image_shape_direct": "err_cloud_image_size"}


def _npz_without_xyz() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, points=_xyz())
    return buf.getvalue()


def _check_body(body: dict, en: dict, zh: dict) -> None:
    assert render(body, en) == body["message"], body
    assert render(body, zh), body
    items = body.get("hint_items") or []
    if body.get("hint"):
        assert items, f"{body['message_code']}: the hint has no sentence"
    assert "; ".join(render(h, en) for h in items) == body.get("hint", ""), body
    assert all(render(h, zh) for h in items), body


@pytest.mark.parametrize("case", sorted(CASES))
def test_input_check_renders_from_the_templates(case, tmp_path):
    en, zh = catalog("en"), catalog("zh-CN")
    with pytest.raises(CalibError) as ei:
        CASES[case]()
    body = ei.value.to_dict()
    assert body["message_code"] == EXPECTED_CODE.get(case, case), body
    _check_body(body, en, zh)


def test_too_large_is_a_too_large_error_with_a_sentence():
    with pytest.raises(TooLargeError) as ei:
        check_pixels(10_000, 6_000, name="c.pcd")
    assert ei.value.to_dict()["params"]["n"] == "60,000,000"


def test_file_not_found_renders(tmp_path):
    en, zh = catalog("en"), catalog("zh-CN")
    with pytest.raises(CalibError) as ei:
        load_cloud(tmp_path / "missing.npy")
    assert ei.value.to_dict()["message_code"] == "err_file_not_found"
    _check_body(ei.value.to_dict(), en, zh)


def test_bundle_problems_render_line_by_line(tmp_path):
    """The wizard's rendering of an invalid bundle: the first line from the error's code, then
    '- path: problem' per problem from each problem's code (app.js showError)."""
    en, zh = catalog("en"), catalog("zh-CN")
    root = tmp_path / "b"
    shutil.copytree(SAMPLE, root)
    doc = json.loads((root / "session.json").read_text())
    st = doc["calibration"]["stations"]
    st[0]["cloud"] = "nope.npy"                 # file not found in the bundle
    st[1]["tcp"] = [1, 2]                        # not three numbers
    st[1]["colour"] = "red"                      # unknown key
    (root / "odd.xyz").write_bytes(b"x")
    st[2]["cloud"] = "odd.xyz"                   # unknown extension
    doc["calibration"]["touches"][0].pop("base")  # missing base
    (root / "session.json").write_text(json.dumps(doc))
    with pytest.raises(CalibError) as ei:
        read_bundle(root)
    body = ei.value.to_dict()
    probs = body["problems"]
    assert len(probs) >= 5 and all(p.get("code") for p in probs), probs
    for cat in (en, zh):
        lines = []
        for p in probs:
            text = render(p, cat)
            assert text is not None, p
            lines.append(f"- {p['path'] or cat['msg.bundle_top_level']}: {text}")
        full = render(body, cat) + "\n" + "\n".join(lines)
        if cat is en:
            assert full == body["message"]
    assert "; ".join(render(h, en) for h in body["hint_items"]) == body["hint"]


def test_capture_folder_missing_renders(tmp_path):
    from backend.errors import ApiError
    from backend.sources import FolderSource

    en, zh = catalog("en"), catalog("zh-CN")
    with pytest.raises(ApiError) as ei:
        FolderSource(tmp_path / "nope").pairs()
    body = ei.value.to_dict()
    assert body["message_code"] == "err_capture_folder_missing"
    _check_body(body, en, zh)


def test_detection_failure_details_have_templates():
    """The bracketed detail after 'the circle grid was not found': each why-not of the grid
    ordering is a sentence whose English template is that exact text."""
    from calib_core import detect

    en, zh = catalog("en"), catalog("zh-CN")
    for why, code in detect._FAILURE_CODES.items():
        assert en[f"msg.{code}"] == why
        assert f"msg.{code}" in zh
    for code in ("detect_fail_rms", "detect_fail_too_many_blobs", "blob_detector_default",
                 "blob_detector_sized"):
        assert f"msg.{code}" in en and f"msg.{code}" in zh
    s = {"code": "detect_fail_too_many_blobs", "params": {
        "n": "900", "polarity": {"code": "polarity_dark", "params": {}, "message": "dark"},
        "detector": {"code": "blob_detector_sized", "params": {}, "message": "sized"},
        "limit": "500"}}
    assert render(s, en) == ("900 dark blobs with the sized blob detector are too many to "
                             "search for the grid (limit 500)")
    assert render(s, zh)


# ---------------------------------------------------------------- the service's input checks
def _api_cases(c, sid):
    from .conftest import API

    return {
        "err_tolerance_range": lambda: c.post(f"{API}/sessions", json={"tolerance_mm": 500}),
        "err_unknown_corner": lambda: c.put(f"{API}/sessions/{sid}/touches/Z",
                                            json={"from_robot": True}),
        "err_touch_base_and_robot": lambda: c.put(f"{API}/sessions/{sid}/touches/A",
                                                  json={"from_robot": True, "base": [0, 0, 0]}),
        "err_touch_no_base": lambda: c.put(f"{API}/sessions/{sid}/touches/A", json={}),
    }


def test_service_input_checks_render(client):
    from .conftest import new_session

    en, zh = catalog("en"), catalog("zh-CN")
    sid = new_session(client)["id"]
    for code, call in _api_cases(client, sid).items():
        r = call()
        body = r.json()
        assert r.status_code == 422 and body.get("message_code") == code, (code, body)
        _check_body(body, en, zh)


def test_service_helper_checks_render():
    from backend.config import Settings
    from backend.errors import ApiError
    from backend.service import _check_choice, _check_station_name, _check_zip

    en, zh = catalog("en"), catalog("zh-CN")
    zbuf = io.BytesIO()
    import zipfile

    with zipfile.ZipFile(zbuf, "w") as zf:
        zf.writestr("a.bin", b"\0" * 5000)
    cases = {
        "err_station_name": lambda: _check_station_name("x" * 40),
        "err_unknown_choice": lambda: _check_choice("lift", "nope", ("plane", "nearest")),
        "err_upload_not_zip": lambda: _check_zip(b"not a zip", Settings(viewer=False)),
        "err_bundle_upload_over": lambda: _check_zip(b"x" * 100,
                                                     Settings(viewer=False, max_bundle_bytes=10)),
        "err_bundle_upload_expands": lambda: _check_zip(
            zbuf.getvalue(), Settings(viewer=False, max_bundle_uncompressed_bytes=100)),
    }
    for code, call in cases.items():
        with pytest.raises((CalibError, ApiError)) as ei:
            call()
        body = ei.value.to_dict()
        assert body["message_code"] == code, body
        _check_body(body, en, zh)


def test_capture_folder_errors_render(tmp_path):
    import os
    import time

    from backend.errors import ApiError
    from backend.sources import FolderSource

    en, zh = catalog("en"), catalog("zh-CN")
    src = FolderSource(tmp_path)
    with pytest.raises(ApiError) as ei:
        src.capture()
    assert ei.value.to_dict()["message_code"] == "err_capture_not_ready"
    _check_body(ei.value.to_dict(), en, zh)
    (tmp_path / "s1.png").write_bytes(_png())
    (tmp_path / "s1.npy").write_bytes(write_npy(_xyz()))
    (tmp_path / "s1.json").write_text("{not json")
    old = time.time() - 10
    for f in tmp_path.iterdir():
        os.utime(f, (old, old))
    with pytest.raises(ApiError) as ei:
        src.capture(file="nope")
    assert ei.value.to_dict()["message_code"] == "err_capture_pair_missing"
    _check_body(ei.value.to_dict(), en, zh)
    with pytest.raises(ApiError) as ei:
        src.capture()
    assert ei.value.to_dict()["message_code"] == "err_capture_meta_json"
    _check_body(ei.value.to_dict(), en, zh)
