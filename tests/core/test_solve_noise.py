"""Noise model from the data, block-eliminated joint solve, refusal of undetermined results.

Against the synthetic truth of tests/core/synthetic.py (true camera-frame centres plus
Gaussian noise of stated σ); tolerances are stated at each assertion.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core.errors import InvalidInputError
from calib_core.joint import JointProblem
from calib_core.pipeline import noise_from_meta
from calib_core.plan import recommended_plan
from calib_core.solve import (
    NoiseModel,
    TouchObservation,
    UncertainSolutionError,
    _keep_two_per_axis,
    solve,
)
from calib_core.transforms import rotation_angle_deg, rotation_from_rotvec, rotvec_from_rotation

from .synthetic import P0, PAPER_TCPS, observe, random_rig

TRUE = dict(cam_sigma=0.01, rob_sigma=0.005, touch_sigma=0.03)  # unlike the default prior
REC_TCPS = recommended_plan(P0).tcps
EN = json.loads((Path(__file__).resolve().parents[2] / "frontend" / "i18n" / "en.json")
                .read_text(encoding="utf-8"))


def _session(seed, tcps=PAPER_TCPS, **kw):
    rng = np.random.default_rng(seed)
    board, R, T, b = random_rig(rng)
    st, to = observe(rng, board, R, T, b, tcps, **(kw or TRUE))
    return st, to, R, T


def _fill(code, params):
    return EN[f"msg.{code}"].format(**params)


# ------------------------------------------------------------------------- block solve
def test_block_elimination_equals_the_dense_least_squares():
    """θ, the rotation information and the leverages of the Schur-complement solve match a
    dense solve of the same whitened rows (to 1e-9 relative), with random weights."""
    rng = np.random.default_rng(4)
    board, R, T, b = random_rig(rng)
    st, to = observe(rng, board, R, T, b, PAPER_TCPS + [P0 + [30, 30, 20]], **TRUE)
    C = np.array([s.centres_cam for s in st])
    vis = np.ones(C.shape[:2], bool)
    vis[1, 5] = vis[2, 7] = False
    C[~vis] = 0
    tcps = np.array([s.tcp for s in st])
    tk = np.array([t.index for t in to])
    tb = np.array([t.base for t in to])
    w_cam = np.where(vis, rng.uniform(0.3, 1, vis.shape), 0)
    w_touch = rng.uniform(0.2, 1, (len(to), 3))
    Rp = rotation_from_rotvec(rng.normal(size=3) * 1e-3) @ R
    p = JointProblem(C, vis, tcps, tk, tb, w_cam, w_touch, 0.01, 0.005, 0.03)
    theta, theta_d, D, _, _ = p.linear_solution(Rp)
    S, K = len(st), p.K
    for a in range(3):
        rows, y = [], []
        for i, (s, k) in enumerate(zip(p.cam_s, p.cam_col, strict=True)):
            r = np.zeros(1 + S + K)
            r[[0, 1 + s, 1 + S + k]] = [1, 1, -1]
            rows.append(r * p.cam_scale[i])
            y.append(-(Rp @ p.c_obs[i])[a] * p.cam_scale[i])
        for s in range(S):
            r = np.zeros(1 + S + K)
            r[1 + s] = 1 / 0.005
            rows.append(r)
            y.append(tcps[s, a] / 0.005)
        for j, k in enumerate(p.touch_col):
            r = np.zeros(1 + S + K)
            r[1 + S + k] = p.touch_scale[j, a]
            rows.append(r)
            y.append(tb[j, a] * p.touch_scale[j, a])
        A, y = np.array(rows), np.array(y)
        dense = np.linalg.lstsq(A, y, rcond=None)[0]
        np.testing.assert_allclose(theta[:, a], dense, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(p.Z[a][0, 0], np.linalg.inv(A.T @ A)[0, 0], rtol=1e-9)
    R2, theta2, H, theta_d2, PD = p.optimize_rotation(Rp)
    h_cam, h_rob, h_touch = p.leverages(H, theta_d2, PD)
    # the hat matrix has trace = number of unknowns: 3 axes × (1 + S + K) plus 3 rotations
    total = h_cam.sum() + h_rob.sum() + h_touch.sum()
    assert total == pytest.approx(3 * (1 + S + K) + 3, rel=1e-9)
    assert np.all((h_cam >= -1e-12) & (h_cam <= 1 + 1e-12))


# ------------------------------------------------------------------------- noise model
def test_variance_components_are_estimated_at_the_recommended_plan():
    """14 stations, 4 touches: camera, robot and touch σ each estimated, median over 20 seeds
    within 15 % (camera, robot) and 30 % (touch: 12 values per session) of the truth."""
    est = []
    for seed in range(20):
        st, to, _, _ = _session(seed, REC_TCPS)
        r = solve(st, to)
        assert r.noise["source"] == {"camera": "estimated", "robot": "estimated",
                                     "touch": "estimated"}
        est.append([r.noise["camera_mm"], r.noise["robot_mm"], r.noise["touch_mm"]])
    med = np.median(est, axis=0)
    assert med[0] == pytest.approx(0.01, rel=0.15)
    assert med[1] == pytest.approx(0.005, rel=0.15)
    assert med[2] == pytest.approx(0.03, rel=0.30)


def test_prior_where_the_data_have_no_redundancy_and_when_told():
    st, to, _, _ = _session(0)
    one = solve(st, to[:1], noise=NoiseModel(touch_mm=0.05))
    assert one.noise["source"]["touch"] == "prior" and one.noise["touch_mm"] == 0.05
    fixed = solve(st, to, noise=NoiseModel(0.02, 0.04, estimate=False))
    assert fixed.noise["source"] == {"camera": "estimated", "robot": "prior", "touch": "prior"}
    assert (fixed.noise["robot_mm"], fixed.noise["touch_mm"]) == (0.02, 0.04)
    assert fixed.to_dict()["noise"]["prior"]["robot_mm"] == 0.02


def test_prior_and_data_disagreeing_is_a_finding_with_its_sentence():
    st, to, _, _ = _session(1, REC_TCPS, cam_sigma=0.01, rob_sigma=0.005, touch_sigma=0.09)
    r = solve(st, to, noise=NoiseModel(touch_mm=0.02))
    d = next(d for d in r.diagnostics if d.code == "noise_touch_mismatch")
    assert d.severity == "warning" and 0.05 < d.value < 0.15
    body = d.to_dict()
    assert body["params"]["setting"] == "0.020"
    assert _fill("noise_touch_mismatch", body["params"]) == body["message"]
    assert "the setting says 0.020 mm" in body["message"]
    ok = solve(st, to, noise=NoiseModel(robot_mm=0.005, touch_mm=0.08))
    assert not [d for d in ok.diagnostics if d.code.startswith("noise_")]


@pytest.mark.parametrize("prior", [NoiseModel(0.002, 0.02), NoiseModel(0.03, 0.02),
                                   NoiseModel(0.01, 0.01), NoiseModel(0.01, 0.1)],
                         ids=["robot0.002", "robot0.03", "touch0.01", "touch0.1"])
def test_uncertainty_is_honest_and_accuracy_near_the_oracle_with_mismatched_priors(prior):
    """Paper plan, 80 seeds, truth robot 0.005 / touch 0.03 / camera 0.01 mm. Per axis the
    true error is within 2σ in 88–99 % of cases (≈ 95 %; measured 91–96 %), and the median
    errors stay within 1.2× of the least squares told the true σ (measured ≤ 1.15×)."""
    inside_T, inside_R, err, orc = [], [], [], []
    for seed in range(80):
        st, to, R, T = _session(seed)
        r = solve(st, to, noise=prior)
        o = solve(st, to, noise=NoiseModel(0.005, 0.03, 0.01, estimate=False))
        inside_T.append(np.abs(r.T - T) < 2 * r.translation_sigma_mm)
        inside_R.append(np.abs(np.degrees(rotvec_from_rotation(r.R @ R.T)))
                        < 2 * r.rotation_sigma_deg)
        err.append([rotation_angle_deg(r.R, R), np.linalg.norm(r.T - T)])
        orc.append([rotation_angle_deg(o.R, R), np.linalg.norm(o.T - T)])
    assert 0.88 <= np.mean(inside_T) <= 0.99
    assert 0.85 <= np.mean(inside_R) <= 0.99
    ratio = np.median(err, axis=0) / np.median(orc, axis=0)
    assert np.all(ratio < 1.2), ratio


def test_noise_settings_from_meta_are_checked():
    n = noise_from_meta({"robot_repeatability_mm": 0.004, "touch_sigma_mm": "0.05"})
    assert (n.robot_mm, n.touch_mm) == (0.004, 0.05)
    assert noise_from_meta({}) == NoiseModel()
    for bad in (0, -1, 7, "x", float("nan")):
        with pytest.raises(InvalidInputError, match="touch_sigma_mm must be a number") as e:
            noise_from_meta({"touch_sigma_mm": bad})
        assert e.value.fields["message_code"] == "err_noise_setting_range"
        assert _fill("err_noise_setting_range", e.value.fields["params"]) == e.value.message


# ------------------------------------------------------------------------- refusals
def test_no_axis_loses_all_its_touch_weight():
    w = np.array([[1.0, 0.1, 0.0], [0.2, 0.0, 0.9], [0.0, 0.05, 1.0]])
    res = np.array([[0.0, 0.3, 0.1], [1.0, 0.2, 0.0], [2.0, 0.9, 0.1]])
    kept = _keep_two_per_axis(w, res)
    assert np.all((kept >= 0.5).sum(axis=0) >= 2)
    assert kept[1, 1] == 1.0 and kept[0, 1] == 1.0  # the two closest on y
    assert kept[0, 0] == 1.0 and kept[1, 0] == 1.0  # x: 0 (closest) kept, 1 restored
    # two gross touches out of four on one axis (beyond what any robust weight can sort out):
    # no confident wrong number — the touch scatter is measured, said, and widens the 1σ
    st, to, R, T = _session(3)
    to[0].base = to[0].base + [0, 0, 1.5]
    to[1].base = to[1].base + [0, 0, -1.2]
    r = solve(st, to)
    assert r.noise["touch_mm"] > 0.3  # measured 0.63 mm (truth 0.03 plus the two mistakes)
    assert any(d.code == "noise_touch_mismatch" for d in r.diagnostics)
    assert np.all(np.abs(r.T - T) < 2 * r.translation_sigma_mm)


@pytest.mark.parametrize("method", ["lsq", "paper"])
def test_mirrored_corner_names_are_refused_with_the_reason(method):
    """A↔B and C↔D swapped (a board seen mirrored): T came out 8·10¹² mm with 1σ 718 km
    before; now it is a typed error naming the touches."""
    st, to, _, _ = _session(0, cam_sigma=0.01, rob_sigma=0.01, touch_sigma=0.02)
    idx = {t.label: t.index for t in to}
    swap = {"A": "B", "B": "A", "C": "D", "D": "C"}
    mirrored = [TouchObservation(idx[swap[t.label]], t.base, t.label) for t in to]
    with pytest.raises(UncertainSolutionError, match="not determined") as e:
        solve(st, mirrored, method=method)
    body = e.value.to_dict()
    assert body["code"] == "uncertain_solution" and body["what"] == "translation"
    assert body["value"] > 1.0
    assert body["reason"]["code"] == "uncertain_touches_disagree"
    assert "corner names" in body["hint"]
    assert _fill(body["message_code"], body["params"]) == body["message"]
    h = body["hint_items"][0]
    assert _fill(h["code"], h["params"]) == h["message"] == body["hint"]


def test_translation_longer_than_two_metres_is_refused():
    rng = np.random.default_rng(0)
    board, R, _, b = random_rig(rng)
    T = np.array([2500.0, 0, 0])
    st, to = observe(rng, board, R, T, b, PAPER_TCPS, cam_sigma=0.005, rob_sigma=0.005,
                     touch_sigma=0.01)
    with pytest.raises(UncertainSolutionError, match="more than 2000 mm") as e:
        solve(st, to)
    body = e.value.to_dict()
    assert body["what"] == "translation_length"
    assert _fill(body["message_code"], body["params"]) == body["message"]


def test_a_weak_rotation_is_refused_not_returned():
    """Moves of 10.5 mm in a near-degenerate direction pair with large camera noise: the
    rotation's 1σ exceeds 1°, so no result."""
    rng = np.random.default_rng(1)
    board, R, T, b = random_rig(rng)
    tcps = [P0, P0 + [10.5, 0, 0], P0 + [10, 3.9, 0]]
    st, to = observe(rng, board, R, T, b, tcps, cam_sigma=2.0, rob_sigma=0.5, touch_sigma=0.5)
    with pytest.raises(UncertainSolutionError) as e:
        solve(st, to)
    assert e.value.fields["what"] in ("rotation", "translation")


