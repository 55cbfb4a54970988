"""Gross mistakes named before the solve (calib_core.consistency).

Each mistake is injected into 20 seeded synthetic sessions (true camera-frame centres plus
noise, no rendering) for the paper plan (P0, PX, PY) and the recommended plan (14 stations; 5
seeds in the default suite, 20 with ``make test-mistakes``);
the right code must come back on ≥ 95 % of them, the fix applied must give the clean answer
(the clean data back exactly; a dropped or re-labelled touch: cam2tool within 0.2° and 1 mm of
the truth), and no clean session (20 seeds × 2 plans,
realistic noise) may be accused. A few rendered simulator sessions check the whole pipeline
(detect → lift → refuse with the code → --apply-fix's apply_fix → the truth).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from calib_core.board import Board
from calib_core.consistency import (
    InconsistentDataError,
    analyse,
    apply_fix,
    apply_fix_observations,
)
from calib_core.plan import recommended_plan
from calib_core.solve import StationObservation, TouchObservation, solve
from calib_core.transforms import rotation_angle_deg, rotation_from_rotvec

P0 = np.array([300.0, 200.0, 0.0])
PLANS = {"paper": [P0, P0 + [40, 0, 0], P0 + [0, 40, 0]],
         "recommended": recommended_plan(P0).tcps}
SEEDS = range(20)
# the recommended plan (14 stations) costs ~0.2 s per mistaken session: the default suite runs
# 5 seeds of it, `make test-mistakes` (GANTRYCAL_MISTAKE_SWEEP=1) all 20
PLAN_SEEDS = {"paper": SEEDS,
              "recommended": SEEDS if os.environ.get("GANTRYCAL_MISTAKE_SWEEP") else range(5)}
NOISE = {"cam_sigma": 0.04, "rob_sigma": 0.01, "touch_sigma": 0.05}  # realistic, mm


def rig(seed: int, board: Board):
    """A camera looking down at a board on the table ~470 mm below (cam2tool R, T mm)."""
    rng = np.random.default_rng(seed)
    down = np.diag([1.0, -1.0, -1.0])  # camera z along base −z
    R = rotation_from_rotvec(rng.normal(size=3) * 0.05) @ down @ rotation_from_rotvec(
        [0, 0, rng.uniform(-np.pi, np.pi)])
    T = rng.normal(size=3) * 30 + [0, 0, 80]
    tilt = rotation_from_rotvec(rng.normal(size=3) * 0.02)
    q = board.points_mm()
    b = (q - q.mean(0)) @ tilt.T + P0 + T + [0, 0, -470.0]
    return rng, R, T, b


def observe(rng, board, R, T, b, tcps):
    stations = []
    for i, t in enumerate(tcps):
        actual = np.asarray(t, float) + rng.normal(size=3) * NOISE["rob_sigma"]
        c = (b - actual - T) @ R + rng.normal(size=b.shape) * NOISE["cam_sigma"]
        stations.append(StationObservation(("P0", "PX", "PY")[i] if i < 3 else f"S{i}", t, c))
    touches = [TouchObservation(board.corner_index(k),
                                b[board.corner_index(k)] + rng.normal(size=3)
                                * NOISE["touch_sigma"], k) for k in "ABCD"]
    return stations, touches


NAMES = {"corners_mirrored": {"A": "C", "B": "D", "C": "A", "D": "B"},
         "corners_rotated_180": {"A": "D", "B": "C", "C": "B", "D": "A"},
         "corners_columns_reversed": {"A": "B", "B": "A", "C": "D", "D": "C"}}


def inject(mistake, board, b, stations, touches, rng):
    """The data as the operator's mistake leaves it."""
    st, to = list(stations), list(touches)
    if mistake in NAMES:  # touched the board's other corner under each name
        base = {t.label: t.base for t in touches}
        to = [TouchObservation(t.index, base[NAMES[mistake][t.label]], t.label) for t in to]
    elif mistake == "touch_is_other_corner":  # touch C taken on corner D
        to[2] = TouchObservation(to[2].index, to[3].base + rng.normal(size=3) * 0.05, "C")
    elif mistake == "touch_on_neighbour_circle":  # A touched on circle (1, 0)
        to[0] = TouchObservation(to[0].index, b[board.index(1, 0)] + rng.normal(size=3) * 0.05,
                                 "A")
    elif mistake == "stations_swapped":
        a, c = st[1], st[2]
        st[1], st[2] = (StationObservation(a.name, c.tcp, a.centres_cam),
                        StationObservation(c.name, a.tcp, c.centres_cam))
    elif mistake == "move_sign_flipped":
        s = st[2]
        st[2] = StationObservation(s.name, 2 * st[0].tcp - s.tcp, s.centres_cam)
    elif mistake == "station_tcp_stale":
        s = st[2]
        st[2] = StationObservation(s.name, s.tcp + [120.0, -90.0, 0.0], s.centres_cam)
    elif mistake == "station_tcp_copied":
        st[2] = StationObservation(st[2].name, st[1].tcp, st[2].centres_cam)
    elif mistake in ("cloud_units_m", "cloud_units_in"):
        f = 1000.0 if mistake.endswith("_m") else 25.4
        st = [StationObservation(s.name, s.tcp, s.centres_cam / f) for s in st]
    elif mistake == "camera_left_handed":
        st = [StationObservation(s.name, s.tcp, s.centres_cam * [-1, 1, 1]) for s in st]
    return st, to


