"""Robust weight functions and the Danish weighted mean (paper eq. 20, §3.3).

Residuals are in mm; ``scale_mm`` turns them into standardized residuals ``u = v / scale``.
"""

from __future__ import annotations

import numpy as np

MAD_TO_SIGMA = 1.4826


def danish_weights(u, k0: float = 1.5) -> np.ndarray:
    """Eq. 20: w = 1 for |u| ≤ k0, exp(1 − (u/k0)²) beyond (u standardized residuals)."""
    u = np.abs(np.asarray(u, dtype=float))
    w = np.ones_like(u)
    big = u > k0
    w[big] = np.exp(1.0 - (u[big] / k0) ** 2)
    return w


def huber_weights(u, k: float = 2.0) -> np.ndarray:
    """Huber IRLS weights for standardized residuals u."""
    u = np.abs(np.asarray(u, dtype=float))
    return np.where(u <= k, 1.0, k / np.maximum(u, 1e-300))


def robust_scale(v, floor: float = 0.0) -> float:
    """σ estimate from residual norms v: 1.4826·median(|v|), never below ``floor``."""
    v = np.abs(np.asarray(v, dtype=float))
    if v.size == 0:
        return floor
    return max(MAD_TO_SIGMA * float(np.median(v)), floor)


def danish_mean(
    x, *, k0: float = 1.5, scale_floor: float = 1e-9, max_iter: int = 50
) -> tuple[np.ndarray, np.ndarray]:
    """Danish-weighted mean of vectors (paper §3.3, fig. 6).

    Starts from the arithmetic mean; each iteration standardizes the distances to the current
    mean by their robust scale (1.4826·median) and re-weights with eq. 20, until the weights settle.
    The paper leaves k0 and the scale open: we use k0 = 1.5 and the median-based scale.

    Parameters
    ----------
    x : (n, d) array
    Returns
    -------
    mean : (d,) array and weights : (n,) array in [0, 1].
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    w = np.ones(len(x))
    mean = x.mean(axis=0)
    for _ in range(max_iter):
        v = np.linalg.norm(x - mean, axis=1)
        scale = robust_scale(v, floor=scale_floor)
        w_new = danish_weights(v / scale, k0)
        mean = (w_new[:, None] * x).sum(axis=0) / w_new.sum()
        if np.allclose(w_new, w, atol=1e-9):
            w = w_new
            break
        w = w_new
    return mean, w
