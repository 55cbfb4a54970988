"""Joint weighted least squares of the gantry model for a fixed R, by block elimination.

Model and sign convention: :mod:`calib_core.solve` (``b_k = R·c_sk + T + t_s``). Per base axis
the unknowns are θ = [T, t_1..t_S, b_1..b_K] (translation, true TCPs, circle base positions) and
the whitened rows are

- camera  (R·c_sk + T + t_s − b_k)·√w_sk / σ_c      one per circle seen at a station,
- robot   (t_s − t̂_s) / σ_r                        one per station,
- touch   (b_k − b̂_k)·√w_ja / σ_t                  one per touch (weights per axis).

R enters only the right-hand side, so for a fixed R the problem is linear: R alone is optimized
(variable projection, Gauss–Newton on the projected residual P·y(R), P = I − A·A⁺).

Cost. The normal matrix N = AᵀA has a diagonal TCP block (each t_s couples only to T and to the
circles it sees) and a diagonal circle block. We eliminate the TCPs by Schur complement and
factor the (1 + K) × (1 + K) remainder: O(S·K² + K³) per axis instead of a dense
O((S + K)³) QR of all rows — linear in the number of stations S for a fixed board (K circles).

Variance components (Förstner / Helmert): each group g (camera, robot, touch) gets
σ²_g ← Σ_g w·v² / r_g, with r_g = Σ_g (1 − h_ii) its redundancy (h = hat-matrix diagonal of
the whitened Jacobian, rotation included). Iterated with the robust weights in
:func:`calib_core.solve.solve_lsq`.
"""

from __future__ import annotations

import numpy as np

from .transforms import rotation_from_rotvec

GROUPS = ("camera", "robot", "touch")


