"""The move-length diagnostic gives its 1σ and names a deviation only when the data show one.

Simulated sessions without rendering (tests/core/synthetic.py: true centres + Gaussian noise,
robot 0.01 mm, camera 0.002 mm, touch 0.02 mm 1σ per axis); the σ comes from the noise the
solver estimates from each session, never from the truth. Tolerances: a true 0 ppm may be
named at most once in 60 seeds (3σ two-sided: 0.27 % each, the noise estimate's own scatter
widens it a little: 1 in 100 on the recommended plan) and the z-scores' spread is 1 within
0.8–1.3; a true +1000 ppm on the recommended plan (σ ≈ 230 ppm) is named "longer" in every
seed.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core import catalog
from calib_core.diagnostics import solve_diagnostics
from calib_core.move_length import SIGNIFICANT_SIGMA, move_length_ratio
from calib_core.plan import recommended_plan
from calib_core.solve import StationObservation, TouchObservation, solve

from .synthetic import P0, PAPER_TCPS, random_rig

REC_TCPS = recommended_plan(P0).tcps


def _session(seed, tcps, ppm, *, rob=0.01, cam=0.002, touch=0.02):
    """Stations whose gantry moves (1 + ppm·1e-6) × the commanded length, and 4 touches."""
    rng = np.random.default_rng(seed)
    board, R, T, b = random_rig(rng)
    stations = []
    for i, t in enumerate(tcps):
        actual = np.asarray(t, float) * (1 + ppm * 1e-6) + rng.normal(size=3) * rob
        c = (b - actual - T) @ R + rng.normal(size=b.shape) * cam
        stations.append(StationObservation(f"S{i}", t, c))
    touches = [TouchObservation(board.corner_index(n),
                                b[board.corner_index(n)] + rng.normal(size=3) * touch, n)
               for n in "ABCD"]
    return board, stations, touches


def _finding(seed, tcps, ppm, **kw):
    board, stations, touches = _session(seed, tcps, ppm, **kw)
    result = solve(stations, touches)
    (d,) = [d for d in solve_diagnostics(result, stations, board)
            if d.code == "move_length_ratio"]
    return d


@pytest.mark.parametrize("tcps", [PAPER_TCPS, REC_TCPS], ids=["paper", "recommended"])
def test_a_true_zero_is_said_to_be_noise(tcps):
    z, named = [], 0
    for seed in range(60):
        d = _finding(seed, tcps, 0.0)
        sigma = d.extra["sigma_ppm"]
        assert np.isfinite(sigma) and sigma > 0
        z.append(d.value / sigma)
        named += d.extra["message_code"] != "move_ratio_noise"
        assert d.extra["significant"] == (abs(d.value) > SIGNIFICANT_SIGMA * sigma)
    assert named <= 1, named
    assert 0.8 < np.std(z) < 1.3, np.std(z)


def test_a_true_1000_ppm_is_named_longer_with_its_sigma():
    for seed in range(30):
        d = _finding(seed, REC_TCPS, 1000.0)
        assert d.extra["message_code"] == "move_ratio_longer", (seed, d.message)
        assert abs(d.value - 1000.0) < 3 * d.extra["sigma_ppm"]
        assert f"± {d.extra['sigma_ppm']:.0f} ppm" in d.message


def test_the_walkthrough_session_says_noise_not_a_finding():
    """3 stations, 40 mm moves, ~250 ppm seen: the old text said "moves 226 ppm longer"."""
    d = _finding(3, PAPER_TCPS, 0.0)
    body = {"code": d.extra["message_code"], "params": d.extra["params"]}
    assert d.extra["message_code"] == "move_ratio_noise"
    assert "consistent with noise" in catalog.render_item(body, "en")
    assert "与噪声一致" in catalog.render_item(body, "zh-CN")
    assert d.severity == "info"


def test_a_gross_scale_is_a_warning_to_check_units():
    d = _finding(0, REC_TCPS, 5000.0)
    assert d.severity == "warning" and d.extra["message_code"] == "move_ratio_longer_check"
    d = _finding(0, REC_TCPS, -5000.0)
    assert d.extra["message_code"] == "move_ratio_shorter_check"


def test_unknown_noise_refuses_to_judge():
    board, stations, _ = _session(0, PAPER_TCPS, 0.0)
    r = move_length_ratio(stations, robot_mm=None, camera_mm=None)
    assert r is not None and np.isnan(r.sigma_ppm) and not r.significant


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), rob=st.floats(0.002, 0.05), step=st.floats(25.0, 100.0))
def test_sigma_matches_the_scatter_it_predicts(seed, rob, step):
    """Given the noise, the predicted σ is the scatter of the ratio over repeats: 40 repeats'
    standard deviation within 0.6–1.5 × σ (the 40-sample std scatters by ~11 %)."""
    tcps = [P0, P0 + [step, 0, 0], P0 + [0, step, 0], P0 + [0, 0, step]]
    ppms, sig = [], []
    for k in range(40):
        _, stations, _ = _session(seed * 100 + k, tcps, 0.0, rob=rob, touch=0.0)
        r = move_length_ratio(stations, robot_mm=rob, camera_mm=0.002)
        ppms.append(r.ppm)
        sig.append(r.sigma_ppm)
    assert 0.6 < np.std(ppms) / np.mean(sig) < 1.5
