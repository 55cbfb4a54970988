"""expected_error_mm against a Monte-Carlo of the small-angle error model it states."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core.expected_error import expected_error_mm, working_distance_mm


def _rot(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _monte_carlo(M, s_rot_deg, s_t, d, n, rng):
    q = M[:3, :3] @ [0, 0, d]
    th = rng.normal(size=(n, 3)) * np.radians(s_rot_deg)
    dt = rng.normal(size=(n, 3)) * s_t
    err = np.cross(th, q) + dt
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), d=st.floats(100, 1500))
def test_matches_monte_carlo_within_2_percent(seed, d):
    rng = np.random.default_rng(seed)
    M = np.eye(4)
    M[:3, :3] = _rot(rng)
    M[:3, 3] = rng.normal(size=3) * 50
    s_rot = rng.uniform(0.001, 0.05, 3)
    s_t = rng.uniform(0.005, 0.2, 3)
    mc = _monte_carlo(M, s_rot, s_t, d, 200_000, rng)
    assert abs(expected_error_mm(M, s_rot, s_t, d) - mc) / mc < 0.02


def test_rotation_about_the_optical_axis_moves_no_point_on_it():
    M = np.eye(4)
    assert expected_error_mm(M, [0, 0, 1.0], [0, 0, 0], 500) == 0.0
    # 0.01° about x at 500 mm: 500 · 0.01·π/180 = 0.0873 mm
    assert abs(expected_error_mm(M, [0.01, 0, 0], [0, 0, 0], 500) - 0.087266) < 1e-5


def test_working_distance_ignores_holes():
    c = [np.array([[0, 0, 400.0], [0, 0, np.nan]]), np.array([[1, 1, 500.0]]), None]
    assert working_distance_mm(c) == 450.0
    assert working_distance_mm([None]) is None