EXPECTED = {"corners_mirrored": "corners_mirrored",
            "corners_rotated_180": "corners_rotated_180",
            "corners_columns_reversed": "corners_columns_reversed",
            "touch_is_other_corner": "touch_is_other_corner",
            "touch_on_neighbour_circle": "touch_on_neighbour_circle",
            "stations_swapped": "stations_swapped", "move_sign_flipped": "move_sign_flipped",
            "station_tcp_stale": "station_tcp_stale", "station_tcp_copied": "station_tcp_stale",
            "cloud_units_m": "cloud_units", "cloud_units_in": "cloud_units",
            "camera_left_handed": "camera_left_handed"}
NO_FIX = {"station_tcp_stale", "station_tcp_copied"}


def _same_data(touches, stations, clean_touches, clean_stations) -> bool:
    """The fixed data are the clean data (a fix that undoes the mistake exactly)."""
    if len(touches) != len(clean_touches) or len(stations) != len(clean_stations):
        return False
    by_index = sorted(touches, key=lambda t: t.index)
    return all(t.index == c.index and np.allclose(t.base, c.base)
               for t, c in zip(by_index, sorted(clean_touches, key=lambda t: t.index),
                               strict=True)) and all(
        np.allclose(s.tcp, c.tcp) and np.allclose(s.centres_cam, c.centres_cam, atol=1e-9)
        for s, c in zip(stations, clean_stations, strict=True))


def _near_truth(stations, touches, R, T) -> bool:
    res = solve(stations, touches)
    return rotation_angle_deg(res.R, R) < 0.2 and np.linalg.norm(res.T - T) < 1.0


TOUCH_FIXES = {"touch_is_other_corner", "touch_on_neighbour_circle"}  # a touch less / another


@pytest.mark.parametrize("plan", list(PLANS))
@pytest.mark.parametrize("mistake", list(EXPECTED))
def test_each_mistake_is_named_and_its_fix_gives_the_clean_answer(mistake, plan):
    board = Board(cols=4, rows=10) if mistake == "corners_rotated_180" else Board()
    named, fixed = 0, 0
    seeds = PLAN_SEEDS[plan]
    need = math.ceil(0.95 * len(seeds))
    for seed in seeds:
        rng, R, T, b = rig(seed, board)
        stations, touches = observe(rng, board, R, T, b, PLANS[plan])
        st, to = inject(mistake, board, b, stations, touches, rng)
        report = analyse(board, to, st)
        assert report.checked and not report.consistent, (seed, report.to_dict())
        if report.finding is None or report.finding.code != EXPECTED[mistake]:
            continue
        named += 1
        if mistake in NO_FIX:
            assert report.fix is None
            continue
        if report.fix is None:
            continue
        to2, st2 = apply_fix_observations(report.fix, board, to, st)
        assert analyse(board, to2, st2).consistent, seed
        if mistake in TOUCH_FIXES:  # the touch is dropped or kept as the circle it was on
            if plan == "paper":
                assert _near_truth(st2, to2, R, T), seed
        else:
            assert _same_data(to2, st2, touches, stations), seed
        fixed += 1
    assert named >= need, f"{mistake}/{plan}: named on {named}/{len(seeds)}"
    if mistake not in NO_FIX:
        assert fixed >= need, f"{mistake}/{plan}: fix offered and clean on {fixed}/{len(seeds)}"


@pytest.mark.parametrize("plan", list(PLANS))
def test_no_clean_session_is_accused(plan):
    for board in (Board(), Board(cols=4, rows=10)):
        for seed in SEEDS:  # clean sessions are cheap (one fit): always all 20
            rng, R, T, b = rig(seed, board)
            stations, touches = observe(rng, board, R, T, b, PLANS[plan])
            report = analyse(board, touches, stations)
            assert report.checked and report.consistent, (seed, report.to_dict())
            assert report.worst_mm < 0.5


def test_at_touch_time_a_mirror_is_named_with_p0_and_three_corners():
    """Before PX/PY: a reflection of the names shows (the TCP at P0 ends up behind the board);
    which reflection (rows or columns) needs a move, so no fix is offered yet."""
    board = Board()
    hits = 0
    for seed in SEEDS:
        rng, R, T, b = rig(seed, board)
        stations, touches = observe(rng, board, R, T, b, PLANS["paper"][:1])
        st, to = inject("corners_mirrored", board, b, stations, touches, rng)
        clean = analyse(board, touches[:3], stations)
        assert clean.checked and clean.consistent
        report = analyse(board, to[:3], st)
        if report.finding is not None and report.finding.code == "corners_mirrored":
            hits += 1
            assert {a.code for a in report.alternatives} <= {"corners_columns_reversed"}
            assert report.fix is None or not report.alternatives
    assert hits >= 19


