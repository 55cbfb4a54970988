"""Sensor scale, squareness, axis scale estimates and the gross-protocol-mistake errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core.errors import DegenerateDataError
from calib_core.plan import recommended_plan
from calib_core.solve import StationObservation
from calib_core.systematics import check_move_signs, check_protocol, estimate_systematics

from .synthetic import P0, PAPER_TCPS, observe, random_rig


def axis_matrix(squareness_deg=0.0, scale_ppm=(0, 0, 0)):
    a = np.radians(squareness_deg)
    A = np.eye(3)
    A[:, 1] = [np.sin(a), np.cos(a), 0.0]  # Y turned toward +X
    return A * (1 + np.asarray(scale_ppm) * 1e-6)


def observe_systematic(seed, tcps, *, sensor_ppm=0.0, A=None, rob=0.01, cam=0.002):
    rng = np.random.default_rng(seed)
    board, R, T, b = random_rig(rng)
    A = np.eye(3) if A is None else A
    stations = []
    for i, t in enumerate(tcps):
        actual = A @ np.asarray(t, float) + rng.normal(size=3) * rob
        c = (b - actual - T) @ R * (1 + sensor_ppm * 1e-6) + rng.normal(size=b.shape) * cam
        stations.append(StationObservation(f"S{i}", t, c))
    return board, stations


def test_sensor_scale_recovered_within_sigma():
    board, st = observe_systematic(1, recommended_plan(P0).tcps, sensor_ppm=300.0)
    s = estimate_systematics(st, board)
    assert abs(s.sensor_scale_ppm - 300) < max(3 * s.sensor_scale_ppm_sigma, 20)
    assert any(sev == "warning" and "ppm too large" in m["message"] for sev, m, *_ in s.sentences)


def test_squareness_and_axis_scale_recovered_with_recommended_plan():
    A = axis_matrix(0.05, (0, 400, 0))
    hits = []
    for seed in range(20):
        board, st = observe_systematic(seed, recommended_plan(P0, step_mm=60).tcps, A=A)
        s = estimate_systematics(st, board)
        # Y turned 0.05° toward +X: the X–Y angle is 89.95°, squareness = angle − 90° = −0.05°
        err = s.gantry_squareness_deg["XY"] + 0.05
        hits.append(abs(err) < 3 * s.gantry_squareness_deg_sigma["XY"])
        hits.append(abs(s.axis_scale_ppm["Y"] - 400) < 3 * s.axis_scale_ppm_sigma["Y"])
        assert s.gantry_squareness_deg_sigma["XY"] < 0.02
    assert np.mean(hits) > 0.8


def test_three_stations_say_when_they_cannot_tell():
    board, st = observe_systematic(2, PAPER_TCPS, rob=0.05)
    s = estimate_systematics(st, board, robot_sigma_mm=0.05)
    assert any("cannot tell" in m["message"] for _, m, *_ in s.sentences)


def test_py_moved_along_x_is_an_error():
    rng = np.random.default_rng(0)
    board, R, T, b = random_rig(rng)
    st, _ = observe(rng, board, R, T, b, [P0, P0 + [40, 0, 0], P0 + [40.5, 0.5, 0]])
    st[2].tcp = P0 + [0, 40, 0]  # the operator recorded a Y move but jogged X
    with pytest.raises(DegenerateDataError, match="saw S1 and S2 move the same way"):
        check_protocol(st)


def test_metres_declared_as_mm_is_an_error():
    rng = np.random.default_rng(0)
    board, R, T, b = random_rig(rng)
    st, _ = observe(rng, board, R, T, b, PAPER_TCPS)
    for s in st:
        s.centres_cam = s.centres_cam / 1000.0
    with pytest.raises(DegenerateDataError, match="metres declared as mm"):
        check_protocol(st)


def test_wrong_sign_move_is_named():
    rng = np.random.default_rng(0)
    board, R, T, b = random_rig(rng)
    st, _ = observe(rng, board, R, T, b, PAPER_TCPS + [P0 + [30, 30, 20]], cam_sigma=0.002)
    st[3].tcp = 2 * P0 - st[3].tcp
    with pytest.raises(DegenerateDataError, match="S3: its move looks recorded with the wrong"):
        check_move_signs(st)
    st[3].tcp = 2 * P0 - st[3].tcp
    check_move_signs(st)  # the correct session passes


def test_axis_matrix_estimate_recovers_squareness_and_scale():
    from calib_core.systematics import estimate_axis_matrix

    A = axis_matrix(0.05, (200, -300, 0))
    errs = []
    for seed in range(10):
        board, st = observe_systematic(seed, recommended_plan(P0, step_mm=60).tcps, A=A)
        A_est = estimate_axis_matrix(st)
        errs.append(np.abs(A_est[:2, :2] - A[:2, :2]).max())
        assert np.array_equal(A_est[2], [0, 0, 1]) and np.array_equal(A_est[:, 2], [0, 0, 1])
    # robot 0.01 mm over ±60 mm moves: entries within ~3σ ≈ 3e-4
    assert np.median(errs) < 3e-4


def test_axis_matrix_needs_x_and_y_moves():
    from calib_core.systematics import estimate_axis_matrix

    board, st = observe_systematic(0, [P0, P0 + [40, 0, 0], P0 + [0, 0, 40]])
    with pytest.raises(DegenerateDataError, match="both X and Y"):
        estimate_axis_matrix(st)


def test_sensor_scale_correction_through_the_pipeline():
    from calib_core.pipeline import calibrate
    from calib_core.simulate import RigConfig, simulate_session

    X_err = {}
    for ppm in (0.0, 300.0):
        session, truth = simulate_session(5, config=RigConfig(sensor_scale_ppm=ppm))
        X = np.array(truth["cam2tool"])
        for corr in (False, True):
            out = calibrate(session, correct_sensor_scale=corr)
            X_err[(ppm, corr)] = np.linalg.norm(out.result.T - X[:3, 3])
            if corr:
                applied = out.result.options["corrections"]["sensor_scale_ppm"]
                assert abs(applied - ppm) < 10
    # the scale error soaks into T (≈ 300e-6 × 470 mm ≈ 0.14 mm); the correction removes it
    assert X_err[(300.0, False)] > X_err[(0.0, False)] + 0.08
    assert X_err[(300.0, True)] < 1.2 * X_err[(0.0, False)] + 0.01


@pytest.mark.parametrize(
    ("mistake", "match"),
    [
        ("py_along_x", "PY: the camera saw it move the same way as PX"),
        ("metres_as_mm", "clouds are in m, not mm"),
        ("sign_flip", "PY: its recorded move from P0 .* has the wrong sign"),
    ],
)
def test_simulated_protocol_mistakes_are_clear_errors(mistake, match):
    from calib_core.pipeline import calibrate
    from calib_core.simulate import simulate_session

    tcps = None
    if mistake == "sign_flip":  # needs a fourth station to tell which move is flipped
        p0 = np.array([300.0, 200.0, 100.0])
        tcps = [p0, p0 + [40, 0, 0], p0 + [0, 40, 0], p0 + [-30, -30, 20]]
    session, truth = simulate_session(3, station_tcps=tcps, verification=False, mistake=mistake)
    assert truth["mistake"] == mistake
    with pytest.raises(DegenerateDataError, match=match):
        calibrate(session)


def test_estimates_on_a_simulated_session_within_their_sigma():
    """Rendered sim rig, recommended plan, all three systematic errors at once."""
    from calib_core.pipeline import calibrate
    from calib_core.simulate import RigConfig, simulate_session

    cfg = RigConfig(sensor_scale_ppm=300.0, squareness_deg=0.05, axis_scale_ppm=(0.0, 400.0, 0.0))
    session, truth = simulate_session(21, config=cfg, station_tcps=recommended_plan(
        cfg.p0_tcp).tcps, verification=False)
    s = calibrate(session).systematics
    assert abs(s.sensor_scale_ppm - 300) < 3 * s.sensor_scale_ppm_sigma + 5
    # squareness: the X–Y angle is 89.95°, reported as −0.05°
    assert abs(s.gantry_squareness_deg["XY"] + 0.05) < 3 * s.gantry_squareness_deg_sigma["XY"]
    assert abs(s.axis_scale_ppm["Y"] - 400) < 3 * s.axis_scale_ppm_sigma["Y"]
    assert abs(s.axis_scale_ppm["X"]) < 3 * s.axis_scale_ppm_sigma["X"]
    assert s.gantry_squareness_deg_sigma["XY"] < 0.015


def _check_protocol_pairwise(stations):
    """check_protocol as it was before issue 10 point 5: a Python loop over every pair."""
    p0 = stations[0]
    disp = {}
    for s in stations[1:]:
        common = p0.visible & s.visible
        if common.sum() < 3:
            continue
        d = np.mean(s.centres_cam[common] - p0.centres_cam[common], axis=0)
        m = s.tcp - p0.tcp
        ratio = np.linalg.norm(d) / max(np.linalg.norm(m), 1e-12)
        if ratio < 0.05 or ratio > 20:
            return ("units", s.name)
        disp[s.name] = (d, m)
    names = list(disp)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            (di, mi), (dj, mj) = disp[names[i]], disp[names[j]]
            cam = np.degrees(np.arccos(np.clip(abs(di @ dj) / np.linalg.norm(di)
                                               / np.linalg.norm(dj), -1, 1)))
            rob = np.degrees(np.arccos(np.clip(abs(mi @ mj) / np.linalg.norm(mi)
                                               / np.linalg.norm(mj), -1, 1)))
            if cam < 15 and rob > 45:
                return ("same_way", names[i], names[j], f"{rob:.0f}")
    return None


def _direction(deg):
    a = np.radians(deg)
    return np.array([np.cos(a), np.sin(a), 0.0])


# angles on both sides of the 15° (camera) and 45° (robot) thresholds, by far and by 1e-7°
ANGLES = [0.0, 5.0, 14.9999999, 15.0, 15.0000001, 30.0, 44.9999999, 45.0, 45.0000001, 60.0,
          90.0, 180.0]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(ANGLES), st.sampled_from(ANGLES),
                          st.floats(20, 60), st.booleans()), min_size=1, max_size=12),
       st.integers(0, 2**16))
def test_check_protocol_names_what_the_pairwise_loop_named(moves, seed):
    """Same refusal (or none), same pair, as the loop over all pairs, also at the thresholds."""
    rng = np.random.default_rng(seed)
    c0 = rng.uniform(-50, 50, (6, 3)) + [0, 0, 450]
    tcp0 = np.array([300.0, 200.0, 0.0])
    stations = [StationObservation("P0", tcp0, c0)]
    for k, (cam_deg, rob_deg, length, hide) in enumerate(moves):
        c = c0 - _direction(cam_deg) * length
        if hide:  # fewer common circles: not every station's move is compared
            c[: 4 if k % 2 else 2] = np.nan
        stations.append(StationObservation(f"S{k + 1}", tcp0 + _direction(rob_deg) * length, c))
    want = _check_protocol_pairwise(stations)
    try:
        check_protocol(stations)
        got = None
    except DegenerateDataError as e:
        p = e.fields["params"]
        got = (("units", p["station"]) if e.fields["message_code"].startswith("err_units")
               else ("same_way", p["a"], p["b"], p["deg"]))
    assert got == want


def test_batched_board_scales_equal_board_rigidity():
    """board_scales_ppm (one batch) gives board_rigidity's scale_ppm station by station."""
    from calib_core.diagnostics import board_rigidity
    from calib_core.systematics import board_scales_ppm

    board, st = observe_systematic(4, recommended_plan(P0).tcps, sensor_ppm=250.0, cam=0.01)
    rng = np.random.default_rng(4)
    st = [StationObservation(s.name, s.tcp, np.where(
        rng.random((len(s.centres_cam), 1)) < (0.95 if i == 3 else 0.2), np.nan, s.centres_cam))
        for i, s in enumerate(st)]
    want = [r["scale_ppm"] for s in st if (r := board_rigidity(s.centres_cam, board))]
    assert len(want) == len(st) - 1  # station 3 has fewer than 4 circles left
    np.testing.assert_allclose(board_scales_ppm(st, board), want, rtol=0, atol=1e-6)  # ppm
