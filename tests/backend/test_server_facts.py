"""The facts the wizard used to mirror (issue 13): corner and station names, the suggested
move, the step list, the default board (GET /options), the board's drawing geometry (session
view ``board_geometry``) and the simulator's station targets (GET /sim) come from their one
definition in core (calib_core.board/plan/verify/simulate) and backend/workflow."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from backend import workflow
from calib_core.board import CORNER_NAMES, Board
from calib_core.plan import DEFAULT_STEP_MM, PAPER_STATIONS, paper_plan
from calib_core.simulate import (
    EXTRA_STATION_OFFSET_MM,
    VERIFICATION_OFFSETS_MM,
    simulate_session,
    verification_station_tcps,
)
from calib_core.verify import VERIFICATION_STATIONS

from .conftest import API, new_session

FRONTEND = Path(__file__).resolve().parents[2] / "frontend"


def test_options_serve_the_core_names_move_and_steps(upload_client):
    body = upload_client.get(f"{API}/options").json()
    assert body["corners"] == list(CORNER_NAMES) == ["A", "B", "C", "D"]
    assert body["required_stations"] == list(PAPER_STATIONS) == paper_plan([0, 0, 0]).names
    assert body["verification_stations"] == list(VERIFICATION_STATIONS)
    assert body["suggested_move_mm"] == DEFAULT_STEP_MM == paper_plan([0, 0, 0]).step_mm
    assert body["steps"] == list(workflow.STEPS)
    assert workflow.REQUIRED_STATIONS is PAPER_STATIONS and workflow.CORNERS is CORNER_NAMES
    assert workflow.RECOMMENDED_VERIFICATION_STATIONS == len(VERIFICATION_STATIONS)


def test_sim_targets_are_the_simulators_own(client):
    state = client.get(f"{API}/sim").json()
    offsets = state["station_offsets_mm"]
    assert offsets == {"P0": [0.0, 0.0, 0.0], "PX": [DEFAULT_STEP_MM, 0.0, 0.0],
                       "PY": [0.0, DEFAULT_STEP_MM, 0.0], "extra": list(EXTRA_STATION_OFFSET_MM)}
    vt = state["verification_tcps"]
    assert list(vt) == list(VERIFICATION_STATIONS)
    centred = np.asarray(state["suggested_tcp"])
    for (name, tcp), d in zip(vt.items(), VERIFICATION_OFFSETS_MM, strict=True):
        np.testing.assert_allclose(tcp, centred + d, atol=1e-9, err_msg=name)
    # the board moved: the targets follow the TCP centring it
    moved = client.post(f"{API}/sim/board", json={}).json()
    assert not np.allclose(moved["suggested_tcp"], state["suggested_tcp"])
    np.testing.assert_allclose(moved["verification_tcps"]["V1"],
                               np.asarray(moved["suggested_tcp"]) + VERIFICATION_OFFSETS_MM[0])


def test_simulate_session_uses_the_same_definitions():
    session, truth = simulate_session(3)
    assert [s.name for s in session.stations] == list(PAPER_STATIONS)
    planned = verification_station_tcps(truth["verification_tcp_centred"])
    assert [s["name"] for s in truth["verification_stations"]] == list(planned)
    p0 = np.asarray(truth["stations"][0]["tcp_commanded"])
    np.testing.assert_allclose(truth["stations"][1]["tcp_commanded"], p0 + [DEFAULT_STEP_MM, 0, 0],
                               atol=0.5)  # commanded = reported, with the robot's σ
    for s in truth["verification_stations"]:
        np.testing.assert_allclose(s["tcp_commanded"], planned[s["name"]], atol=0.5)


def test_the_wizard_does_not_mirror_them():
    app = (FRONTEND / "app.js").read_text("utf-8")
    for copy in ('["A", "B", "C", "D"]', '["P0", "PX", "PY"]', '"V1"', "[-25, -15, 0]",
                 "[20, 20, 30]", '"vtouch", "vcapture"', "= 40;"):
        assert copy not in app, copy


@pytest.mark.parametrize("board", [
    None,  # the server's default (upload source: Board())
    {"cols": 5, "rows": 9, "spacing_mm": 10.0, "diameter_mm": 6.5, "polarity": "light_on_dark"},
    {"cols": 3, "rows": 4, "spacing_mm": 20.0, "diameter_mm": 12.0},
])
def test_the_session_view_serves_its_boards_geometry(upload_client, board):
    s = new_session(upload_client, board=board)
    want = json.loads(json.dumps(Board.from_dict(board or {}).drawing_geometry()))
    assert s["board_geometry"] == want
    again = upload_client.get(f"{API}/sessions/{s['id']}").json()
    assert again["board_geometry"] == want
    assert again["setup"]["board"] == Board.from_dict(board or {}).to_dict()  # unchanged


def test_options_serve_the_default_board(upload_client):
    assert upload_client.get(f"{API}/options").json()["board"] == Board().to_dict()


def _code(path: Path) -> str:
    """A script without its comments (block and line), so a docstring may name a formula."""
    text = re.sub(r"/\*.*?\*/", "", path.read_text("utf-8"), flags=re.S)
    return re.sub(r"(^|\s)//.*", "", text)


# calib_core/board.py's formulas as a script would copy them
BOARD_FORMULAS = {
    "row parity of the asymmetric grid": r"%\s*2\b",
    "corner row/column": r"\b(rows|cols)\s*-\s*1\b",
    "point index r·cols + c": r"\*\s*[\w.]*cols\b|\bcols\s*\*",
    "in-row pitch 2·spacing": r"\b2\s*\*\s*\(?\s*c\b|\b2\s*\*\s*[\w.]*spacing",
    "a corner table": r"\bA\s*:\s*\[",
    "the default board": r"\bcols\s*:\s*4\b|\brows\s*:\s*11\b",
}


def test_no_frontend_script_copies_the_board_geometry():
    scripts = sorted(FRONTEND.glob("*.js"))
    assert {p.name for p in scripts} >= {"app.js", "board.js"}
    for path in scripts:
        code = _code(path)
        for what, pattern in BOARD_FORMULAS.items():
            m = re.search(pattern, code)
            assert m is None, f"{path.name}: {what}: {m and m.group(0)!r}"
    # the drawing takes the served geometry only: no board field reaches board.js
    board_js = _code(FRONTEND / "board.js")
    for field in (r"spacing", r"\bcols?\b", r"\brows?\b"):
        assert not re.search(field, board_js), field


def test_the_formula_patterns_catch_the_old_copy():
    """The patterns above find the copy board.js had before the server served the geometry."""
    old = """function cornerRowCol(board, corner) {
    return { A: [0, 0], B: [0, board.cols - 1], C: [board.rows - 1, 0],
             D: [board.rows - 1, board.cols - 1] }[corner]; }
  function cornerIndex(board, corner) { const [r, c] = cornerRowCol(board, corner);
    return r * board.cols + c; }
  function pointMm(board, r, c) { return [(2 * c + (r % 2)) * board.spacing_mm, r * s]; }
  const board = (S.sim && S.sim.board) || { cols: 4, rows: 11, spacing_mm: 12 };"""
    for what, pattern in BOARD_FORMULAS.items():
        assert re.search(pattern, old), what