def test_one_touch_merely_off_is_left_to_the_solver():
    board = Board()
    rng, R, T, b = rig(3, board)
    stations, touches = observe(rng, board, R, T, b, PLANS["paper"])
    touches[1] = TouchObservation(touches[1].index, touches[1].base + [0, 0, 15.0], "B")
    report = analyse(board, touches, stations)
    assert report.consistent and report.note["code"] == "one_touch_off"


def test_two_independent_mistakes_are_not_explained_by_one():
    board = Board()
    rng, R, T, b = rig(4, board)
    stations, touches = observe(rng, board, R, T, b, PLANS["paper"])
    st, to = inject("stations_swapped", board, b, stations, touches, rng)
    st, to = inject("corners_mirrored", board, b, st, to, rng)
    report = analyse(board, to, st)
    assert not report.consistent and report.finding is None and report.fix is None
    err = report.error()
    assert err.fields["mistake"] == "no_single_mistake" or err.fields["mistake"] is None
    assert err.fields["problems"] and "no single mistake explains it" in err.message


def test_too_little_data_says_nothing():
    board = Board()
    rng, R, T, b = rig(5, board)
    stations, touches = observe(rng, board, R, T, b, PLANS["paper"])
    assert not analyse(board, touches[:2], stations).checked
    assert not analyse(board, touches, []).checked


# ---------------------------------------------------------------------------------------------
# rendered simulator sessions through the pipeline


def test_clean_rendered_real_sessions_are_not_accused():
    from calib_core.pipeline import calibrate
    from calib_core.simulate import rig_config, simulate_session

    for seed in (1,):
        session, _ = simulate_session(seed, config=rig_config("real", seed=seed),
                                      verification=False)
        assert calibrate(session).consistency["consistent"]


@pytest.mark.parametrize("mistake,code,realism", [
    ("corners_mirrored", "corners_mirrored", "real"),
    ("left_handed", "camera_left_handed", "real"),
    ("touch_neighbour", "touch_on_neighbour_circle", "ideal"),
])
def test_rendered_session_is_refused_with_the_code_and_the_fix_gives_the_truth(mistake, code,
                                                                                realism):
    """``realism="real"``: the harsher renderer (vignetting, distortion, depth field, ...)."""
    from calib_core.pipeline import calibrate
    from calib_core.simulate import rig_config, simulate_session

    session, truth = simulate_session(7, config=rig_config(realism, seed=7),
                                      verification=False, mistake=mistake)
    with pytest.raises(InconsistentDataError) as e:
        calibrate(session)
    assert e.value.fields["mistake"] == code
    fix = e.value.fields["fix"]
    assert fix is not None and e.value.fields["message_code"]
    apply_fix(session, fix)
    out = calibrate(session)
    assert out.consistency["consistent"]
    true = np.asarray(truth["cam2tool"])
    assert rotation_angle_deg(out.result.R, true[:3, :3]) < 0.05
    assert np.linalg.norm(out.result.T - true[:3, 3]) < 0.3


def _station_centres(rng, board, n):
    """Camera-frame centres of n board poses: noisy, some mirrored, holes, some too sparse."""
    out = []
    for i in range(n):
        R = rotation_from_rotvec(rng.normal(size=3))
        c = board.points_mm() @ R.T + rng.uniform(-100, 100, 3) + [0, 0, 450]
        c = c + rng.normal(size=c.shape) * 0.02
        if i % 4 == 1:
            c = c * [-1.0, 1.0, 1.0]  # a mirrored cloud: the face turns away
        c[rng.random(len(c)) < (0.95 if i % 5 == 3 else 0.2)] = np.nan
        out.append(c)
    return out


def test_batched_station_shapes_equal_the_per_station_fit():
    """station_shapes (one batch) gives what station_shape gives station by station."""
    from calib_core.consistency import station_shape, station_shapes

    rng = np.random.default_rng(5)
    board = Board()
    centres = _station_centres(rng, board, 23)
    got = station_shapes(board, centres)
    want = [station_shape(board, c) for c in centres]
    assert [g is None for g in got] == [w is None for w in want]
    assert any(w is None for w in want) and any(w and not w.faces_camera for w in want)
    for g, w in zip(got, want, strict=True):
        if w is None:
            continue
        np.testing.assert_allclose(g.R, w.R, atol=1e-12)
        np.testing.assert_allclose(g.t, w.t, atol=1e-9)  # mm
        assert math.isclose(g.rms_mm, w.rms_mm, abs_tol=1e-12)
        assert math.isclose(g.scale, w.scale, rel_tol=1e-12)
        assert g.faces_camera == w.faces_camera
