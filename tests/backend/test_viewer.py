"""backend/viewer.py and backend/viser_relay.py: the 3D view follows a session and is served
on the app's own port (viser server on 127.0.0.1, port 0)."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import Settings
from backend.viewer import decimate_cloud, error_colour, vector_scale
from backend.viser_relay import client_html


@pytest.fixture
def client(tmp_path):
    app = create_app(Settings(data_dir=tmp_path / "data", viewer_port=0))
    with TestClient(app) as c:
        yield c


def _flow(c, solve=True, verify=True) -> str:
    sid = c.post("/api/v1/sessions", json={"operator": "ada"}).json()["id"]
    for k in "ABCD":
        assert c.put(f"/api/v1/sessions/{sid}/touches/{k}", json={"from_robot": True}).is_success
    p0 = c.get("/api/v1/sim").json()["p0_tcp"]
    for name, d in (("P0", (0, 0, 0)), ("PX", (40, 0, 0)), ("PY", (0, 40, 0))):
        r = c.put(f"/api/v1/sessions/{sid}/stations/{name}",
                  json={"capture": True, "tcp": list(np.add(p0, d))})
        assert r.is_success, r.text
    if solve:
        assert c.post(f"/api/v1/sessions/{sid}/solve", json={}).is_success
    if verify:
        for k in "ABCD":
            assert c.put(f"/api/v1/sessions/{sid}/verification/touches/{k}",
                         json={"from_robot": True}).is_success
        centre = c.get("/api/v1/sim").json()["suggested_tcp"]
        assert c.put(f"/api/v1/sessions/{sid}/verification/stations/V1",
                     json={"capture": True, "tcp": centre}).is_success
        assert c.post(f"/api/v1/sessions/{sid}/verify", json={}).is_success
    return sid


def test_decimate_drops_nan_and_caps_the_count():
    cloud = np.random.default_rng(0).normal(size=(544, 728, 3)).astype(np.float32)
    cloud[::3, ::5] = np.nan
    pts = decimate_cloud(cloud, 10_000)
    assert pts.dtype == np.float32 and pts.shape[1] == 3
    assert len(pts) <= 10_000 and np.isfinite(pts).all()


def test_error_colours_and_vector_scale():
    assert error_colour(0.0, 0.2)[1] > error_colour(0.0, 0.2)[0]  # green
    assert error_colour(0.3, 0.2) == (255, 0, 40)  # red beyond the tolerance
    assert vector_scale(0.08) == 200.0  # 0.08 mm drawn ≈ 16 mm
    assert vector_scale(0.0) == 1.0


def test_viewer_follows_the_session_and_updates_in_place(client):
    viewer = client.app.state.viewer
    assert viewer is not None and viewer.port
    sid = _flow(client, solve=False, verify=False)
    viewer.focus(sid)
    viewer.redraw()
    names = set(viewer._drawn)
    assert {"/touches/cal/A", "/stations/cal_P0", "/stations/cal_P0/camera/cloud",
            "/stations/cal_PY/camera/centres", "/gantry/axes"} <= names
    assert viewer._drawn["/stations/cal_P0/camera"] == ("cam", None)  # not solved yet
    cloud_key = viewer._drawn["/stations/cal_P0/camera/cloud"]

    assert client.post(f"/api/v1/sessions/{sid}/solve", json={}).is_success
    viewer.redraw()
    # same node names; the camera frame now carries cam2tool; the cloud was not resent
    assert viewer._drawn["/stations/cal_P0/camera"][1] is not None
    assert viewer._drawn["/stations/cal_P0/camera/cloud"] == cloud_key

    other = _flow(client)
    viewer.focus(other)
    viewer.redraw()
    assert any(n.startswith("/verification/p") for n in viewer._drawn)
    assert "/verification/scale" in viewer._drawn
    labels = [n for n in viewer._drawn if n.endswith("_label") and "/verification/" in n]
    assert 1 <= len(labels) <= 3
    viewer.focus(None)
    viewer.redraw()
    assert not viewer._drawn  # every node of the old drawing removed
    # deleting the session in view drops the focus (the broker's "session"/"deleted" event)
    viewer.focus(other)
    assert client.delete(f"/api/v1/sessions/{other}").is_success
    assert viewer._focus is None


def test_relay_serves_the_installed_client_and_its_websocket(client):
    r = client.get("/viser/")
    assert r.status_code == 200 and r.content == client_html()
    assert client.put("/viser/focus", json={"session_id": None}).status_code == 200
    with client.websocket_connect("/viser", subprotocols=["viser-v1.1.1"]) as ws:
        assert ws.accepted_subprotocol == "viser-v1.1.1"
        first = ws.receive_bytes()  # viser sends its scene/GUI state on connect
        assert len(first) > 0


def test_cloud_colours_shade_the_station_colour_and_never_turn_white():
    # a white board on a grey table: drawn with the image's own grey the board would be white
    # points on the viewer's white background (the "white rectangle"); shading keeps it coloured
    from backend.viewer import cloud_colours, decimate_indices

    cloud = np.ones((40, 50, 3), np.float32)
    image = np.full((40, 50), 90, np.uint8)
    image[10:30, 10:40] = 230  # paper
    idx = decimate_indices(cloud, 10_000)
    col = cloud_colours(image, idx, (31, 119, 180), 40 * 50)
    assert col.shape == (len(idx), 3) and col.dtype == np.uint8
    board = col[(image.reshape(-1)[idx] == 230)]
    table = col[(image.reshape(-1)[idx] == 90)]
    assert (board == (31, 119, 180)).all()  # the full station colour, not white
    assert (table.astype(int).sum(axis=1) < board.astype(int).sum(axis=1)[0]).all()
    flat = cloud_colours(None, idx, (31, 119, 180), 40 * 50)
    assert (flat == (31, 119, 180)).all()


def test_scene_labels_follow_the_wizard_language():
    from backend.viewer import LABELS, Viewer

    v = Viewer(store=None)
    assert set(LABELS["en"]) == set(LABELS["zh-CN"])
    assert "verification" in v._txt("verification", scale="200", half="0.1", tol="0.2")
    v.set_language("zh-CN")
    assert v._txt("solved").startswith("已求解") and v._dirty.is_set()
    v.set_language("fr")  # unknown: English
    assert v._txt("base") == "base"


def test_scene_notes_are_wrapped_to_fit_the_view():
    """The walkthrough saw the verification note cut off at the view's right edge ("(tole"):
    every note, filled with the widest numbers it shows, stays within CAPTION_COLUMNS."""
    from backend.viewer import CAPTION_COLUMNS, LABELS, Viewer, caption_columns

    assert caption_columns("ab\n验证") == 4  # the widest line; a CJK character is two columns
    v = Viewer(store=None)
    for lang in LABELS:
        v.set_language(lang)
        for key in ("uncal", "solved", "verification"):
            text = v._txt(key, scale="1000", half="0.25", tol="0.5")
            assert caption_columns(text) <= CAPTION_COLUMNS, (lang, key, text)
