"""Board.drawing_geometry (what the wizard draws the board from) is the board model the
touches, the solve, the detector and the print use — for every board the product accepts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calib_core.board import CORNER_NAMES, Board
from calib_core.board_print import board_sheet
from calib_core.lift import fit_board_model
from calib_core.pipeline import analyse_station, touch_observations
from calib_core.session import Session, Station
from calib_core.simulate import RigConfig, SimRig

BOARDS = [
    Board(),
    Board(cols=5, rows=9),
    Board(cols=2, rows=2, spacing_mm=5.0, diameter_mm=3.0),
    Board(cols=6, rows=10, spacing_mm=7.5, diameter_mm=5.0),  # even rows: C, D on odd rows
    Board(cols=7, rows=13, spacing_mm=15.0, diameter_mm=11.0, polarity="light_on_dark"),
    Board(cols=3, rows=64, spacing_mm=20.0, diameter_mm=4.0),
]


def _id(b: Board) -> str:
    return f"{b.cols}x{b.rows}-{b.spacing_mm:g}-{b.polarity}"


def _rotation(model: np.ndarray, fitted: np.ndarray) -> np.ndarray:
    """The proper rotation taking the model (N, 3) onto its fitted copy (Kabsch)."""
    a, b = model - model.mean(0), fitted - fitted.mean(0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    return Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T


@pytest.mark.parametrize("board", BOARDS, ids=_id)
def test_geometry_is_the_board_model(board):
    g = json.loads(json.dumps(board.drawing_geometry()))  # what the server sends
    q = board.points_mm()
    np.testing.assert_array_equal(np.array(g["centres_mm"]), q[:, :2])
    assert np.all(q[:, 2] == 0.0)
    assert (g["diameter_mm"], g["polarity"]) == (board.diameter_mm, board.polarity)
    assert [c["name"] for c in g["corners"]] == list(CORNER_NAMES)
    # the corners as the touches and the solve take them: Session.make_touch → (row, col) →
    # touch_observations' point index → Board.points_mm (diagnostics, solve, consistency)
    session = Session(board=board)
    touches = [session.make_touch([0.0, 0.0, 0.0], corner=c["name"]) for c in g["corners"]]
    obs = touch_observations(board, touches)
    for c, t, o in zip(g["corners"], touches, obs, strict=True):
        assert (c["row"], c["col"]) == tuple(t.circle)
        assert c["index"] == o.index == board.corner_index(c["name"])
        np.testing.assert_array_equal(c["centre_mm"], q[o.index, :2])
        assert board.corner_name(c["index"]) == c["name"]
    # A is the origin; B along +x from A; C, D at the far row (+y)
    a, b, c_, d = (np.array(c["centre_mm"]) for c in g["corners"])
    np.testing.assert_array_equal(a, [0.0, 0.0])
    assert b[0] > a[0] and b[1] == a[1] and c_[1] == d[1] > a[1] and d[0] > c_[0]


@pytest.mark.parametrize("board", BOARDS[:2] + BOARDS[4:5], ids=_id)
def test_outline_is_the_printed_one(board):
    o = board.drawing_geometry()["outline_mm"]
    q = board.points_mm()
    m = board.diameter_mm / 2 + board.quiet_zone_mm
    assert o == pytest.approx({"x_min": q[:, 0].min() - m, "y_min": q[:, 1].min() - m,
                               "x_max": q[:, 0].max() + m, "y_max": q[:, 1].max() + m})
    # the print's cut line (paper mm, y down) mapped back to the board frame
    sheet = board_sheet(board, paper="A3")
    rect = next(s.args for s in sheet.shapes if s.kind == "rect" and s.args.get("w"))
    ox, oy = sheet.origin_mm
    printed = {"x_min": rect["x"] - ox, "x_max": rect["x"] + rect["w"] - ox,
               "y_min": oy - (rect["y"] + rect["h"]), "y_max": oy - rect["y"]}
    assert printed == pytest.approx(o, abs=1e-9)


@pytest.mark.parametrize("board", [Board(cols=5, rows=9),
                                   Board(cols=4, rows=6, polarity="light_on_dark")], ids=_id)
def test_geometry_is_what_the_detector_finds(board):
    """Detected + lifted centres of a simulated capture fit the served centres rigidly (a
    wrong index order cannot) with the served face towards the camera (a mirrored grid
    fits with it away), and the served corners are where the simulator puts them."""
    rig = SimRig(RigConfig(board=board), seed=3)
    cap = rig.capture(rig.tcp_centred())
    got = analyse_station(Station("P0", cap.tcp_reported, cap.cloud, cap.image), board)
    assert got.detection.found, got.detection.reason
    g = board.drawing_geometry()
    model = np.c_[np.array(g["centres_mm"]), np.zeros(board.count)]
    ok = np.isfinite(got.centres_cam).all(axis=1)
    assert ok.sum() >= 0.9 * board.count
    fitted, _ = fit_board_model(got.centres_cam, model)
    resid = np.linalg.norm(fitted[ok] - got.centres_cam[ok], axis=1)
    assert resid.max() < 0.3, resid.max()  # mm; the default rig's depth noise is ~0.05 mm
    # handedness (a planar grid fits its mirror image too): the served +z, towards whoever
    # looks at the drawing's face, points at the camera (camera z looks into the scene)
    R = _rotation(model, fitted)
    assert R[2, 2] < -0.9, R[:, 2]
    mirrored = model * [-1.0, 1.0, 1.0]
    assert _rotation(mirrored, fit_board_model(got.centres_cam, mirrored)[0])[2, 2] > 0.9
    for c in g["corners"]:
        true = rig.true_corner_base(c["name"])
        served = rig.board2base[:3, :3] @ [*c["centre_mm"], 0.0] + rig.board2base[:3, 3]
        np.testing.assert_allclose(served, true, atol=1e-9, err_msg=c["name"])
