"""Regression tests of the hostile-input findings of issue #12, one per finding.

A freeze is reproduced in a subprocess with a timeout: a hang there fails the test instead of
hanging the suite.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from backend.models import TouchIn
from calib_core.errors import InvalidInputError, TooLargeError
from calib_core.formats import load_cloud, read_bundle
from calib_core.formats.images import load_image
from calib_core.formats.limits import MAX_BUNDLE_STATIONS
from calib_core.session import MAX_COORD_MM, check_cloud, check_point3
from tests.backend.conftest import API, make_client, new_session, touch_all, upload_station

ROOT = Path(__file__).resolve().parents[2]


def _run_py(code: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


# ----------------------------------------------------------------------------- freeze
FREEZE_FLOW = """
    import warnings, json
    warnings.simplefilter("ignore")
    from pathlib import Path
    import tempfile
    from fastapi.testclient import TestClient
    from backend.app import create_app
    from backend.config import Settings
    d = tempfile.mkdtemp()
    out = {}
    with TestClient(create_app(Settings(data_dir=Path(d), viewer=False, source="upload")),
                    raise_server_exceptions=False) as c:
        A = "/api/v1"
        sid = c.post(A + "/sessions", json={}).json()["id"]
        for k, b in {"A": [0, 0, 0], "B": [36, 0, 0], "C": [0, 120, 0]}.items():
            c.put(f"{A}/sessions/{sid}/touches/{k}", json={"base": b})
        r = c.put(f"{A}/sessions/{sid}/touches/D", json={"base": [1.7e308, 1e307, 0]})
        out["typed"] = r.status_code
        r = c.post(A + "/robot/tcp", json={"tcp": [1e308, 0, 0]})
        out["tcp"] = r.status_code
        r = c.put(f"{A}/sessions/{sid}/touches/D", json={"from_robot": True})
        out["from_robot"] = r.status_code
        out["health"] = c.get(A + "/health").status_code
    print(json.dumps(out))
