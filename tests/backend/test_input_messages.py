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
    ordering is a catalog sentence."""
    en, zh = catalog("en"), catalog("zh-CN")
    for code in ("detect_fail_mirrored", "detect_fail_model", "detect_fail_not_lattice",
                 "detect_fail_lattice_shape", "detect_fail_rms", "detect_fail_too_many_blobs",
                 "blob_detector_default", "blob_detector_sized"):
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
    from backend.bundle_prep import check_zip as _check_zip
    from backend.config import Settings
    from backend.errors import ApiError
    from backend.session_data import _check_choice, _check_station_name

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


# ---------------------------------------------------------------- the bundle: zip and problems
def _zip(members: dict[str, bytes], compression=None) -> bytes:
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression or zipfile.ZIP_STORED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def _encrypted_zip() -> bytes:
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        info = zipfile.ZipInfo("session.json")
        zf.writestr(info, b"{}")
    data = bytearray(buf.getvalue())
    # set the "encrypted" flag bit in the local and the central header
    for sig, off in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        i = data.find(sig)
        data[i + off] |= 0x1
    return bytes(data)


def _corrupt_member_zip() -> bytes:
    import zipfile

    data = bytearray(_zip({"session.json": b"{" + b"x" * 200 + b"}"}, zipfile.ZIP_STORED))
    i = data.find(b"xxxx")
    data[i] = ord("y")  # the CRC no longer matches
    return bytes(data)


def _bundle_cases(tmp_path):
    import zipfile

    from calib_core.formats.bundle import _open_source

    big = b"\0" * (2 * 1024 * 1024)
    (tmp_path / "f.zip").write_bytes(b"x" * 50)
    (tmp_path / "nojson").mkdir()
    (tmp_path / "badjson").mkdir()
    (tmp_path / "badjson" / "session.json").write_text("{oops")
    (tmp_path / "link").mkdir()
    (tmp_path / "link" / "session.json").symlink_to(tmp_path / "badjson" / "session.json")
    return {
        "err_bundle_not_zip": lambda: read_bundle(b"not a zip"),
        "err_bundle_too_many_members": lambda: read_bundle(
            _zip({f"{i}.txt": b"" for i in range(5)}), max_files=3),
        "err_bundle_member_path": lambda: read_bundle(_zip({"../evil": b"x"})),
        "err_bundle_member_path_abs": lambda: read_bundle(_zip({"/abs": b"x"})),
        "err_bundle_member_encrypted": lambda: read_bundle(_encrypted_zip()),
        "err_bundle_member_ratio": lambda: read_bundle(_zip({"z.bin": big}, zipfile.ZIP_DEFLATED)),
        "err_bundle_total_size": lambda: read_bundle(_zip({"a.bin": b"x" * 500}),
                                                     max_total_bytes=100),
        # read_bundle reports a corrupt session.json as missing: read the member directly
        "err_bundle_member_corrupt": lambda: _open_source(
            _corrupt_member_zip(), max_total_bytes=10**6, max_files=10,
            max_ratio=100).read("session.json"),
        "err_bundle_file_over": lambda: read_bundle(tmp_path / "f.zip", max_total_bytes=10),
        "err_bundle_no_such": lambda: read_bundle(tmp_path / "nope"),
        "err_bundle_no_session_json": lambda: read_bundle(tmp_path / "nojson"),
        "err_bundle_json": lambda: read_bundle(tmp_path / "badjson"),
        "err_bundle_outside_folder": lambda: _open_source(
            tmp_path / "link", max_total_bytes=10**6, max_files=10,
            max_ratio=100).read("session.json"),
    }


BUNDLE_EXPECTED = {"err_bundle_member_path_abs": "err_bundle_member_path"}


def test_bundle_errors_render(tmp_path):
    en, zh = catalog("en"), catalog("zh-CN")
    for case, call in _bundle_cases(tmp_path).items():
        with pytest.raises(CalibError) as ei:
            call()
        body = ei.value.to_dict()
        assert body.get("message_code") == BUNDLE_EXPECTED.get(case, case), (case, body)
        _check_body(body, en, zh)


def _doc():
    return {"format": "gantrycal.session", "version": 1, "units": "mm",
            "board": {"cols": 4, "rows": 11, "spacing_mm": 12.0, "diameter_mm": 9.0},
            "calibration": {"touches": [{"corner": "A", "base": [0, 0, 0]}],
                            "stations": [{"name": "P0", "tcp": [0, 0, 0], "cloud": "c.npy"}]}}


def _mut(f):
    def go():
        d = _doc()
        return f(d) or d
    return go


PROBLEM_CASES = {
    "bundle_doc_object": lambda: [1, 2],
    "bundle_format": _mut(lambda d: d.update(format="x")),
    "bundle_version": _mut(lambda d: d.update(version=2)),
    "bundle_missing_board": _mut(lambda d: d.pop("board") and None),
    "bundle_missing_calibration": _mut(lambda d: d.pop("calibration") and None),
    "bundle_board_object": _mut(lambda d: d.update(board=3)),
    "err_board_pattern": _mut(lambda d: d["board"].update(pattern="chess")),
    "err_board_count": _mut(lambda d: d["board"].update(cols=1)),
    "err_board_length": _mut(lambda d: d["board"].update(spacing_mm=-1)),
    "err_board_overlap": _mut(lambda d: d["board"].update(diameter_mm=20.0)),
    "err_board_polarity": _mut(lambda d: d["board"].update(polarity="grey")),
    "bundle_meta_object": _mut(lambda d: d.update(meta=[1])),
    "bundle_meta_string": _mut(lambda d: d.update(meta={"operator": 3})),
    "bundle_meta_date": _mut(lambda d: d.update(meta={"created": "yesterday"})),
    "bundle_meta_tolerance": _mut(lambda d: d.update(meta={"tolerance_mm": -1})),
    "bundle_section_object": _mut(lambda d: d.update(calibration=[1])),
    "bundle_missing_touches": _mut(lambda d: d["calibration"].pop("touches") and None),
    "bundle_touches_list": _mut(lambda d: d["calibration"].update(touches=5)),
    "bundle_touch_object": _mut(lambda d: d["calibration"].update(touches=[5])),
    "bundle_touch_both": _mut(lambda d: d["calibration"]["touches"][0].update(circle=[0, 0])),
    "bundle_touch_neither": _mut(lambda d: d["calibration"]["touches"][0].pop("corner")
                                 and None),
    "bundle_touch_circle": _mut(lambda d: d["calibration"].update(
        touches=[{"circle": [0.5, 1], "base": [0, 0, 0]}])),
    "err_unknown_corner": _mut(lambda d: d["calibration"]["touches"][0].update(corner="Z")),
    "err_circle_off_board": _mut(lambda d: d["calibration"].update(
        touches=[{"circle": [40, 1], "base": [0, 0, 0]}])),
    "bundle_stations_list": _mut(lambda d: d["calibration"].update(stations=[])),
    "bundle_station_object": _mut(lambda d: d["calibration"].update(stations=[7])),
    "bundle_station_name": _mut(lambda d: d["calibration"]["stations"][0].update(name="")),
    "bundle_station_duplicate": _mut(lambda d: d["calibration"]["stations"].append(
        dict(d["calibration"]["stations"][0]))),
    "bundle_path_not_string": _mut(lambda d: d["calibration"]["stations"][0].update(cloud=3)),
    "bundle_path_backslash": _mut(lambda d: d["calibration"]["stations"][0].update(
        cloud="a\\b.npy")),
    "bundle_path_absolute": _mut(lambda d: d["calibration"]["stations"][0].update(
        cloud="/a.npy")),
    "bundle_path_escapes": _mut(lambda d: d["calibration"]["stations"][0].update(
        cloud="../a.npy")),
}


@pytest.mark.parametrize("case", sorted(PROBLEM_CASES))
def test_bundle_problem_renders(case, tmp_path):
    en, zh = catalog("en"), catalog("zh-CN")
    (tmp_path / "session.json").write_text(json.dumps(PROBLEM_CASES[case]()))
    with pytest.raises(CalibError) as ei:
        read_bundle(tmp_path)
    body = ei.value.to_dict()
    probs = body["problems"]
    assert case in [p.get("code") for p in probs], probs
    for p in probs:
        assert p.get("code"), p
        assert render(p, en) == p["message"], p
        assert render(p, zh), p
        if p.get("hint"):
            assert "; ".join(render(h, en) for h in p["hint_items"]) == p["hint"], p
            assert all(render(h, zh) for h in p["hint_items"]), p


def test_board_and_touch_errors_render():
    from calib_core.board import Board
    from calib_core.session import Session

    en, zh = catalog("en"), catalog("zh-CN")
    board = Board(cols=4, rows=11, spacing_mm=12.0, diameter_mm=9.0)
    cases = {
        "err_board_unknown_fields": lambda: Board.from_dict({"cols": 4, "colour": 1}),
        "err_touch_needs_corner": lambda: Session(board=board).make_touch([0, 0, 0]),
        "err_unknown_corner": lambda: board.corner_row_col("Q"),
        "err_circle_off_board": lambda: board.index(12, 0),
    }
    for code, call in cases.items():
        with pytest.raises(CalibError) as ei:
            call()
        assert ei.value.to_dict()["message_code"] == code
        _check_body(ei.value.to_dict(), en, zh)


# ---------------------------------------------------------------- PCD / PLY / TIFF headers
_PCD_HEAD = {"FIELDS": "x y z", "SIZE": "4 4 4", "TYPE": "F F F", "COUNT": "1 1 1",
             "WIDTH": "3", "HEIGHT": "1", "POINTS": "3", "DATA": "ascii"}


def _pcd(drop=(), **over) -> bytes:
    head = {**_PCD_HEAD, **over}
    lines = [f"{k} {v}" for k, v in head.items() if k not in drop]
    return ("# .PCD v0.7\n" + "\n".join(lines) + "\n1 2 500\n2 2 500\n3 2 500\n").encode()


def _ply(header: str, body: str = "") -> bytes:
    return ("ply\n" + header + "end_header\n" + body).encode()


_VERT = "element vertex 1\nproperty float x\nproperty float y\nproperty float z\n"


def _tiff(arr, **kw) -> bytes:
    import tifffile

    buf = io.BytesIO()
    tifffile.imwrite(buf, arr, **kw)
    return buf.getvalue()


def _intr(cx=2.0, cy=2.0):
    return {"fx": 500.0, "fy": 500.0, "cx": cx, "cy": cy, "distortion": []}


FORMAT_CASES = {
    "err_pcd_no_line": lambda: load_cloud(_pcd(drop=("HEIGHT",)), name="c.pcd"),
    "err_pcd_field_count": lambda: load_cloud(_pcd(SIZE="4 4"), name="c.pcd"),
    "err_pcd_header_malformed": lambda: load_cloud(_pcd(WIDTH="abc"), name="c.pcd"),
    "err_pcd_field_type": lambda: load_cloud(_pcd(TYPE="F F X"), name="c.pcd"),
    "err_pcd_empty": lambda: load_cloud(_pcd(WIDTH="0", POINTS="0"), name="c.pcd"),
    "err_pcd_points": lambda: load_cloud(_pcd(POINTS="5"), name="c.pcd"),
    "err_pcd_data_kind": lambda: load_cloud(_pcd(DATA="weird"), name="c.pcd"),
    "err_pcd_axis_type": lambda: load_cloud(_pcd(TYPE="U F F"), name="c.pcd"),
    "err_ply_no_end_header": lambda: load_cloud(b"ply\nformat ascii 1.0\n", name="c.ply"),
    "err_ply_format_line": lambda: load_cloud(_ply("format weird 1.0\n"), name="c.ply"),
    "err_ply_element_line": lambda: load_cloud(
        _ply("format ascii 1.0\nelement vertex abc\n"), name="c.ply"),
    "err_ply_property_first": lambda: load_cloud(
        _ply("format ascii 1.0\nproperty float x\n"), name="c.ply"),
    "err_ply_property_line": lambda: load_cloud(
        _ply("format ascii 1.0\nelement vertex 1\nproperty blah x\n"), name="c.ply"),
    "err_ply_no_format": lambda: load_cloud(_ply(_VERT), name="c.ply"),
    "err_ply_no_vertex": lambda: load_cloud(
        _ply("format ascii 1.0\nelement face 1\nproperty float x\n"), name="c.ply"),
    "err_ply_no_axis": lambda: load_cloud(
        _ply("format ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"),
        name="c.ply"),
    "err_ply_list_property": lambda: load_cloud(
        _ply("format ascii 1.0\n" + _VERT + "property list uchar int idx\n"), name="c.ply"),
    "err_ply_axis_type": lambda: load_cloud(_ply(
        "format ascii 1.0\nobj_info width 1\nobj_info height 1\nelement vertex 1\n"
        "property uchar x\nproperty float y\nproperty float z\n", "1 2 500\n"), name="c.ply"),
    "err_tiff_unreadable": lambda: load_cloud(b"II*\x00garbage-garbage", name="d.tiff"),
    "err_tiff_xyz_dtype": lambda: load_cloud(_tiff(np.zeros((4, 5, 3), np.uint8)),
                                             name="d.tiff"),
    "err_tiff_cloud_shape": lambda: load_cloud(_tiff(np.ones((4, 5, 2), np.float32),
                                                     photometric="minisblack",
                                                     planarconfig="contig"), name="d.tiff"),
    "err_tiff_depth_dtype": lambda: load_cloud(_tiff(np.ones((4, 5), np.int32)),
                                               name="d.tiff", intrinsics=_intr()),
    "err_tiff_principal_point": lambda: load_cloud(
        _tiff(np.full((4, 5), 500, np.float32)), name="d.tiff", intrinsics=_intr(cx=900.0)),
}


@pytest.mark.parametrize("case", sorted(FORMAT_CASES))
def test_format_header_errors_render(case):
    en, zh = catalog("en"), catalog("zh-CN")
    with pytest.raises(CalibError) as ei:
        FORMAT_CASES[case]()
    body = ei.value.to_dict()
    assert body.get("message_code") == case, body
    _check_body(body, en, zh)


# ---------------------------------------------------------------- not found / stale / conflict
def test_service_lookup_errors_render(client):
    from .conftest import API, new_session

    en, zh = catalog("en"), catalog("zh-CN")
    sid = new_session(client)["id"]
    cases = {
        "err_if_match": (422, lambda: client.put(f"{API}/sessions/{sid}/touches/A",
                                                 json={"from_robot": True},
                                                 headers={"If-Match": "abc"})),
        "err_stale_revision": (412, lambda: client.put(f"{API}/sessions/{sid}/touches/A",
                                                       json={"from_robot": True},
                                                       headers={"If-Match": "99"})),
        "err_no_session": (404, lambda: client.get(f"{API}/sessions/nope")),
        "err_station_not_found": (404, lambda: client.get(
            f"{API}/sessions/{sid}/stations/P9/image.png")),
        "err_calibration_not_found": (404, lambda: client.get(f"{API}/calibrations/999")),
        "err_no_active_calibration": (404, lambda: client.get(f"{API}/calibrations/active")),
    }
    for code, (status, call) in cases.items():
        r = call()
        body = r.json()
        assert r.status_code == status and body.get("message_code") == code, (code, body)
        _check_body(body, en, zh)
    body = client.post(f"{API}/calibrations/999/activate").json()
    assert body["message_code"] == "err_calibration_not_found" and not body.get("hint_items")
    _check_body(body, en, zh)
    for path in ("bundle", "plan", "export"):
        body = client.get(f"{API}/sessions/nope/{path}").json()
        assert body["message_code"] == "err_no_session", (path, body)
        _check_body(body, en, zh)


def test_service_calibration_errors_render(tmp_path):
    from types import SimpleNamespace

    from backend.errors import ApiError
    from backend.records import SessionRecords
    from backend.registry import Registry
    from backend.store import RevisionConflict

    en, zh = catalog("en"), catalog("zh-CN")
    cals = [SimpleNamespace(robot_id="r1", camera_id="c1"),
            SimpleNamespace(robot_id="r2", camera_id="c2")]

    class Store:
        def get_calibration(self, i):
            return None

        def find_calibration_by_name(self, n):
            return None

        def active_calibrations(self, r, c):
            return cals if (r, c) == ("many", None) else []

        def save_session(self, rec, expected, calibration):
            raise RevisionConflict("s1", expected, expected + 1)

        def changed_elsewhere(self):
            return False

        def watch_calibrations(self, fn):
            pass

    reg = Registry(Store(), events=None)
    records = SessionRecords(Store(), events=None, views=None)
    cases = [
        ("err_calibration_not_found", lambda: reg.calibration(7)),
        ("err_calibration_not_found", lambda: reg.transform_calibration(None, None, 7, None)),
        ("err_calibration_name_not_found",
         lambda: reg.transform_calibration(None, None, None, "it's")),
        ("err_no_active_calibration", lambda: reg.active_calibration()),
        ("err_no_active_calibration_robot", lambda: reg.active_calibration("r1")),
        ("err_no_active_calibration_camera", lambda: reg.active_calibration(None, "c1")),
        ("err_no_active_calibration_robot_camera", lambda: reg.active_calibration("r1", "c1")),
        ("err_ambiguous_calibration", lambda: reg.active_calibration("many")),
        ("err_revision_conflict", lambda: records.save(SimpleNamespace(), 3, "x")),
    ]
    for code, call in cases:
        with pytest.raises(ApiError) as ei:
            call()
        body = ei.value.to_dict()
        assert body["message_code"] == code, body
        _check_body(body, en, zh)


def test_name_taken_renders(upload_client, sim_files):
    from .conftest import API, solved_upload_session

    en, zh = catalog("en"), catalog("zh-CN")
    c = upload_client
    for _ in range(2):
        sid = solved_upload_session(c, sim_files)
        c.post(f"{API}/sessions/{sid}/verify")
        r = c.post(f"{API}/sessions/{sid}/accept", json={"name": "n1"})
    body = r.json()
    assert r.status_code == 409 and body["message_code"] == "err_name_taken", body
    _check_body(body, en, zh)


class _NoKv:
    def get_kv(self, key, default):
        return default


def test_source_hints_render(tmp_path):
    from backend.errors import ApiError
    from backend.sources import RobotTcp, UploadSource

    en, zh = catalog("en"), catalog("zh-CN")
    for call in (lambda: UploadSource().capture(), lambda: RobotTcp(_NoKv()).require("r7")):
        with pytest.raises(ApiError) as ei:
            call()
        body = ei.value.to_dict()
        items = body["hint_items"]
        assert "; ".join(render(h, en) for h in items) == body["hint"], body
        assert all(render(h, zh) for h in items), body
        assert render(body, en, "msg") in (None, body["message"])
