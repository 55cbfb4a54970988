"""4×4 rigid-transform helpers and rotation conventions.

Transforms are float64 (4, 4) arrays named ``a2b`` (maps points in frame a to frame b).
Quaternions are scalar-first ``(w, x, y, z)`` unless a name says otherwise. Angles in degrees
where the name says ``_deg``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .errors import InvalidInputError

EulerConvention = Literal["ZYX_intrinsic", "XYZ_fixed", "XYZ_intrinsic"]


def check_rotation(R, *, name: str = "R", tol: float = 1e-6) -> np.ndarray:
    """Validate a proper rotation (3, 3): orthonormal, det = +1. Returns float64 copy.

    Raises
    ------
    InvalidInputError
        If the shape is wrong, values are not finite, or it is not a proper rotation.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise InvalidInputError(message_code="err_matrix_shape",
                                params={"name": name, "shape": "3×3", "actual": str(R.shape)},
                                actual_shape=R.shape)
    if not np.all(np.isfinite(R)):
        raise InvalidInputError(message_code="err_matrix_not_finite", params={"name": name})
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > tol or np.linalg.det(R) < 0:
        raise InvalidInputError(
            message_code="err_not_rotation",
            params={"name": name, "err": f"{err:.2e}", "det": f"{np.linalg.det(R):.6f}"},
        )
    return R.copy()


def check_transform(a2b, *, name: str = "transform") -> np.ndarray:
    """Validate a rigid 4×4 transform; returns a float64 copy."""
    M = np.asarray(a2b, dtype=float)
    if M.shape != (4, 4):
        raise InvalidInputError(message_code="err_matrix_shape",
                                params={"name": name, "shape": "4×4", "actual": str(M.shape)},
                                actual_shape=M.shape)
    check_rotation(M[:3, :3], name=f"{name} rotation")
    if not np.allclose(M[3], [0, 0, 0, 1]):
        raise InvalidInputError(message_code="err_transform_last_row",
                                params={"name": name, "row": str(M[3].tolist())})
    return M.copy()


def transform_from(R, t) -> np.ndarray:
    """4×4 from rotation (3, 3) and translation (3,) mm."""
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return M


def invert_transform(a2b) -> np.ndarray:
    """Inverse of a rigid transform: b2a."""
    a2b = np.asarray(a2b, dtype=float)
    R, t = a2b[:3, :3], a2b[:3, 3]
    return transform_from(R.T, -R.T @ t)


def apply_transform(a2b, points) -> np.ndarray:
    """Map points (..., 3) in frame a to frame b."""
    a2b = np.asarray(a2b, dtype=float)
    p = np.asarray(points, dtype=float)
    return p @ a2b[:3, :3].T + a2b[:3, 3]


def base_from_camera(camera2tool, points_cam, tcp) -> np.ndarray:
    """Camera-frame points (N, 3) mm → base frame (N, 3) mm, seen with the TCP at ``tcp`` (3,).

    ``base = M[:3, :3]·p + M[:3, 3] + tcp``: a gantry's tool frame has the base's axes with its
    origin at the TCP (docs/conventions.md). ``camera2tool`` (4, 4) is cam2tool, or the affine
    ``camera_to_commanded`` of a calibration solved with corrections. The one place this map is
    written (``/transform`` and its fast path use it).
    """
    M = np.asarray(camera2tool, dtype=float)
    p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    return p @ M[:3, :3].T + (M[:3, 3] + np.asarray(tcp, dtype=float).reshape(3))


def rotation_from_rotvec(rotvec) -> np.ndarray:
    """Rodrigues: rotation vector (3,) in radians → (3, 3)."""
    v = np.asarray(rotvec, dtype=float).reshape(3)
    theta = float(np.linalg.norm(v))
    if theta < 1e-12:
        K = skew(v)
        return np.eye(3) + K + 0.5 * K @ K
    k = v / theta
    K = skew(k)
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


def rotvec_from_rotation(R) -> np.ndarray:
    """Inverse Rodrigues: (3, 3) → rotation vector (3,) in radians (robust near 0 and π)."""
    q = quat_from_rotation(R)
    w, xyz = q[0], q[1:]
    s = float(np.linalg.norm(xyz))
    if s < 1e-15:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(s, w)
    return xyz / s * angle


def skew(v) -> np.ndarray:
    """Cross-product matrix [v]× of a 3-vector."""
    x, y, z = np.asarray(v, dtype=float).reshape(3)
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])


