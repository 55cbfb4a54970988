"""calib_core.transforms: conversions round trip, gimbal lock, the camera → base point map."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core.errors import InvalidInputError
from calib_core.exports import convention_values
from calib_core.transforms import (
    apply_transform,
    base_from_camera,
    check_rotation,
    check_transform,
    euler_from_rotation,
    invert_transform,
    nearest_rotation,
    quat_from_rotation,
    rotation_from_euler,
    rotation_from_quat,
    rotation_from_rotvec,
    rotvec_from_rotation,
    transform_from,
)

CONVENTIONS = ("ZYX_intrinsic", "XYZ_fixed", "XYZ_intrinsic")
angle = st.floats(-179.0, 179.0)


def _random_rotation(rng) -> np.ndarray:
    return rotation_from_rotvec(rng.normal(size=3))


@settings(max_examples=60, deadline=None)
@given(a=angle, b=st.floats(-89.9, 89.9), c=angle, conv=st.sampled_from(CONVENTIONS))
def test_euler_round_trip(a, b, c, conv):
    R = rotation_from_euler([a, b, c], conv)
    back = euler_from_rotation(R, conv)
    assert np.abs(rotation_from_euler(back, conv) - R).max() < 1e-12
    assert -90.0 <= back[1] <= 90.0  # the middle angle's branch


@pytest.mark.parametrize("conv", CONVENTIONS)
@pytest.mark.parametrize("offset_rad", [0.0, 1e-13, 1e-9, 1e-6, 1e-4, -1e-7])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_euler_exact_near_gimbal_lock(conv, offset_rad, sign):
    """At and within 1e-4 rad of a ±90° middle angle the angles still reproduce R to 1e-12 (the
    old single-formula extraction of the wizard lost ~1e-8 here and disagreed with exports)."""
    b = sign * (90.0 - np.degrees(offset_rad))
    R = rotation_from_euler([37.0, b, -123.0], conv)
    back = euler_from_rotation(R, conv)
    assert np.abs(rotation_from_euler(back, conv) - R).max() < 1e-12
    if abs(b) <= 90.0:
        assert abs(back[1] - b) < 1e-6
    else:  # just past the lock: the same rotation on the branch with |middle| ≤ 90°
        assert abs(back[1]) <= 90.0


def test_exports_and_results_use_the_same_euler_angles():
    rng = np.random.default_rng(3)
    for _ in range(20):
        R = nearest_rotation(_random_rotation(rng))  # what convention_values takes
        for key, conv in (("euler_zyx_intrinsic", "ZYX_intrinsic"),
                          ("euler_xyz_fixed", "XYZ_fixed"),
                          ("euler_xyz_intrinsic", "XYZ_intrinsic")):
            # one extraction (to rounding: convention_values re-projects R first)
            assert np.abs(convention_values(R, key) - euler_from_rotation(R, conv)).max() < 1e-10


def test_euler_refuses_a_non_rotation_and_an_unknown_convention():
    with pytest.raises(InvalidInputError, match="not a proper rotation"):
        euler_from_rotation(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidInputError, match="unknown Euler convention"):
        euler_from_rotation(np.eye(3), "ZXZ")


def test_quaternion_and_rotation_vector_round_trips_including_pi():
    rng = np.random.default_rng(5)
    Rs = [_random_rotation(rng) for _ in range(20)]
    Rs += [rotation_from_rotvec([np.pi, 0, 0]), rotation_from_rotvec([0, 0, np.pi - 1e-9]),
           np.eye(3), rotation_from_rotvec([1e-14, 0, 0])]
    for R in Rs:
        q = quat_from_rotation(R)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-15
        assert np.abs(rotation_from_quat(q) - R).max() < 1e-12
        v = rotvec_from_rotation(R)
        assert np.linalg.norm(v) <= np.pi + 1e-12
        assert np.abs(rotation_from_rotvec(v) - R).max() < 1e-12


def test_transform_helpers():
    rng = np.random.default_rng(7)
    R, t = _random_rotation(rng), rng.normal(size=3) * 100
    M = transform_from(R, t)
    assert np.array_equal(check_transform(M), M)
    p = rng.normal(size=(5, 3)) * 300
    assert np.abs(apply_transform(invert_transform(M), apply_transform(M, p)) - p).max() < 1e-10
    with pytest.raises(InvalidInputError, match="4×4"):
        check_transform(np.eye(3))
    with pytest.raises(InvalidInputError, match="NaN"):
        check_rotation(np.full((3, 3), np.nan))
    noisy = R + 1e-3 * rng.normal(size=(3, 3))
    assert np.abs(nearest_rotation(noisy) @ nearest_rotation(noisy).T - np.eye(3)).max() < 1e-12


def test_base_from_camera_is_the_documented_map():
    """base = M[:3, :3]·p + M[:3, 3] + tcp, for a rigid cam2tool and an affine map alike."""
    rng = np.random.default_rng(11)
    M = transform_from(_random_rotation(rng), rng.normal(size=3) * 50)
    affine = M.copy()
    affine[:3, :3] *= 1 - 300e-6  # a sensor-scale-corrected camera_to_commanded
    tcp = np.array([400.0, -120.0, 80.0])
    pts = rng.normal(size=(7, 3)) * 200
    for m in (M, affine):
        want = np.array([m[:3, :3] @ p + m[:3, 3] + tcp for p in pts])
        assert np.abs(base_from_camera(m, pts, tcp) - want).max() < 1e-12
        assert base_from_camera(m, pts[0], tcp).shape == (1, 3)
    assert base_from_camera(M, np.zeros((0, 3)), tcp).shape == (0, 3)
