"""The facts the wizard used to mirror (issue 13): corner and station names, the suggested
move, the step list (GET /options) and the simulator's station targets (GET /sim) come from
their one definition in core (calib_core.board/plan/verify/simulate) and backend/workflow."""

from __future__ import annotations

import numpy as np

from backend import workflow
from calib_core.board import CORNER_NAMES
from calib_core.plan import DEFAULT_STEP_MM, PAPER_STATIONS, paper_plan
from calib_core.simulate import (
    EXTRA_STATION_OFFSET_MM,
    VERIFICATION_OFFSETS_MM,
    simulate_session,
    verification_station_tcps,
)
from calib_core.verify import VERIFICATION_STATIONS

from .conftest import API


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
    from pathlib import Path

    app = (Path(__file__).resolve().parents[2] / "frontend" / "app.js").read_text("utf-8")
    for copy in ('["A", "B", "C", "D"]', '["P0", "PX", "PY"]', '"V1"', "[-25, -15, 0]",
                 "[20, 20, 30]", '"vtouch", "vcapture"', "= 40;"):
        assert copy not in app, copy