@settings(max_examples=50, deadline=None)
@given(n=st.integers(1, 8), seed=st.integers(0, 10_000))
def test_keep_two_per_axis_property(n, seed):
    """Any weights: every axis keeps min(2, n) touches at weight ≥ 0.5, others unchanged."""
    rng = np.random.default_rng(seed)
    w = rng.uniform(0, 1, (n, 3)) ** 4
    res = rng.normal(size=(n, 3))
    kept = _keep_two_per_axis(w, res)
    assert np.all((kept >= 0.5).sum(axis=0) >= min(2, n))
    changed = kept != w
    assert np.all(kept[changed] == 1.0)


def test_exact_centres_keep_the_joint_solve_well_conditioned():
    """Exact centres drive the camera σ to the floor; the rotation must not suffer for it.

    With the floor at 0.1 µm the camera rows outweighed the touches 10⁶-fold and the
    Gauss–Newton rotation lost accuracy (benchmark oracle: z rotation 2.3× its own 1σ; here the
    rotation moved by up to 1.8σ against the same solve told a camera σ of 10 µm; 0.005σ at the
    1 µm floor). Exact data leave no camera error, so both must give the same R (to 2 % of σ).
    """
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(4):
        board, R, T, b = random_rig(rng)
        stations, touches = observe(rng, board, R, T, b, PAPER_TCPS, rob_sigma=0.015,
                                    touch_sigma=0.09)
        floor = solve(stations, touches, noise=NoiseModel(0.015, 0.09, estimate=False))
        told = solve(stations, touches,
                     noise=NoiseModel(0.015, 0.09, camera_mm=0.01, estimate=False))
        d = rotation_angle_deg(floor.R, told.R) / float(np.linalg.norm(told.rotation_sigma_deg))
        worst = max(worst, d)
    assert worst < 0.02, worst
