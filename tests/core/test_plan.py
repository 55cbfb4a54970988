"""Station plans (calib_core/plan.py): the verification stations after the board moved."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core.errors import DegenerateDataError
from calib_core.plan import VERIFICATION_OFFSETS, verification_plan
from calib_core.transforms import rotation_from_euler

CORNERS_BOARD = np.array([[0, 0, 0], [120, 0, 0], [120, 66, 0], [0, 66, 0]], float)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_centred_tcp_puts_the_touched_centroid_where_p0_saw_it(seed):
    """Any rigid board move, exact touches: at the centred TCP the camera sees the corners'
    centroid at the same camera-frame point as at P0 (the gantry only translates)."""
    rng = np.random.default_rng(seed)
    cam2tool = np.eye(4)
    cam2tool[:3, :3] = rotation_from_euler(rng.uniform(-180, 180, 3))
    cam2tool[:3, 3] = rng.uniform(-80, 80, 3)
    board2base = np.eye(4)
    board2base[:3, :3] = rotation_from_euler(rng.uniform(-30, 30, 3))
    board2base[:3, 3] = rng.uniform(-300, 300, 3)
    moved = np.eye(4)
    moved[:3, :3] = rotation_from_euler([rng.uniform(-15, 15), rng.uniform(-2, 2),
                                         rng.uniform(-2, 2)]) @ board2base[:3, :3]
    moved[:3, 3] = board2base[:3, 3] + rng.uniform(-60, 60, 3)
    before = CORNERS_BOARD @ board2base[:3, :3].T + board2base[:3, 3]
    after = CORNERS_BOARD @ moved[:3, :3].T + moved[:3, 3]
    p0 = rng.uniform(-500, 500, 3)
    plan = verification_plan(p0, before, after, step_mm=40.0)

    def in_cam(point_base, tcp):  # base = cam2tool · cam + tcp
        return np.linalg.solve(cam2tool[:3, :3], point_base - tcp - cam2tool[:3, 3])

    centred = plan.tcps[0] - np.array([VERIFICATION_OFFSETS[0][0] * 40.0,
                                       VERIFICATION_OFFSETS[0][1] * 40.0, 0.0])
    assert np.allclose(in_cam(after.mean(axis=0), centred), in_cam(before.mean(axis=0), p0),
                       atol=1e-9)
    assert plan.names == ["V1", "V2", "V3", "V4"]
    assert max(t[2] for t in plan.tcps) - centred[2] >= 50.0  # one station farther away


def test_verification_plan_needs_the_same_corners_before_and_after():
    with pytest.raises(DegenerateDataError, match="got 4 and 3"):
        verification_plan([0, 0, 0], CORNERS_BOARD, CORNERS_BOARD[:3])