def quat_from_rotation(R) -> np.ndarray:
    """Rotation (3, 3) → unit quaternion (w, x, y, z) with w ≥ 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def rotation_from_quat(q) -> np.ndarray:
    """Unit quaternion (w, x, y, z) → rotation (3, 3). Normalises the input."""
    w, x, y, z = np.asarray(q, dtype=float).reshape(4) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# below this |(R21, R22)| the middle angle is ±90° (gimbal lock): the first and last angles are
# one rotation about one axis, the last is set to 0 and the first takes the whole turn
_GIMBAL_EPS = 1e-12


def _zyx_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """(a, b, c) rad with R = Rz(a)·Ry(b)·Rx(c), b ∈ [−90°, 90°], exact at and near gimbal lock.

    c is taken first from the last row; a and b then come from R·Rx(c)ᵀ = Rz(a)·Ry(b), whose
    entries stay well conditioned at b = ±90°, so the three angles always reproduce R (the
    two-argument method of M. Day, "Extracting Euler angles from a rotation matrix", 2012).
    """
    c = 0.0 if np.hypot(R[2, 1], R[2, 2]) < _GIMBAL_EPS else float(np.arctan2(R[2, 1], R[2, 2]))
    cc, sc = np.cos(c), np.sin(c)
    # M = R · Rx(c)ᵀ (columns 1 and 2 mix)
    m01 = R[0, 1] * cc - R[0, 2] * sc
    m11 = R[1, 1] * cc - R[1, 2] * sc
    m22 = R[2, 1] * sc + R[2, 2] * cc
    return float(np.arctan2(-m01, m11)), float(np.arctan2(-R[2, 0], m22)), c


def euler_from_rotation(R, convention: EulerConvention = "ZYX_intrinsic") -> np.ndarray:
    """Rotation → three Euler angles in degrees, in the order the convention names.

    - ``ZYX_intrinsic``: R = Rz(a)·Ry(b)·Rx(c); returns (a, b, c) — KUKA "A, B, C".
    - ``XYZ_fixed``: rotations about fixed X, then Y, then Z: R = Rz(r)·Ry(p)·Rx(w);
      returns (w, p, r) — FANUC "W, P, R" and ROS roll/pitch/yaw. Same matrix product as
      ZYX_intrinsic, angles listed in the other order.
    - ``XYZ_intrinsic``: R = Rx(a)·Ry(b)·Rz(c); returns (a, b, c).

    The middle angle lies in [−90°, 90°]; at gimbal lock the last angle (first for
    XYZ_intrinsic's mirror) is 0. The angles reproduce R to ~1e-15 everywhere, gimbal lock
    included (:func:`_zyx_from_rotation`). The one Euler extraction of the package (exports and
    solve results use it).

    Raises
    ------
    InvalidInputError
        Not a proper rotation (tolerance 1e-5), or an unknown convention.
    """
    R = check_rotation(R, tol=1e-5)
    if convention in ("ZYX_intrinsic", "XYZ_fixed"):
        zyx = np.degrees(_zyx_from_rotation(R))
        return zyx if convention == "ZYX_intrinsic" else zyx[::-1].copy()
    if convention == "XYZ_intrinsic":
        # R = Rx(a)·Ry(b)·Rz(c)  ⇔  Rᵀ = Rz(−c)·Ry(−b)·Rx(−a)
        zc, yb, xa = _zyx_from_rotation(R.T)
        return -np.degrees([xa, yb, zc])
    raise _unknown_convention(convention)


def rotation_from_euler(angles_deg, convention: EulerConvention = "ZYX_intrinsic") -> np.ndarray:
    """Inverse of :func:`euler_from_rotation` (angles in degrees, in the convention's order)."""
    a, b, c = np.radians(np.asarray(angles_deg, dtype=float).reshape(3))
    if convention == "ZYX_intrinsic":
        return _rz(a) @ _ry(b) @ _rx(c)
    if convention == "XYZ_fixed":  # (w, p, r)
        return _rz(c) @ _ry(b) @ _rx(a)
    if convention == "XYZ_intrinsic":
        return _rx(a) @ _ry(b) @ _rz(c)
    raise _unknown_convention(convention)


def _unknown_convention(convention) -> InvalidInputError:
    return InvalidInputError(message_code="err_euler_convention",
                             params={"convention": repr(convention)},
                             hint_code="hint_use_one_of",
                             hint_params={"choices": "ZYX_intrinsic, XYZ_fixed, XYZ_intrinsic"},
                             field="convention")


def rotation_angle_deg(Ra, Rb) -> float:
    """Angle of the rotation Raᵀ·Rb, in degrees (geodesic distance on SO(3))."""
    M = np.asarray(Ra, dtype=float).T @ np.asarray(Rb, dtype=float)
    c = np.clip((np.trace(M) - 1) / 2, -1.0, 1.0)
    # arccos is ill-conditioned near 0: use the skew part's norm there
    s = np.linalg.norm([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]]) / 2
    return float(np.degrees(np.arctan2(s, c)))


def nearest_rotation(M) -> np.ndarray:
    """Closest proper rotation to a 3×3 matrix in the Frobenius sense (SVD, det = +1)."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt
