"""Sub-pixel circle centre → 3D point in the camera frame, from an organized cloud.

Pixels are ``(u, v)`` = (column, row) with integer values at pixel centres (OpenCV's
convention); ``cloud[v, u]`` is the camera-frame point (mm) seen by pixel (u, v), NaN = invalid.

Methods:

- ``nearest``: the point of the rounded pixel (paper §3.1, eq. 16: index = v·W + u).
- ``bilinear``: paper §3.2, eq. 17–18. The inverse-area weights of eq. 17 equal the bilinear
  weights (w0 = (1−fu)(1−fv), ...), which stay finite at integer coordinates where an area is 0.
  NaN neighbours are dropped and the remaining weights renormalized.
- ``plane`` (default): a robust plane fitted to the valid points around the circle, intersected
  with the camera ray through the sub-pixel centre. The ray direction comes from the cloud itself:
  (x/z, y/z) of the neighbouring valid points is a smooth function of (u, v) even where depth is
  noisy, so it is fitted by a quadratic in (u, v) and evaluated at the centre. No intrinsics are
  needed and lens distortion is respected. Assumes the cloud's origin is the camera's optical
  centre (true for structured-light cameras exporting camera-frame clouds).

:func:`fit_board_model` (``SolveOptions.fit_board`` in the pipeline) then fits the rigid board
model to all lifted centres (robust Kabsch) and returns the model's centres: it averages noise
over the whole board, but trusts the printed geometry (a print scale error becomes a bias).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from .errors import InvalidInputError
from .robust import huber_weights, robust_scale
from .values import Cloud

LiftMethod = Literal["plane", "bilinear", "nearest"]  # the default first
LIFT_METHODS: tuple[str, ...] = get_args(LiftMethod)
MIN_PLANE_POINTS = 12


@dataclass
class LiftResult:
    """Lifted centres: ``points`` (N, 3) camera mm, NaN where a centre could not be lifted."""

    points: np.ndarray
    method: str
    plane_rms_mm: np.ndarray  # (N,) RMS of the local plane fit (plane method), NaN otherwise

    @property
    def valid(self) -> np.ndarray:
        return np.all(np.isfinite(self.points), axis=1)


def _check(cloud, centres_px):
    checked = Cloud.trusted(cloud)  # checked where it entered: (H, W, 3) float32 mm
    cloud = np.asarray(cloud)
    if not checked and (cloud.ndim != 3 or cloud.shape[2] != 3):
        raise InvalidInputError(message_code="err_cloud_shape",
                                params={"name": "cloud", "shape": str(cloud.shape)})
    c = np.asarray(centres_px, dtype=float)
    if c.ndim != 2 or c.shape[1] != 2:
        raise InvalidInputError(message_code="err_lift_centres_shape",
                                params={"shape": str(c.shape)})
    return cloud, c


def lift_nearest(cloud, centres_px) -> np.ndarray:
    """Eq. 16: the point of the rounded pixel; NaN outside the image or on an invalid point."""
    cloud, c = _check(cloud, centres_px)
    H, W = cloud.shape[:2]
    out = np.full((len(c), 3), np.nan)
    ok = np.all(np.isfinite(c), axis=1)
    u = np.full(len(c), -1)
    v = np.full(len(c), -1)
    u[ok] = np.rint(c[ok, 0]).astype(int)
    v[ok] = np.rint(c[ok, 1]).astype(int)
    inside = ok & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    out[inside] = cloud[v[inside], u[inside]]
    return out


def lift_bilinear(cloud, centres_px) -> np.ndarray:
    """Eq. 17–18 with bilinear (= inverse-area) weights over the 4 neighbours, NaN-aware."""
    cloud, c = _check(cloud, centres_px)
    H, W = cloud.shape[:2]
    out = np.full((len(c), 3), np.nan)
    for i, (u, v) in enumerate(c):
        if not (np.isfinite(u) and np.isfinite(v)):
            continue
        u0, v0 = int(np.floor(u)), int(np.floor(v))
        fu, fv = u - u0, v - v0
        acc = np.zeros(3)
        wsum = 0.0
        for du, dv, w in (
            (0, 0, (1 - fu) * (1 - fv)),
            (1, 0, fu * (1 - fv)),
            (0, 1, (1 - fu) * fv),
            (1, 1, fu * fv),
        ):
            uu, vv = u0 + du, v0 + dv
            if w <= 0 or not (0 <= uu < W and 0 <= vv < H):
                continue
            p = cloud[vv, uu]
            if np.all(np.isfinite(p)):
                acc += w * p
                wsum += w
        if wsum > 1e-9:
            out[i] = acc / wsum
    return out


def lift_plane(cloud, centres_px, *, radius_px: float | None = None, max_points: int = 600):
    """Plane + ray method (module docstring), vectorized over all centres.

    ``radius_px``: window radius around each centre (default 0.4 × the median distance between
    consecutive centres, ≥ 4 px); the window is subsampled on a regular grid to ≤ ``max_points``.
    Returns (points (N, 3) camera mm, plane_rms_mm (N,)).
    """
    cloud, c = _check(cloud, centres_px)
    H, W = cloud.shape[:2]
    ok = np.all(np.isfinite(c), axis=1)
    out = np.full((len(c), 3), np.nan)
    rms_out = np.full(len(c), np.nan)
    if not ok.any():
        return out, rms_out
    if radius_px is None:
        if ok.sum() >= 2:
            d = np.linalg.norm(np.diff(c[ok], axis=0), axis=1)
            radius_px = max(0.4 * float(np.median(d)), 4.0)
        else:
            radius_px = 8.0
    r = int(np.ceil(radius_px))
    step = max(1, int(np.floor(np.sqrt(np.pi * radius_px**2 / max_points))))
    dv, du = np.mgrid[-r : r + 1 : step, -r : r + 1 : step]
    disk = du**2 + dv**2 <= radius_px**2
    du, dv = du[disk], dv[disk]
    idx = np.flatnonzero(ok)
    cu = np.rint(c[idx, 0]).astype(int)
    cv_ = np.rint(c[idx, 1]).astype(int)
    uu = cu[:, None] + du[None]  # (n, M)
    vv = cv_[:, None] + dv[None]
    inside = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
    P = cloud[np.clip(vv, 0, H - 1), np.clip(uu, 0, W - 1)].astype(float)  # (n, M, 3)
    good = inside & np.all(np.isfinite(P), axis=2) & (P[..., 2] > 0)
    P = np.where(good[..., None], P, 0.0)
    # start from the points near the window's median depth: another surface in the window
    # (table behind the board edge) must not drag the first plane fit
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        z = np.where(good, P[..., 2], np.nan)
        zmed = np.nanmedian(z, axis=1)
        zmad = 1.4826 * np.nanmedian(np.abs(z - zmed[:, None]), axis=1)
    band = np.maximum(4 * np.nan_to_num(zmad), 0.5)
    w = (good & (np.abs(np.nan_to_num(z) - np.nan_to_num(zmed)[:, None]) <= band[:, None]))
    w = w.astype(float)
    # robust plane per window: weighted PCA, Huber re-weighting, hard cut at 4σ
    for _ in range(4):
        wsum = np.maximum(w.sum(1), 1e-12)
        m = (w[..., None] * P).sum(1) / wsum[:, None]
        X = P - m[:, None]
        cov = np.einsum("nm,nmi,nmj->nij", w, X, X) / wsum[:, None, None]
        _, vecs = np.linalg.eigh(cov)
        n = vecs[:, :, 0]  # smallest eigenvalue → normal
        dist = np.einsum("nmi,ni->nm", X, n)
        absd = np.where(w > 0, np.abs(dist), np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            s = np.maximum(1.4826 * np.nan_to_num(np.nanmedian(absd, axis=1)), 1e-6)
        u = np.abs(dist) / s[:, None]
        w = np.where(good & (u < 4), np.minimum(1.0, 2.0 / np.maximum(u, 1e-12)), 0.0)
    inl = w > 0
    n_inl = inl.sum(1)
    rms = np.sqrt((np.where(inl, dist**2, 0).sum(1)) / np.maximum(n_inl, 1))
    # ray direction (x/z, y/z) as a quadratic in the pixel offset, evaluated at the centre
    a = uu - c[idx, 0][:, None]
    b = vv - c[idx, 1][:, None]
    M = np.stack([np.ones_like(a), a, b, a * a, a * b, b * b], axis=2)  # (n, M, 6)
    z = np.where(inl, P[..., 2], 1.0)
    rays = P[..., :2] / z[..., None]
    wi = inl.astype(float)
    AtA = np.einsum("nm,nmi,nmj->nij", wi, M, M) + np.eye(6) * 1e-9
    Atb = np.einsum("nm,nmi,nmj->nij", wi, M, rays)
    coef = np.linalg.solve(AtA, Atb)  # (n, 6, 2)
    d = np.concatenate([coef[:, 0, :], np.ones((len(idx), 1))], axis=1)  # (n, 3)
    denom = np.einsum("ni,ni->n", n, d)
    fine = (n_inl >= MIN_PLANE_POINTS) & (np.abs(denom) > 1e-9)
    t = np.einsum("ni,ni->n", n, m) / np.where(fine, denom, 1.0)
    out[idx[fine]] = t[fine, None] * d[fine]
    rms_out[idx[fine]] = rms[fine]
    return out, rms_out


def fit_board_model(points, board_points):
    """Robust rigid fit of the board model (N, 3) to lifted points (N, 3, NaN allowed).

    Returns (fitted model points in the camera frame (N, 3), RMS of the fit in mm).
    """
    P = np.asarray(points, dtype=float)
    B = np.asarray(board_points, dtype=float)
    ok = np.all(np.isfinite(P), axis=1)
    if ok.sum() < 4:
        raise InvalidInputError(message_code="err_lift_too_few", params={"n": str(int(ok.sum()))})
    w = ok.astype(float)
    for _ in range(4):
        R, t = _weighted_kabsch(B, P, w)
        res = np.linalg.norm(np.where(ok[:, None], P - (B @ R.T + t), 0.0), axis=1)
        s = robust_scale(res[ok], floor=1e-6)
        w = np.where(ok, huber_weights(res / s, 2.5), 0.0)
    fitted = B @ R.T + t
    rms = float(np.sqrt(np.mean(res[ok] ** 2)))
    return fitted, rms


def _weighted_kabsch(A, B, w):
    """R, t minimizing Σ w |R a + t − b|² (A, B (N, 3), NaN rows must have w = 0)."""
    A0 = np.where(w[:, None] > 0, A, 0.0)
    B0 = np.where(w[:, None] > 0, B, 0.0)
    ca = (w[:, None] * A0).sum(0) / w.sum()
    cb = (w[:, None] * B0).sum(0) / w.sum()
    H = ((A0 - ca) * w[:, None]).T @ (B0 - cb)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


def lift_centres(
    cloud,
    centres_px,
    *,
    method: LiftMethod = "plane",
    radius_px: float | None = None,
) -> LiftResult:
    """Lift sub-pixel centres (N, 2) [u, v] px into the camera frame (N, 3) mm.

    Raises
    ------
    InvalidInputError
        Unknown method or wrong shapes.
    """
    if method == "nearest":
        pts, rms = lift_nearest(cloud, centres_px), None
    elif method == "bilinear":
        pts, rms = lift_bilinear(cloud, centres_px), None
    elif method == "plane":
        pts, rms = lift_plane(cloud, centres_px, radius_px=radius_px)
    else:
        raise InvalidInputError(message_code="err_lift_method", params={"lift": repr(method)},
                                hint_code="hint_lift_method", field="lift")
    if rms is None:
        rms = np.full(len(pts), np.nan)
    return LiftResult(pts, method, rms)
