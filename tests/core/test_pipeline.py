"""End to end on the simulated rig: detect → lift → solve → verify against ground truth."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from calib_core.diagnostics import check_touches
from calib_core.errors import DegenerateDataError
from calib_core.formats import write_bundle
from calib_core.pipeline import analyse_station, calibrate
from calib_core.plan import max_step_mm, paper_plan, recommended_plan
from calib_core.simulate import RigConfig, simulate_session
from calib_core.transforms import nearest_rotation, rotation_angle_deg


@pytest.fixture(scope="module")
def sim():
    return simulate_session(7)


def errors(result, truth):
    X = np.array(truth["cam2tool"])
    return rotation_angle_deg(nearest_rotation(result.R), X[:3, :3]), np.linalg.norm(
        result.T - X[:3, 3]
    )


def test_lsq_plane_matches_ground_truth(sim):
    session, truth = sim
    out = calibrate(session)
    rot, t = errors(out.result, truth)
    # default noise, paper protocol: bench median 0.014° / 0.09 mm; bound at ~4σ of one session
    assert rot < 0.06 and t < 0.4
    assert out.verification is not None and out.verification.passed
    assert len(out.verification.points) == 16
    assert all(s.circles_found == 44 for s in out.stations)
    for tc in out.touch_checks:
        assert tc["ok"], tc["message"]


def test_lifted_centres_match_true_centres(sim):
    session, truth = sim
    a = analyse_station(session.stations[0], session.board)
    true = np.array(truth["stations"][0]["true_centres_cam"])
    err = np.linalg.norm(a.centres_cam - true, axis=1)
    assert np.median(err) < 0.01  # mm; measured ≈ 0.0025
    assert a.valid_fraction > 0.99 and a.rigidity["rms_mm"] < 0.02


def test_paper_method_runs_on_the_same_session(sim):
    session, truth = sim
    out = calibrate(session, method="paper", lift="bilinear")
    rot, t = errors(out.result, truth)
    assert rot < 0.1 and t < 0.8


def test_gross_touch_is_named(sim):
    session, truth = simulate_session(8, config=RigConfig(gross_touch_errors={"C": (0, -1.0, 0)}),
                                      verification=False)
    out = calibrate(session)
    msgs = [d.message for d in out.result.diagnostics if d.code == "touch_outlier"]
    assert any(re.search(r"corner C is (0\.9\d|1\.0\d) mm off along −Y", m)
               and "touch C again" in m for m in msgs), msgs
    bad = [tc for tc in out.touch_checks if not tc["ok"]]
    assert [tc["corner"] for tc in bad] == ["C"]


def test_touch_check_with_two_and_three_touches(sim):
    session, _ = sim
    t = session.touches
    assert all(c["ok"] for c in check_touches(session.board, t[:2]))
    # three touches only check distances: the error must lie along A→C to be visible
    along = (t[2].base - t[0].base) / np.linalg.norm(t[2].base - t[0].base)
    bad = [type(x)(x.base + 0.8 * along, x.circle, x.corner) for x in t[2:3]]
    res = check_touches(session.board, [t[0], t[1], bad[0]])
    assert [c["ok"] for c in res] == [True, True, False]
    assert "touch C again" in res[2]["message"]


def test_grid_not_found_is_a_clear_error(sim):
    import copy

    session = copy.deepcopy(sim[0])
    st = session.stations[1]
    st.image = np.full_like(st.image, 128)
    a = analyse_station(st, session.board)
    assert not a.detection.found and a.warnings[0].startswith("grid not found")
    with pytest.raises(DegenerateDataError, match="station PX: the grid was not found"):
        calibrate(session)


def test_plans_and_max_step(sim):
    session, truth = simulate_session(9, verification=False)
    a = analyse_station(session.stations[0], session.board)
    step = max_step_mm(a.detection.centres_px, a.centres_cam, (728, 544),
                       diameter_mm=session.board.diameter_mm)
    assert 25 < step < 60
    assert len(recommended_plan([0, 0, 0], step_mm=step).tcps) == 14
    assert paper_plan([0, 0, 0]).names == ["P0", "PX", "PY"]


def test_cli_solve_json_and_errors(tmp_path, sim):
    session, truth = sim
    path = write_bundle(session, tmp_path / "s", ground_truth=truth)
    r = subprocess.run([sys.executable, "-m", "calib_core", "solve", str(path), "--json",
                        "--robot-repeatability", "0.004", "--touch-sigma", "0.05"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("cam2tool", "R", "T", "verification", "diagnostics", "warnings", "noise"):
        assert key in d
    assert d["noise"]["prior"] == {"robot_mm": 0.004, "touch_mm": 0.05, "camera_mm": None}
    r = subprocess.run([sys.executable, "-m", "calib_core", "solve", str(path),
                        "--touch-sigma", "0"], capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "touch_sigma_mm must be a number" in r.stderr
    assert set(d["verification"]) >= {"mean_mm", "rms_mm", "max_mm", "points"}
    assert np.allclose(np.array(d["cam2tool"])[:3, :3], d["R"])
    r = subprocess.run([sys.executable, "-m", "calib_core", "solve", str(tmp_path / "nope")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "error:" in r.stderr
    r = subprocess.run([sys.executable, "-m", "calib_core", "solve", str(path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "PASS" in r.stdout and "cam2tool" in r.stdout
    assert "noise (1σ per axis, mm): camera" in r.stdout


def test_core_is_pure():
    code = (
        "import sys, calib_core, calib_core.pipeline, calib_core.formats, calib_core.simulate, "
        "calib_core.options; bad = [m for m in ('fastapi', 'pydantic', 'viser', 'starlette', "
        "'uvicorn') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_fit_board_option_keeps_measured_rigidity(sim):
    session, truth = sim
    out = calibrate(session, fit_board=True)
    rot, t = errors(out.result, truth)
    assert rot < 0.06 and t < 0.4
    # the rigidity diagnostic describes the measured centres, not the fitted model (0 by design)
    assert all(s.rigidity["rms_mm"] > 1e-4 for s in out.stations)


def test_calibrate_is_its_three_steps_and_verifies_through_the_runtime_map():
    """calibrate == analyse_stations → solve_analyses → verify_analyses; with corrections the
    verification is eq. 21 on raw points through camera_to_commanded (what /transform does)."""
    from calib_core.options import SolveOptions
    from calib_core.pipeline import (
        analyse_stations,
        calibrate,
        solve_analyses,
        touch_observations,
        verify_analyses,
    )
    from calib_core.simulate import RigConfig, simulate_session
    from calib_core.verify import verify

    session, _ = simulate_session(4, config=RigConfig(sensor_scale_ppm=300.0))
    opts = SolveOptions(method="lsq", lift="plane", correct_sensor_scale=True)
    whole = calibrate(session, options=opts)
    analyses = analyse_stations(session.stations, session.board, opts)
    result, _ = solve_analyses(session, analyses, opts)
    assert np.array_equal(result.cam2tool, whole.result.cam2tool)
    assert result.options["solve_options"] == opts.to_dict()
    v_an = analyse_stations(session.verification_stations, session.board, opts)
    v = verify_analyses(result, session.board, session.verification_touches, v_an,
                        tolerance_mm=0.2)
    assert v.to_dict() == whole.verification.to_dict()
    M = result.camera_to_commanded()
    assert not np.array_equal(M, result.cam2tool)  # the correction is on
    raw = verify(M, touch_observations(session.board, session.verification_touches),
                 [a.observation() for a in v_an if a.usable], tolerance_mm=0.2)
    assert raw.max_mm == v.max_mm
