"""Every route, the mounted /viser ones included, follows the token rule; error bodies carry
no library reprs or server paths."""

from __future__ import annotations

import re
import warnings

import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute
from starlette.routing import Mount

from backend.app import create_app
from backend.config import Settings

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

TOKEN = "s3cret-token"
WRITES = {"POST", "PUT", "PATCH", "DELETE"}
LEAK = re.compile(r"<[\w.]+ object at 0x|<\w+\.\w+: \d+>|\bb'\\x|site-packages|Traceback|"
                  r"/root/|/home/|/tmp/")


def all_routes(routes, prefix=""):
    """(path, methods, route) of every route: included routers (FastAPI keeps each as one
    entry) spread out with their prefix, mounts listed as mounts."""
    for r in routes:
        inner = getattr(r, "original_router", None)
        if inner is not None:
            yield from all_routes(inner.routes, prefix + r.include_context.prefix)
        elif isinstance(r, Mount):
            yield prefix + r.path, {"MOUNT"}, r
        else:
            yield prefix + r.path, set(getattr(r, "methods", None) or {"WEBSOCKET"}), r


@pytest.fixture(scope="module")
def app_with_viewer(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("sec") / "data", token=TOKEN,
                        viewer=True, viewer_port=0)
    app = create_app(settings)
    with TestClient(app, raise_server_exceptions=False) as c:
        yield app, c


def _concrete(path: str) -> str:
    return re.sub(r"\{[^}]+\}", lambda m: "1" if "id" in m.group(0) and "calibration" in
                  m.group(0) else "x", path)


def test_every_route_is_enumerated(app_with_viewer):
    app, _ = app_with_viewer
    paths = {(p, frozenset(m)) for p, m, _ in all_routes(app.router.routes)}
    flat = {p for p, _ in paths}
    for p in ("/api/v1/transform", "/api/v1/sessions/{session_id}/touches/{corner}",
              "/viser/focus", "/viser/", "/viser", "/api/v1/bundles"):
        assert p in flat, sorted(flat)
    assert any(m == {"MOUNT"} for _, m in paths)  # the static wizard


def test_every_write_route_needs_the_token(app_with_viewer):
    app, c = app_with_viewer
    writes = [(p, m) for p, ms, r in all_routes(app.router.routes)
              if isinstance(r, APIRoute) for m in ms & WRITES]
    assert len(writes) >= 15 and ("/viser/focus", "PUT") in writes, writes
    for path, method in writes:
        url = _concrete(path)
        r = c.request(method, url, json={})
        assert r.status_code == 401, (method, path, r.status_code, r.text[:200])
        assert r.headers.get("www-authenticate") == "Bearer"
        r = c.request(method, url, json={}, headers={"Authorization": "Bearer wrong"})
        assert r.status_code == 403, (method, path, r.status_code)
        r = c.request(method, url, json={}, headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code not in (401, 403), (method, path, r.text[:200])


def test_reads_are_open_and_the_viewer_socket_is_read_only_scene(app_with_viewer):
    app, c = app_with_viewer
    reads = [p for p, ms, r in all_routes(app.router.routes)
             if isinstance(r, APIRoute) and "GET" in ms and "{" not in p
             and not p.endswith("/events")]
    for path in reads:
        r = c.get(path)
        assert r.status_code not in (401, 403), path
    sockets = [p for p, _, r in all_routes(app.router.routes)
               if isinstance(r, APIWebSocketRoute)]
    assert sockets == ["/viser"]  # the 3D scene relay: pictures only, no session writes


def test_viser_focus_caps_the_session_id(app_with_viewer):
    _, c = app_with_viewer
    auth = {"Authorization": f"Bearer {TOKEN}"}
    r = c.put("/viser/focus", json={"session_id": "x" * 1_000_000}, headers=auth)
    assert r.status_code == 422
    assert c.put("/viser/focus", json={"session_id": "abc"}, headers=auth).status_code == 200
    assert c.put("/viser/focus", json={"session_id": "abc"}).status_code == 401


@pytest.mark.parametrize("case", [
    ("PUT", "stations/P0", {"files": {"image": ("P0.png", b"\x89PNG\r\n\x1a\n" + b"\0" * 40),
                                      "cloud": ("P0.npy", b"\x93NUMPY\x01\x00\x10\x00{'descr'"
                                                          b": f(),}")}}),
    ("PUT", "stations/P0", {"files": {"image": ("a.tif", b"II*\x00" + b"\xff" * 60),
                                      "cloud": ("c.tif", b"II*\x00" + b"\x07" * 60)}}),
    ("PUT", "stations/P0", {"files": {"image": ("a.png", b""), "cloud": ("c.npz", b"PK\3\4")}}),
])
def test_error_bodies_carry_no_library_reprs_or_server_paths(tmp_path, case):
    settings = Settings(data_dir=tmp_path / "data", viewer=False, source="upload")
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        sid = c.post("/api/v1/sessions", json={"operator": "ada"}).json()["id"]
        for k, b in {"A": [0, 0, 0], "B": [36, 0, 0], "C": [0, 120, 0], "D": [36, 120, 0]
                     }.items():
            c.put(f"/api/v1/sessions/{sid}/touches/{k}", json={"base": b})
        method, tail, kw = case
        r = c.request(method, f"/api/v1/sessions/{sid}/{tail}", **kw)
        assert 400 <= r.status_code < 500, r.text
        assert not LEAK.search(r.text), r.text
        assert str(tmp_path) not in r.text