"""


def test_huge_touch_and_tcp_are_refused_and_nothing_freezes():
    p = _run_py(FREEZE_FLOW, timeout=90)
    assert p.returncode == 0, p.stderr[-2000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out == {"typed": 422, "tcp": 422, "from_robot": 404 if False else out["from_robot"],
                   "health": 200}
    assert out["from_robot"] in (404, 409, 422), out  # no TCP stored: refused, not hung


def test_stored_huge_tcp_cannot_reach_the_solver(tmp_path):
    """A TCP of 1e308 already in the store (old version) is refused at the touch."""
    with make_client(tmp_path, source="upload") as c:
        c.app.state.service.robot._latest["default"] = {"tcp": [1e308, 0, 0],
                                                         "robot_id": "default", "at": 0}
        sid = new_session(c)["id"]
        r = c.put(f"{API}/sessions/{sid}/touches/A", json={"from_robot": True})
        assert r.status_code == 422, r.text
        assert r.json()["message_code"] == "err_point3_range"


@pytest.mark.parametrize("value", [[1e307, 0, 0], [0, -1.7e308, 0], [MAX_COORD_MM * 1.01, 0, 0]])
def test_check_point3_refuses_coordinates_beyond_the_range(value):
    with pytest.raises(InvalidInputError, match="within ±1,000,000 mm"):
        check_point3(value, name="touch A")


@pytest.mark.parametrize("value", [[True, False, True], ["1", 2, 3], [1, None, 3]])
def test_check_point3_refuses_bools_and_strings(value):
    with pytest.raises(InvalidInputError, match="must be three numbers"):
        check_point3(value, name="tcp")


def test_check_point3_takes_ints_and_floats_at_the_limit():
    assert check_point3([1, 2.5, -MAX_COORD_MM], name="t").tolist() == [1, 2.5, -MAX_COORD_MM]


def test_cloud_points_beyond_the_range_become_invalid():
    c = np.full((4, 4, 3), 100.0, np.float32)
    c[0, 0] = [1e30, 0, 500]
    c[1, 1, 2] = np.inf
    out = check_cloud(c)
    assert np.isnan(out[0, 0]).all() and np.isnan(out[1, 1]).all()
    assert np.isfinite(out[2:]).all() and c[0, 0, 0] == np.float32(1e30)  # input untouched


@pytest.mark.parametrize("base", [[True, False, True], ["1", "2", "3"], [1e308, 0, 0],
                                  [0, 0, -1000001]])
def test_api_coordinates_are_strict_json_numbers(client, base):
    sid = new_session(client)["id"]
    r = client.put(f"{API}/sessions/{sid}/touches/A", json={"base": base})
    assert r.status_code == 422 and r.json()["code"] == "invalid_request", r.text
    r = client.post(f"{API}/robot/tcp", json={"tcp": base})
    assert r.status_code == 422, r.text


def test_pydantic_models_take_plain_numbers():
    assert TouchIn(base=[1, 2.5, 3]).base.tolist() == [1.0, 2.5, 3.0]


def test_transform_answer_is_never_infinity(upload_client, sim_files):
    from tests.backend.conftest import solved_upload_session
    client = upload_client
    sid = solved_upload_session(client, sim_files)
    assert client.post(f"{API}/sessions/{sid}/verify").status_code == 200
    r = client.post(f"{API}/sessions/{sid}/accept", json={})
    assert r.status_code == 200, r.text
    for pts in ([[1.7e308, 0, 0]], [[1e6, 1e6, 1e6]]):
        r = client.post(f"{API}/transform", json={"points": pts, "tcp": [0, 0, 0]})
        assert "Infinity" not in r.text and "NaN" not in r.text
        if r.status_code == 200:
            assert np.isfinite(r.json()["points_base"]).all()
        else:
            assert r.status_code == 422, r.text
    r = client.post(f"{API}/transform", json={"points": [[1.7e308, 0, 0]], "tcp": [0, 0, 0]})
    assert r.status_code == 422


# ----------------------------------------------------------------------------- 500s
def _zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for k, v in files.items():
            z.writestr(k, v)
    return buf.getvalue()


def test_zero_byte_image_is_a_clear_error(tmp_path):
    with pytest.raises(InvalidInputError, match="empty"):
        load_image(b"", name="P0.png")
    (tmp_path / "e.png").write_bytes(b"")
    with pytest.raises(InvalidInputError, match=r"empty \(0 bytes\)"):
        load_image(tmp_path / "e.png")
    with pytest.raises(InvalidInputError, match="empty"):
        load_cloud(b"", name="P0.npy")


def test_zero_byte_image_upload_is_422(upload_client, sim_files):
    sid = new_session(upload_client, board=sim_files.board)["id"]
    touch_all(upload_client, sid, sim_files.touches)
    tcp, _, npy = sim_files.stations["P0"]
    r = upload_station(upload_client, sid, "P0", (tcp, b"", npy))
    assert r.status_code == 422, r.text
    assert "empty" in r.json()["message"]


def test_deeply_nested_session_json_is_a_clear_error():
    deep = "[" * 10_000 + "]" * 10_000
    with pytest.raises(InvalidInputError, match="nested too deeply"):
        read_bundle(_zip({"session.json": deep.encode()}))


@pytest.mark.parametrize("path", ["/sessions", "/robot/tcp", "/transform"])
def test_deeply_nested_request_body_is_not_a_500(client, path):
    deep = "[" * 10_000 + "]" * 10_000
    r = client.post(API + path, content=deep, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text


def test_deep_tcp_form_field_is_not_a_500(upload_client, sim_files):
    sid = new_session(upload_client, board=sim_files.board)["id"]
    touch_all(upload_client, sid, sim_files.touches)
    _, png, npy = sim_files.stations["P0"]
    r = upload_station(upload_client, sid, "P0", ([0], png, npy), tcp="[" * 5000)
    assert r.status_code == 422, r.text


# ----------------------------------------------------------------------------- memory
def _many_stations_doc(n: int) -> dict:
    return {"format": "gantrycal.session", "version": 1,
            "board": {"cols": 4, "rows": 11, "spacing_mm": 12, "diameter_mm": 9},
            "calibration": {"touches": [],
                            "stations": [{"name": f"S{i}", "tcp": [0, 0, i], "image": "x.png",
                                          "cloud": "x.npy"} for i in range(n)]}}


def test_twenty_thousand_stations_are_refused_before_any_cloud_is_read(tmp_path, monkeypatch):
    reads = []
    import calib_core.formats.bundle as bundle_mod
    monkeypatch.setattr(bundle_mod, "load_cloud", lambda *a, **k: reads.append(a))
    doc = json.dumps(_many_stations_doc(20_000)).encode()
    with pytest.raises(TooLargeError, match="20,000 stations, more than the limit of 100"):
        read_bundle(_zip({"session.json": doc, "x.npy": b"\x93NUMPY", "x.png": b"\x89PNG"}))
    folder = tmp_path / "b"
    folder.mkdir()
    (folder / "session.json").write_bytes(doc)
    with pytest.raises(TooLargeError, match="limit of 100"):
        read_bundle(folder)
    assert reads == []


def test_station_cap_is_per_section_and_inclusive():
    doc = _many_stations_doc(MAX_BUNDLE_STATIONS)
    with pytest.raises(InvalidInputError) as e:  # 100 pass the cap (then x.npy is missing)
        read_bundle(_zip({"session.json": json.dumps(doc).encode()}))
    assert not isinstance(e.value, TooLargeError)


def test_twenty_thousand_station_bundle_upload_is_413_fast(client):
    import time
    doc = json.dumps(_many_stations_doc(20_000)).encode()
    t0 = time.perf_counter()
    r = client.post(f"{API}/bundles", content=_zip({"session.json": doc}),
                    headers={"content-type": "application/zip"})
    assert r.status_code == 413, r.text
    assert time.perf_counter() - t0 < 5


def test_folder_bundle_total_size_is_capped(tmp_path):
    folder = tmp_path / "b"
    folder.mkdir()
    doc = _many_stations_doc(2)
    (folder / "session.json").write_text(json.dumps(doc))
    (folder / "x.png").write_bytes(b"\x89PNG" + b"\0" * 4000)
    with pytest.raises(TooLargeError, match="add up to more than the limit of 1,000 bytes"):
        read_bundle(folder, max_total_bytes=1000)


# ----------------------------------------------------------------------------- CLI paths
def _cli(*args, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "calib_core", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def test_cli_inspect_device_and_fifo_say_not_a_regular_file(tmp_path):
    fifo = tmp_path / "pipe.npy"
    os.mkfifo(fifo)
    for path in ("/dev/zero", str(fifo)):
        p = _cli("inspect", path, timeout=30)
        assert p.returncode == 1, p
        assert "is not a regular file" in p.stderr and "Traceback" not in p.stderr, p.stderr


@pytest.mark.parametrize("path", ["a" * 5000 + ".png", "a" * 5000 + ".zip"])
def test_cli_inspect_overlong_path_is_a_clear_error(path):
    p = _cli("inspect", path)
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr[-500:]


def test_reader_paths_with_nul_or_overlong_names():
    with pytest.raises(InvalidInputError, match="NUL byte"):
        load_image("P0\x00.png")
    with pytest.raises(InvalidInputError, match="longer than the system allows"):
        load_image("a" * 5000 + ".png")
    with pytest.raises(InvalidInputError, match="is a folder"):
        load_image("/tmp")


def test_cli_zero_byte_image_and_nested_json(tmp_path):
    (tmp_path / "e.png").write_bytes(b"")
    p = _cli("inspect", str(tmp_path / "e.png"))
    assert p.returncode == 1 and "empty (0 bytes)" in p.stderr, p.stderr
    b = tmp_path / "deep"
    b.mkdir()
    (b / "session.json").write_text("[" * 10_000 + "]" * 10_000)
    for cmd in (("inspect", str(b)), ("solve", str(b))):
        p = _cli(*cmd)
        assert p.returncode != 0 and "Traceback" not in p.stderr, p.stderr[-800:]
        assert "nested too deeply" in p.stderr, p.stderr[-800:]


# ----------------------------------------------------------------------------- parity
def _bundle_with_names(sim_files, names) -> bytes:
    from calib_core.formats import bundle_to_zip_bytes
    s = sim_files.session
    doc_session = type(s)(board=s.board, meta=dict(s.meta))
    doc_session.touches = list(s.touches)
    doc_session.stations = [type(st)(n, st.tcp, st.cloud, st.image)
                            for n, st in zip(names, s.stations, strict=False)]
    return bundle_to_zip_bytes(doc_session)


@pytest.mark.parametrize("bad", ["../../x", "P\x000", "\u202e" + "x" * 300])
def test_bundle_station_names_follow_the_station_route(client, sim_files, bad):
    names = ["P0", "PX", bad] + [f"S{i}" for i in range(10)]
    r = client.post(f"{API}/bundles", content=_bundle_with_names(sim_files, names),
                    headers={"content-type": "application/zip"})
    assert r.status_code == 422, r.text
    assert r.json()["message_code"] == "err_station_name"
    assert client.get(f"{API}/sessions").json() == [] or all(
        s.get("state") for s in client.get(f"{API}/sessions").json())


def test_bundle_without_p0_px_py_names_says_why_not_409(client, sim_files):
    names = [f"S{i}" for i in range(len(sim_files.session.stations))]
    r = client.post(f"{API}/bundles", content=_bundle_with_names(sim_files, names),
                    headers={"content-type": "application/zip"})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["message_code"] == "err_import_station_roles"
    assert "gantrycal solve" in body["hint"] and body["missing"] == ["P0", "PX", "PY"]
