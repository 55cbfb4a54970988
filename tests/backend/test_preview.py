"""The live camera preview (backend/preview.py): on the simulated rig a JPEG of what the camera
sees at the current TCP with the circles found; 304 while nothing moved; bounded renders; the
rig's capture stream untouched; other sources say they have none."""

from __future__ import annotations

import time

import cv2
import numpy as np

from backend.preview import CameraPreview
from backend.sim_rig import SimulatedRig

from .conftest import API, make_client

URL = f"{API}/camera/preview.jpg"


def test_sim_preview_shows_the_board_and_follows_the_gantry(tmp_path):
    with make_client(tmp_path) as c:
        assert c.get(f"{API}/health").json()["preview"] is True
        centre = c.get(f"{API}/sim").json()["suggested_tcp"]
        c.post(f"{API}/sim/jog", json={"tcp": centre})
        r = c.get(URL)
        assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
        img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape[:2] == (544, 728)
        assert r.headers["x-circles-found"] == r.headers["x-circles-expected"] == "44"
        tcp = [float(x) for x in r.headers["x-preview-tcp"].split(",")]
        assert np.allclose(tcp, centre, atol=1e-3)
        # green rings drawn on the found centres
        green = (img[..., 1] > 150) & (img[..., 0] < 120) & (img[..., 2] < 120)
        assert green.sum() > 44 * 10
        etag = r.headers["etag"]
        assert c.get(URL, headers={"If-None-Match": etag}).status_code == 304
        preview = c.app.state.preview
        preview.min_gap_s, preview.cpu_share = 0.0, 1.0
        # far away: the board is out of view, nothing found, a new frame
        c.post(f"{API}/sim/jog", json={"tcp": [centre[0] + 400, centre[1], centre[2]]})
        r2 = c.get(URL, headers={"If-None-Match": etag})
        assert r2.status_code == 200 and r2.headers["etag"] != etag
        assert r2.headers["x-circles-found"] == "0"


def test_renders_are_bounded_and_captures_unchanged(tmp_path):
    rig = SimulatedRig(seed=3)
    twin = SimulatedRig(seed=3)
    preview = CameraPreview(rig, "sim", min_gap_s=60.0)
    f1 = preview.frame()
    rig.jog(rig.tcp + np.array([5.0, 0, 0]))  # moved, but within the gap: the cached frame
    assert preview.frame() is f1 and preview.renders == 1
    assert 59.0 < preview.due_in_s() <= 60.0  # ... and when the fresh one may be rendered
    preview.min_gap_s, preview.cpu_share = 0.0, 1.0
    preview._next_render = 0.0
    assert preview.frame().tcp != f1.tcp and preview.renders == 2
    assert preview.frame() is preview.frame() and preview.renders == 2  # still: no render
    # the preview draws no number from the rig's stream: the next capture is the twin's
    twin.jog(rig.tcp)
    assert np.array_equal(rig.capture().image, twin.capture().image)


def test_other_sources_have_no_preview(tmp_path):
    with make_client(tmp_path, source="upload") as c:
        assert c.get(f"{API}/health").json()["preview"] is False
        r = c.get(URL)
        assert r.status_code == 409
        body = r.json()
        assert body["code"] == "preview_unavailable" and body["source"] == "upload"
        assert body["message_code"] == "err_preview_unavailable"


def test_renders_are_paced_to_a_share_of_a_core():
    """After a render of d s the next waits d·(1/share − 1): at share 0.05, 19·d."""
    rig = SimulatedRig(seed=1)
    preview = CameraPreview(rig, "sim", cpu_share=0.05, min_gap_s=0.0)
    t0 = time.thread_time()
    preview.frame()
    d = time.thread_time() - t0  # CPU seconds, as the pacing counts them
    assert preview.due_in_s() == 0.0  # standing still: the cached frame is the current one
    rig.jog(rig.tcp + np.array([1.0, 0, 0]))
    due = preview.due_in_s()
    assert due <= 19 * d + 1e-3
    assert due > 19 * 0.05  # a render takes ≥ 0.05 s of CPU (~0.19 s measured)


def test_a_poll_while_moving_is_held_for_the_fresh_frame(tmp_path):
    """The route waits for the paced render instead of answering the old TCP's frame."""
    with make_client(tmp_path) as c:
        preview = c.app.state.preview
        preview.min_gap_s = 1.0
        centre = c.get(f"{API}/sim").json()["suggested_tcp"]
        c.post(f"{API}/sim/jog", json={"tcp": centre})
        c.get(URL)
        moved = [centre[0] + 2.0, centre[1], centre[2]]
        c.post(f"{API}/sim/jog", json={"tcp": moved})
        assert preview.due_in_s() > 0.0  # too soon for a new render ...
        r = c.get(URL)  # ... yet the answer is the frame at the new TCP
        assert r.status_code == 200 and preview.renders == 2
        tcp = [float(x) for x in r.headers["x-preview-tcp"].split(",")]
        assert np.allclose(tcp, moved, atol=1e-3)