class JointProblem:
    """Whitened joint least squares for a fixed R (see the module docstring).

    Parameters
    ----------
    C : (S, N, 3) camera-frame centres, mm (0 where not seen); vis (S, N) bool
    tcps : (S, 3) commanded TCPs, base mm
    touch_k : (J,) board indices of the touches; touch_base (J, 3) base mm
    w_cam : (S, N) robust weights of the camera points; w_touch (J, 3) per axis
    sigma_c, sigma_r, sigma_t : 1σ per axis of camera centres, robot, touches (mm)
    """

    def __init__(self, C, vis, tcps, touch_k, touch_base, w_cam, w_touch,
                 sigma_c, sigma_r, sigma_t):
        S, N = vis.shape
        self.S = S
        self.circles = np.flatnonzero(vis.any(axis=0))
        col_of = -np.ones(N, dtype=int)
        col_of[self.circles] = np.arange(len(self.circles))
        self.K = len(self.circles)
        self.cam_s, self._cam_k = np.nonzero(vis)
        self.cam_col = col_of[self._cam_k]
        self.c_obs = C[self.cam_s, self._cam_k]  # (n_cam, 3)
        self.n_cam = len(self.cam_s)
        self.tcps = tcps
        self.touch_col = col_of[touch_k]
        self.touch_base = touch_base
        # bincount bins of the twelve right-hand-side columns of linear_solution (_At_cam)
        cols = np.arange(12)
        self._bins12 = ((self.cam_s[:, None] * 12 + cols).ravel(),
                        (self.cam_col[:, None] * 12 + cols).ravel())
        self._set_weights(w_cam, w_touch, sigma_c, sigma_r, sigma_t)

    def reweighted(self, w_cam, w_touch, sigma_c, sigma_r, sigma_t) -> JointProblem:
        """The same observations with other robust weights and σ's (the layout is reused)."""
        new = object.__new__(JointProblem)
        for k in ("S", "circles", "K", "cam_s", "_cam_k", "cam_col", "c_obs", "n_cam", "tcps",
                  "touch_col", "touch_base", "_bins12"):
            setattr(new, k, getattr(self, k))
        new._set_weights(w_cam, w_touch, sigma_c, sigma_r, sigma_t)
        return new

    def _set_weights(self, w_cam, w_touch, sigma_c, sigma_r, sigma_t) -> None:
        """Weight-dependent parts: whitening scales, normal-matrix blocks, reduced inverses."""
        S, K, touch_base = self.S, self.K, self.touch_base
        self.w_cam_obs = w_cam[self.cam_s, self._cam_k]
        self.cam_scale = np.sqrt(self.w_cam_obs) / sigma_c  # (n_cam,)
        self.sigma = {"camera": sigma_c, "robot": sigma_r, "touch": sigma_t}
        self.w_touch = w_touch
        self.touch_scale = np.sqrt(w_touch) / sigma_t  # (J, 3)
        q = self.cam_scale**2
        self.q = q
        # normal-matrix blocks shared by the three axes (only the touch diagonal differs)
        n_TT = q.sum()
        n_Tt = np.bincount(self.cam_s, q, S)
        n_Tb = -np.bincount(self.cam_col, q, K)
        self.d_t = n_Tt + 1.0 / sigma_r**2  # diagonal TCP block
        N_tz = self.N_tz = np.zeros((S, 1 + K))  # TCPs × [T, circles]
        N_tz[:, 0] = n_Tt
        N_tz[:, 1:][self.cam_s, self.cam_col] = -q  # each (station, circle) pair occurs once
        self.B = self.N_tz / self.d_t[:, None]  # D_t⁻¹·N_tz
        schur_t = self.N_tz.T @ self.B  # N_zt·D_t⁻¹·N_tz
        d_b_cam = np.bincount(self.cam_col, q, K)
        self.Z = []  # per axis: inverse of the reduced [T, circles] matrix = N⁻¹ on that block
        for a in range(3):
            if a and np.array_equal(self.touch_scale[:, a], self.touch_scale[:, a - 1]):
                self.Z.append(self.Z[-1])  # same touch weights as the previous axis (usual)
                continue
            M = np.zeros((1 + K, 1 + K))
            M[0, 0] = n_TT
            M[0, 1:] = M[1:, 0] = n_Tb
            M[1:, 1:][np.diag_indices(K)] = d_b_cam + np.bincount(
                self.touch_col, self.touch_scale[:, a] ** 2, K)
            M -= schur_t
            self.Z.append(np.linalg.inv(M))
        # fixed (R-independent) part of Aᵀy: robot and touch rows
        self.g_fixed = np.zeros((1 + S + K, 3))
        self.g_fixed[1:1 + S] = self.tcps / sigma_r**2
        np.add.at(self.g_fixed[1 + S:], self.touch_col, self.touch_scale**2 * touch_base)

    # ------------------------------------------------------------------ linear algebra
    def _At_cam(self, v):
        """Aᵀ of camera-row vectors v (n_cam, m) → (1 + S + K, m)."""
        sv = v * self.cam_scale[:, None]
        m = v.shape[1]
        out = np.empty((1 + self.S + self.K, m))
        out[0] = sv.sum(axis=0)
        if m == 12:
            bin_s, bin_k = self._bins12
        else:
            cols = np.arange(m)
            bin_s = (self.cam_s[:, None] * m + cols).ravel()
            bin_k = (self.cam_col[:, None] * m + cols).ravel()
        flat = sv.ravel()
        out[1:1 + self.S] = np.bincount(bin_s, flat, self.S * m).reshape(self.S, m)
        out[1 + self.S:] = np.bincount(bin_k, flat, self.K * m).reshape(self.K, m)
        np.negative(out[1 + self.S:], out=out[1 + self.S:])
        return out

    def _A_cam(self, x):
        """Camera rows of A·x for x (1 + S + K, m) → (n_cam, m)."""
        return self.cam_scale[:, None] * (
            x[0][None] + x[1 + self.cam_s] - x[1 + self.S + self.cam_col])

    def _solve_normal(self, a, g):
        """N_a⁻¹·g for g (1 + S + K, m) by eliminating the TCPs (Schur complement)."""
        S = self.S
        g_t, g_z = g[1:1 + S], np.concatenate([g[:1], g[1 + S:]])
        x_z = self.Z[a] @ (g_z - self.B.T @ g_t)
        x_t = (g_t - self.N_tz @ x_z) / self.d_t[:, None]
        return np.concatenate([x_z[:1], x_t, x_z[1:]])

    def _rhs_columns(self, R):
        """Camera rows of [y_a, D_0a, D_1a, D_2a] for a = x, y, z: (n_cam, 3 axes, 4).

        y = −(R·c)·√w/σ_c; D_j = ∂y/∂ω_j = e_j × y for R ← exp([ω])·R.
        """
        v = -(self.c_obs @ R.T) * self.cam_scale[:, None]
        Y = np.zeros((self.n_cam, 3, 4))
        Y[:, :, 0] = v
        x, y, z = v[:, 0], v[:, 1], v[:, 2]
        # column 1 + j, axis a: (e_j × v)_a
        Y[:, 1, 1], Y[:, 2, 1] = -z, y
        Y[:, 0, 2], Y[:, 2, 2] = z, -x
        Y[:, 0, 3], Y[:, 1, 3] = -y, x
        return Y

    def linear_solution(self, R):
        """θ (1 + S + K, 3) for this R, plus what the rotation step needs.

        Returns θ, θ_d (3 j, p, 3 axes) = N⁻¹AᵀD_j, D (3, n_cam, 3), and the camera rows of the
        projected right-hand side P·y (n_cam, 3) and derivatives P·D (3, n_cam, 3).
        """
        # columns [y_a, D_0a, D_1a, D_2a] for a = x, y, z: the camera rows of A are the same for
        # every axis, so Aᵀ is applied to all twelve at once
        Y3 = self._rhs_columns(R)
        D = Y3[:, :, 1:].transpose(2, 0, 1)
        Y = Y3.reshape(self.n_cam, 12)
        G = self._At_cam(Y)
        G[:, 0::4] += self.g_fixed
        if self.Z[0] is self.Z[1] is self.Z[2]:
            X = self._solve_normal(0, G)
        else:
            X = np.concatenate([self._solve_normal(a, G[:, 4 * a:4 * a + 4]) for a in range(3)],
                               axis=1)
        P = (Y - self._A_cam(X)).reshape(self.n_cam, 3, 4)
        Xr = X.reshape(-1, 3, 4)
        theta = Xr[:, :, 0]
        theta_d = Xr[:, :, 1:].transpose(2, 0, 1)
        return theta, theta_d, D, P[:, :, 0], P[:, :, 1:].transpose(2, 0, 1)

    def optimize_rotation(self, R, iters: int = 10):
        """Gauss–Newton on the projected residual; returns (R, θ, H = DᵀPD, θ_d, P·D).

        A step below 1e-7 rad is applied to R and, to first order, to θ (θ += θ_d·step: the
        neglected term is ~1e-14 mm) without solving again.
        """
        sol = self.linear_solution(R)
        for _ in range(iters):
            theta, theta_d, D, Py, PD = sol
            Df = D.reshape(3, -1)
            H = Df @ PD.reshape(3, -1).T
            step = -np.linalg.solve(H, Df @ Py.ravel())
            R = rotation_from_rotvec(step) @ R
            if np.linalg.norm(step) < 1e-7:
                theta = theta + (step @ theta_d.reshape(3, -1)).reshape(theta.shape)
                return R, theta, H, theta_d, PD
            sol = self.linear_solution(R)
        theta, theta_d, D, Py, PD = sol
        H = D.reshape(3, -1) @ PD.reshape(3, -1).T
        return R, theta, H, theta_d, PD

    # ------------------------------------------------------------------ residuals, statistics
    def residuals(self, R, theta):
        """Unwhitened residuals (mm): camera R·c + T + t − b (n_cam, 3), robot t − t̂ (S, 3),
        touch t̂ouch − b (J, 3: the touch minus the estimated circle position)."""
        S = self.S
        T, t, b = theta[0], theta[1:1 + S], theta[1 + S:]
        cam = self.c_obs @ R.T + T + t[self.cam_s] - b[self.cam_col]
        return cam, t - self.tcps, self.touch_base - b[self.touch_col]

    def leverages(self, H, theta_d, PD):
        """Hat-matrix diagonal of every whitened row (rotation included): camera (n_cam, 3),
        robot (S, 3), touch (J, 3)."""
        S = self.S
        h_cam = np.empty((self.n_cam, 3))
        h_rob = np.empty((S, 3))
        h_touch = np.empty((len(self.touch_col), 3))
        # rotation part: (P·D)_row · H⁻¹ · (P·D)_rowᵀ; P·D on robot/touch rows is −A·N⁻¹AᵀD
        Hinv = np.linalg.inv(H)
        kk = 1 + self.cam_col
        cache = {}
        for a in range(3):
            Z = self.Z[a]
            if id(Z) not in cache:
                X = -self.B @ Z  # N⁻¹ block TCPs × [T, circles]
                inv_tt = 1.0 / self.d_t - (X * self.B).sum(axis=1)
                cache[id(Z)] = inv_tt, self.q * (
                    Z[0, 0] + inv_tt[self.cam_s] + Z[kk, kk] + 2 * X[self.cam_s, 0]
                    - 2 * Z[0, kk] - 2 * X[self.cam_s, kk])
            inv_tt, h_cam[:, a] = cache[id(Z)]
            h_rob[:, a] = inv_tt
            h_touch[:, a] = Z[1 + self.touch_col, 1 + self.touch_col]
        h_rob /= self.sigma["robot"] ** 2
        h_touch *= self.touch_scale**2
        # rotation part: row·H⁻¹·rowᵀ of P·D, on robot/touch rows −(whitened rows of N⁻¹AᵀD)
        pd_rob = theta_d[:, 1:1 + S, :] / self.sigma["robot"]  # (3 j, S, 3 axes), sign: squared
        pd_touch = theta_d[:, 1 + S + self.touch_col, :] * self.touch_scale  # (3 j, J, 3 axes)
        pd = np.concatenate([PD, pd_rob, pd_touch], axis=1)  # (3 j, n_cam + S + J, 3 axes)
        rot = ((Hinv @ pd.reshape(3, -1)).reshape(pd.shape) * pd).sum(axis=0)
        n, J = self.n_cam, len(self.touch_col)
        h_cam += rot[:n]
        h_rob += rot[n:n + S]
        h_touch += rot[n + S:n + S + J]
        return h_cam, h_rob, h_touch

    def covariance(self, R, theta, H, theta_d, s2: float = 1.0):
        """(Σ_ω (3, 3) rad², Σ_T (3, 3) mm²) of the joint fit, scaled by s2."""
        cov_w = s2 * np.linalg.inv(H)
        var_T = np.array([s2 * self.Z[a][0, 0] for a in range(3)])
        G = theta_d[:, 0, :].T  # ∂T_a/∂ω_j = (N⁻¹AᵀD_j)_T
        return cov_w, np.diag(var_T) + G @ cov_w @ G.T
