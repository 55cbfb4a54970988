"""Gross-mistake analysis before the solve: do touches, moves and the board geometry agree?

The model is rigid and cheap: the board is fixed in base (``b_k = R_b·q_k + t_b``, q_k the
board-frame centres, mm), the gantry only translates, so every camera-frame centre of every
station satisfies ``R·c_{s,k} + T + tcp_s = b_k`` (R, T = cam2tool) and every touch
``p_j = b_{k_j}``. :func:`fit_rigid` fits R, T, R_b, t_b to all of it (Gauss–Newton, camera
points weighted by the camera noise measured from the board's own rigidity, touches by the
touch noise) and reports each disagreement in mm. Two sign checks add what residuals cannot
see for a planar board: in the camera frame the printed face points toward the camera
(a mirrored, left-handed cloud flips it), and in base the TCP at P0 is on the printed-face side
(corner names of a mirrored board flip it: this already shows at touch time, with P0 and three
touches).

When the data disagree far beyond the noise (a residual above ``max(GROSS_MM, K_SIGMA·σ)``, or
a sign check fails) the discrete alternatives are tested — corner names mirrored / rotated
180° / columns reversed, one touch on another corner or a neighbouring circle, two stations'
TCPs swapped, a move with the wrong sign, clouds in m or inches, a mirrored camera, one
station's TCP stale — and the one that brings every residual back to the noise (a drop by
more than ``DROP``×) is named with its fix. Several that fit equally are named without a fix;
none: "no single mistake explains it" with the largest disagreements. One touch that is merely
off (no named mistake, the rest consistent without it) is left to the solver's robust weights.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .board import CORNER_NAMES, Board
from .errors import DegenerateDataError
from .messages import mm as _mm
from .messages import sentence
from .solve import NoiseModel, StationObservation, TouchObservation
from .transforms import rotation_from_rotvec

GROSS_MM = 2.0  # a disagreement below this is left to the solver's robust weights
K_SIGMA = 10.0  # ... and one above K_SIGMA·σ (3D) of its measurement is beyond the noise
DROP = 10.0  # an alternative must shrink the worst disagreement by more than this
CAMERA_SIGMA_MM = (0.01, 0.5)  # clip of the camera noise measured from board rigidity
FIT_POINTS = 60  # camera points in the fit, spread over the stations (all checked after it)
MAX_ITERATIONS = 15
PRUNE = 5.0  # alternatives starting this many tolerances off are not refined
UNIT_FACTORS = {"m": 1000.0, "in": 25.4}  # cloud unit → mm per unit
LABEL_PERMUTATIONS = {
    "corners_mirrored": {"A": "C", "B": "D", "C": "A", "D": "B"},
    "corners_rotated_180": {"A": "D", "B": "C", "C": "B", "D": "A"},
    "corners_columns_reversed": {"A": "B", "B": "A", "C": "D", "D": "C"},
}
PRINT_HINT = "print the board with `gantrycal board`, which labels A–D"


class InconsistentDataError(DegenerateDataError):
    """Touches, moves and board disagree beyond the noise; ``finding`` names the mistake."""

    code = "inconsistent_data"


# ---------------------------------------------------------------------------------------------
# the rigid fit


def _kabsch(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Proper R, t with Q ≈ R·P + t (rows are points)."""
    pm, qm = P.mean(axis=0), Q.mean(axis=0)
    U, _, Vt = np.linalg.svd((Q - qm).T @ (P - pm))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    return R, qm - R @ pm


@dataclass
class StationShape:
    """One station's board seen by the camera: pose (proper), rigidity, similarity scale."""

    R: np.ndarray  # board → camera rotation
    t: np.ndarray  # board origin in camera, mm
    rms_mm: float  # rigid residual RMS (3D), camera units
    scale: float  # similarity scale camera / board
    faces_camera: bool  # the printed face (board +z) points toward the camera origin


_SHAPES: dict[Board, dict[bytes, StationShape | None]] = {}
_SHAPES_KEPT = 2048  # memo entries per board (a few per station and hypothesis; ~1.5 kB each)
_SHAPES_BOARDS = 8  # boards memoised at once
_MISSING = object()


def _shape(board: Board, centres_cam: np.ndarray) -> StationShape | None:
    """:func:`station_shape`, memoised on the exact centres (hypotheses reuse stations)."""
    return _shapes(board, [centres_cam])[0]


def _shapes(board: Board, centres: list[np.ndarray]) -> list[StationShape | None]:
    """:func:`_shape` of many stations' centres; those not memoised yet are fitted together
    (:func:`station_shapes`), so the cost per station stays flat as stations are added."""
    if board not in _SHAPES and len(_SHAPES) >= _SHAPES_BOARDS:
        _SHAPES.clear()
    memo = _SHAPES.setdefault(board, {})
    keys = [c.tobytes() for c in centres]
    found = {k: v for k in keys if (v := memo.get(k, _MISSING)) is not _MISSING}
    todo = {k: c for k, c in zip(keys, centres, strict=True) if k not in found}
    if todo:
        new = dict(zip(todo, station_shapes(board, list(todo.values())), strict=True))
        if len(memo) + len(new) > _SHAPES_KEPT:
            memo.clear()
        memo.update(new)
        found.update(new)
    return [found[k] for k in keys]


def station_shapes(board: Board, centres: list[np.ndarray]) -> list[StationShape | None]:
    """:func:`station_shape` of each station's centres (N, 3), all in one batch of 3×3 SVDs.

    The same arithmetic as the per-station fit, on zero-padded (k, N, 3) arrays; equal to it to
    rounding (1e-13 mm here)."""
    if not centres:
        return []
    C = np.stack(centres).astype(float)  # (n, N, 3)
    ok = np.all(np.isfinite(C), axis=2)
    out: list[StationShape | None] = [None] * len(C)
    keep = np.flatnonzero(ok.sum(axis=1) >= 4)
    if not len(keep):
        return out
    w = ok[keep].astype(float)[..., None]  # (k, N, 1)
    n = w.sum(axis=1)[:, None]  # (k, 1, 1)
    Q = board.points_mm()[None] * w
    P = np.where(w > 0, C[keep], 0.0)
    qm, cm = Q.sum(axis=1, keepdims=True) / n, P.sum(axis=1, keepdims=True) / n
    Qc, Pc = (Q - qm) * w, (P - cm) * w
    U, _, Vt = np.linalg.svd(np.einsum("kni,knj->kij", Pc, Qc))  # Σ (c − c̄)(q − q̄)ᵀ
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    R = (U * np.stack([np.ones_like(d), np.ones_like(d), d], axis=1)[:, None, :]) @ Vt
    t = cm[:, 0] - np.einsum("kij,kj->ki", R, qm[:, 0])
    res = (P - np.einsum("kij,knj->kni", R, Q) - t[:, None]) * w
    rms = np.sqrt((res**2).sum(axis=(1, 2)) / n[:, 0, 0])
    scale = np.sqrt((Pc**2).sum(axis=(1, 2))) / np.maximum(np.sqrt((Qc**2).sum(axis=(1, 2))),
                                                          1e-12)
    faces = np.einsum("ki,ki->k", R[:, :, 2], cm[:, 0]) < 0
    for j, i in enumerate(keep):
        out[i] = StationShape(R[j], t[j], float(rms[j]), float(scale[j]), bool(faces[j]))
    return out


def station_shape(board: Board, centres_cam: np.ndarray) -> StationShape | None:
    """Rigid fit of the board to one station's centres; None with fewer than 4 circles."""
    vis = np.all(np.isfinite(centres_cam), axis=1)
    if vis.sum() < 4:
        return None
    q, c = board.points_mm()[vis], centres_cam[vis]
    R, t = _kabsch(q, c)
    rms = float(np.sqrt(np.mean(np.sum((c - q @ R.T - t) ** 2, axis=1))))
    scale = float(np.linalg.norm(c - c.mean(0)) / max(np.linalg.norm(q - q.mean(0)), 1e-12))
    return StationShape(R, t, rms, scale, bool(R[:, 2] @ c.mean(axis=0) < 0))


@dataclass
class RigidFit:
    """Result of :func:`fit_rigid`; residuals in mm (base axes)."""

    R: np.ndarray
    T: np.ndarray
    board_R: np.ndarray
    board_t: np.ndarray
    station_worst_mm: dict[str, float]  # worst camera-point disagreement per station
    touch_mm: list[float]  # per touch, in the order given
    sides: list[dict[str, Any]]  # failed sign checks
    tol_camera_mm: float
    tol_touch_mm: float

    @property
    def worst_mm(self) -> float:
        return max([*self.station_worst_mm.values(), *self.touch_mm, 0.0])

    @property
    def consistent(self) -> bool:
        return (not self.sides and all(v <= self.tol_camera_mm
                                       for v in self.station_worst_mm.values())
                and all(v <= self.tol_touch_mm for v in self.touch_mm))

    def disagreements(self, touches: list[TouchObservation], k: int = 3) -> list[dict]:
        """The largest disagreements as problems ``{path, message, mm}`` (worst first)."""
        rows = [(v, f"station {n}", sentence(
            "disagreement_station", station=n, mm=_mm(v)))
            for n, v in self.station_worst_mm.items() if v > self.tol_camera_mm]
        rows += [(v, f"touch {t.label}", sentence(
            "disagreement_touch", touch=t.label, mm=_mm(v)))
            for t, v in zip(touches, self.touch_mm, strict=True) if v > self.tol_touch_mm]
        rows.sort(key=lambda r: -r[0])
        out = [{"path": p, "message": s["message"], "mm": round(v, 3), "item": s}
               for v, p, s in rows[:k]]
        for side in self.sides:
            out.append({"path": side["path"], "message": side["item"]["message"],
                        "item": side["item"]})
        return out


def camera_sigma_mm(board: Board, stations: list[StationObservation]) -> float:
    """Camera-point noise per axis, mm, from the board's rigidity in each station (clipped)."""
    rms = [s.rms_mm for s in _shapes(board, [o.centres_cam for o in stations]) if s]
    if not rms:
        return CAMERA_SIGMA_MM[1]
    return float(np.clip(np.median(rms) / np.sqrt(3), *CAMERA_SIGMA_MM))


def _init_rotations(board, touches, stations, shapes) -> list[tuple[np.ndarray, np.ndarray]]:
    """Starting (R, R_b) pairs: from the touched corners and/or from the moves."""
    q = board.points_mm()
    R_c = shapes[0].R
    inits = []
    idx = [t.index for t in touches]
    if len(set(idx)) >= 3:
        R_b, _ = _kabsch(q[idx], np.array([t.base for t in touches]))
        inits.append((R_b @ R_c.T, R_b))
    moves = [(o.tcp - stations[0].tcp, sh.t - shapes[0].t)
             for o, sh in zip(stations[1:], shapes[1:], strict=True)]
    moves = [(m, d) for m, d in moves if np.linalg.norm(m) >= 5.0]
    if len(moves) >= 2:
        M = np.array([m for m, _ in moves])
        D = np.array([d for _, d in moves])
        if np.linalg.matrix_rank(M, tol=1.0) >= 2:
            # −m ≈ R·d for every move (no centring: displacements are vectors)
            U, _, Vt = np.linalg.svd((-M).T @ D)
            S = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
            R = U @ S @ Vt
            inits.append((R, R @ R_c))
    return inits


def fit_rigid(
    board: Board,
    touches: list[TouchObservation],
    stations: list[StationObservation],
    *,
    noise: NoiseModel | None = None,
    sigma_camera_mm: float | None = None,
    refine: bool = True,
) -> RigidFit | None:
    """Fit the rigid model of the module docstring; None when the data cannot be fitted
    (no station with ≥ 4 circles, fewer than 3 touches and no two non-parallel moves).

    ``refine=False``: a start whose worst disagreement is above ``PRUNE``× the tolerance is
    returned unrefined (it cannot become consistent; this keeps the alternatives cheap)."""
    noise = noise or NoiseModel()
    shapes = _shapes(board, [o.centres_cam for o in stations])
    stations = [o for o, sh in zip(stations, shapes, strict=True) if sh is not None]
    shapes = [sh for sh in shapes if sh is not None]
    if not stations or not touches:
        return None
    inits = _init_rotations(board, touches, stations, shapes)
    if not inits:
        return None
    sc = sigma_camera_mm if sigma_camera_mm is not None else camera_sigma_mm(board, stations)
    sc = float(np.hypot(sc, noise.robot_mm))
    st = float(max(noise.touch_mm, 0.02))
    q = board.points_mm()
    per_station = max(4, FIT_POINTS // len(stations))
    # every station's visible circles, station by station in order (one pass, no loop)
    CC = np.stack([o.centres_cam for o in stations])  # (n, N, 3)
    vis = np.all(np.isfinite(CC), axis=2)
    count = vis.sum(axis=1)
    C = CC[vis]
    TCP = np.repeat(np.array([o.tcp for o in stations], dtype=float), count, axis=0)
    QC = np.broadcast_to(q, CC.shape)[vis]
    first = np.concatenate([[0], np.cumsum(count)[:-1]])  # each station's first row
    # spread circles of each station, corners included
    sub = np.concatenate([_spread(int(k), per_station) for k in count])
    P = np.array([t.base for t in touches])
    QT = q[[t.index for t in touches]]
    Cs, TCPs, QCs = C[sub], TCP[sub], QC[sub]
    n_c, n_t = len(Cs), len(P)
    J = np.zeros((3 * (n_c + n_t), 12))
    J[: 3 * n_c, 3:6] = np.tile(np.eye(3) / sc, (n_c, 1))
    J[: 3 * n_c, 9:12] = np.tile(-np.eye(3) / sc, (n_c, 1))
    J[3 * n_c:, 9:12] = np.tile(-np.eye(3) / st, (n_t, 1))

    def residuals(R, T, Rb, tb, Cx=C, TCPx=TCP, QCx=QC):
        rc = (Cx @ R.T + T + TCPx - (QCx @ Rb.T + tb)) / sc
        rt = (P - (QT @ Rb.T + tb)) / st
        return rc, rt

    def cost_of(R, T, Rb, tb):
        rc, rt = residuals(R, T, Rb, tb, Cs, TCPs, QCs)
        return float((rc**2).sum() + (rt**2).sum()), rc, rt

    def run(R, Rb):
        tb = np.mean(P - QT @ Rb.T, axis=0)
        T = np.mean(QCs @ Rb.T + tb - Cs @ R.T - TCPs, axis=0)
        lam = 1e-6
        cost, rc, rt = cost_of(R, T, Rb, tb)
        for _ in range(MAX_ITERATIONS):
            # d(R·c)/dω = −[R·c]×, for both rotations (left perturbation)
            J[: 3 * n_c, 0:3] = (-skew_rows(Cs @ R.T) / sc).reshape(-1, 3)
            J[: 3 * n_c, 6:9] = (skew_rows(QCs @ Rb.T) / sc).reshape(-1, 3)
            J[3 * n_c:, 6:9] = (skew_rows(QT @ Rb.T) / st).reshape(-1, 3)
            r = np.concatenate([rc.ravel(), rt.ravel()])
            H = J.T @ J
            g = J.T @ r
            step = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            R2 = rotation_from_rotvec(step[0:3]) @ R
            Rb2 = rotation_from_rotvec(step[6:9]) @ Rb
            T2, tb2 = T + step[3:6], tb + step[9:12]
            new, rc2, rt2 = cost_of(R2, T2, Rb2, tb2)
            if new <= cost:
                done = cost - new < 1e-8 * max(cost, 1.0)
                R, T, Rb, tb, lam, cost, rc, rt = R2, T2, Rb2, tb2, max(lam / 10, 1e-9), new, \
                    rc2, rt2
                if done:
                    break
            else:
                lam *= 10
                if lam > 1e6:
                    break
        return cost, R, T, Rb, tb

    tol_c = max(GROSS_MM, K_SIGMA * np.sqrt(3) * sc)
    tol_t = max(GROSS_MM, K_SIGMA * np.sqrt(3) * st)

    def start(R, Rb):
        tb = np.mean(P - QT @ Rb.T, axis=0)
        T = np.mean(QC @ Rb.T + tb - C @ R.T - TCP, axis=0)
        rc, rt = residuals(R, T, Rb, tb)
        worst = max(float(np.max(np.linalg.norm(rc, axis=1)) * sc / tol_c),
                    float(np.max(np.linalg.norm(rt, axis=1)) * st / tol_t))
        return worst, (R, T, Rb, tb)

    starts = sorted((start(R0, Rb0) for R0, Rb0 in inits), key=lambda x: x[0])
    if refine or starts[0][0] < PRUNE:
        # consistent data start close to their fit (the touches and the camera each give the
        # board's rotation): only those near it are refined; the rest stay as they start
        cost, R, T, Rb, tb = min((run(*x[1][::2]) for x in starts[:2 if refine else 1]),
                                 key=lambda x: x[0])
    else:
        R, T, Rb, tb = starts[0][1]
    rc, rt = residuals(R, T, Rb, tb)
    norms_c = np.linalg.norm(rc, axis=1) * sc
    worst = dict(zip([o.name for o in stations],
                     map(float, np.maximum.reduceat(norms_c, first)), strict=True))
    sides = []
    for o, sh in zip(stations, shapes, strict=True):
        if not sh.faces_camera:
            sides.append({"path": f"station {o.name}", "kind": "camera_side", "item": sentence(
                "side_camera", station=o.name)})
    centre = np.mean(q @ Rb.T + tb, axis=0)
    if (stations[0].tcp - centre) @ Rb[:, 2] < 0:
        sides.append({"path": "touches", "kind": "tcp_side", "item": sentence(
            "side_touches", station=stations[0].name)})
    return RigidFit(R, T, Rb, tb, worst, [float(v) for v in np.linalg.norm(rt, axis=1) * st],
                    sides, max(GROSS_MM, K_SIGMA * np.sqrt(3) * sc),
                    max(GROSS_MM, K_SIGMA * np.sqrt(3) * st))


@functools.lru_cache(maxsize=256)
def _spread(count: int, per_station: int) -> np.ndarray:
    """Which of a station's ``count`` visible circles enter the fit: ``per_station`` spread
    evenly, first and last included (bool (count,), read-only; shared between calls)."""
    keep = np.zeros(count, bool)
    keep[np.unique(np.linspace(0, count - 1, min(per_station, count)).round()
                   .astype(int))] = True
    keep.flags.writeable = False
    return keep


def skew_rows(V: np.ndarray) -> np.ndarray:
    """(N, 3) → (N, 3, 3) skew matrices [v]×."""
    out = np.zeros((len(V), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -V[:, 2], V[:, 1], -V[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = V[:, 2], -V[:, 1], V[:, 0]
    return out


# ---------------------------------------------------------------------------------------------
# the alternatives


@dataclass
class Hypothesis:
    """One discrete alternative: the data as it would be, its sentence and its fix."""

    code: str
    item: dict[str, Any]  # the finding as a sentence {code, params, message}
    touches: list[TouchObservation]
    stations: list[StationObservation]
    fix: dict[str, Any] | None  # {"action", "changes", "label": sentence} or None
    hint: dict[str, Any]  # what to do, as a sentence
    specific: bool = True  # no free parameter (a stale TCP frees one station)
    fit: RigidFit | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"code": self.code, "message": self.item["message"],
                "message_code": self.item["code"], "params": self.item["params"],
                "hint": self.hint["message"], "hint_items": [self.hint], "fix": self.fix,
                "worst_mm": None if self.fit is None else round(self.fit.worst_mm, 4)}


def _vec(v) -> str:
    return "[" + ", ".join(f"{x:.1f}" for x in v) + "]"


def _angle_deg(a, b) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-9 or nb < 1e-9:
        return 0.0
    return float(np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0))))


def _relabel(board: Board, touches, mapping: dict[str, str]):
    out = []
    for t in touches:
        if t.label in mapping:
            out.append(TouchObservation(board.corner_index(mapping[t.label]), t.base, t.label))
        else:
            out.append(t)
    return out


def _label_hypotheses(board: Board, touches) -> list[Hypothesis]:
    out = []
    texts = {
        "corners_mirrored": ("mirrored", "C", "B", "D"),
        "corners_rotated_180": ("rotated by 180°", "D", "B", "C"),
        "corners_columns_reversed": ("in reversed columns", "B", "C", "D"),
    }
    labels = {t.label for t in touches}
    for code, mapping in LABEL_PERMUTATIONS.items():
        if code == "corners_rotated_180" and board.rows % 2:
            continue  # an odd row count: the board is not 180° symmetric, no generator does it
        if len(labels & set(mapping)) < 2:
            continue
        how, a_is, other, other_is = texts[code]
        item = sentence(code, f"The corner names are {how}: the circle touched as A is the "
                        f"board's {a_is} (and {other} is {other_is}). Rename them, or "
                        f"{PRINT_HINT}.")
        changes = {k: v for k, v in mapping.items() if k in labels}
        fix = {"action": "rename_corners", "changes": {"rename": changes},
               "label": sentence("fix_rename_corners")}
        out.append(Hypothesis(code, item, _relabel(board, touches, mapping), [], fix,
                              sentence("hint_rename_corners")))
    return out


def _touch_hypotheses(board: Board, touches) -> list[Hypothesis]:
    out = []
    q = board.points_mm()
    labels = {t.label for t in touches}
    for j, t in enumerate(touches):
        name = t.label
        for corner in CORNER_NAMES:
            k = board.corner_index(corner)
            if k == t.index:
                continue
            moved = list(touches)
            moved[j] = TouchObservation(k, t.base, name)
            dist = float(np.linalg.norm(q[k] - q[t.index]))
            item = sentence("touch_is_other_corner", touch=name, corner=corner,
                            mm=_mm(dist, 1))
            if corner in labels:  # that corner has its own touch: the name cannot be reused
                fix = {"action": "drop_touch", "changes": {"touch": name, "index": j},
                       "label": sentence("fix_drop_touch", touch=name)}
            else:
                fix = {"action": "rename_touch",
                       "changes": {"touch": name, "index": j, "corner": corner},
                       "label": sentence("fix_rename_touch", touch=name, corner=corner)}
            out.append(Hypothesis("touch_is_other_corner", item, moved, [], fix, sentence(
                "hint_rename_touch", touch=name, corner=corner)))
        near = np.linalg.norm(q - q[t.index], axis=1)
        for k in np.flatnonzero((near > 0) & (near <= 2.01 * board.spacing_mm)):
            if board.corner_name(int(k)):
                continue
            r, c = board.row_col(int(k))
            moved = list(touches)
            moved[j] = TouchObservation(int(k), t.base, name)
            item = sentence("touch_on_neighbour_circle", touch=name, row=str(r), col=str(c),
                            mm=_mm(near[k], 1))
            fix = {"action": "drop_touch", "changes": {"touch": name, "index": j,
                                                       "circle": [r, c]},
                   "label": sentence("fix_drop_touch", touch=name)}
            out.append(Hypothesis("touch_on_neighbour_circle", item, moved, [], fix, sentence(
                "hint_touch_again", touch=name)))
    return out


def _suspect_stations(board: Board, touches, stations) -> list[int]:
    """Stations whose move disagrees with the camera under the rotation the touches give
    (indices; all of them when the touches cannot give it). Prunes the station hypotheses."""
    shapes = _shapes(board, [o.centres_cam for o in stations])
    idx = [t.index for t in touches]
    if len(set(idx)) < 3:
        return list(range(len(stations)))
    q = board.points_mm()
    R_b, _ = _kabsch(q[idx], np.array([t.base for t in touches]))
    R = R_b @ shapes[0].R.T
    bad = [i for i in range(1, len(stations))
           if np.linalg.norm(stations[i].tcp - stations[0].tcp + R @ (shapes[i].t - shapes[0].t))
           > GROSS_MM]
    return bad if 0 < len(bad) < len(stations) - 1 else list(range(len(stations)))


def _station_hypotheses(stations: list[StationObservation],
                        suspects: list[int] | None = None) -> list[Hypothesis]:
    out = []
    n = len(stations)
    p0 = stations[0]
    sus = set(range(n) if suspects is None else suspects)
    if len(sus) == n and n > 3:
        pairs = [(0, j) for j in range(1, n)]  # P0's TCP swapped: every move disagrees
        pairs += [(i, j) for i in range(1, n) for j in range(i + 1, n)
                  if i <= 2 and j <= 3]  # ... or the first named ones
    else:
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if i in sus and j in sus]
        if len(sus) == 1:
            pairs += [(min(i, j), max(i, j)) for i in sus for j in range(n) if j != i]
    for i, j in sorted(set(pairs)):
        a, b = stations[i], stations[j]
        sw = list(stations)
        sw[i] = StationObservation(a.name, b.tcp, a.centres_cam)
        sw[j] = StationObservation(b.name, a.tcp, b.centres_cam)
        item = sentence("stations_swapped", a=a.name, b=b.name)
        fix = {"action": "swap_tcps", "changes": {"stations": [a.name, b.name]},
               "label": sentence("fix_swap_tcps", a=a.name, b=b.name)}
        out.append(Hypothesis("stations_swapped", item, [], sw, fix, sentence(
            "hint_swap_tcps", a=a.name, b=b.name)))
    for i in range(1, n):
        if i not in sus:
            continue
        s = stations[i]
        m = s.tcp - p0.tcp
        axes = [a for a in range(3) if abs(m[a]) >= 5.0]
        options = [tuple(axes)] + ([(a,) for a in axes] if len(axes) > 1 else [])
        for flip in options:
            if not flip:
                continue
            m2 = m.copy()
            m2[list(flip)] *= -1
            tcp = p0.tcp + m2
            fl = list(stations)
            fl[i] = StationObservation(s.name, tcp, s.centres_cam)
            ax = ", ".join("XYZ"[a] for a in flip)
            item = sentence("move_sign_flipped", station=s.name, reference=p0.name,
                            move=_vec(m), axes=ax, tcp=_vec(tcp))
            fix = {"action": "set_tcp", "changes": {"station": s.name,
                                                    "tcp": [float(v) for v in tcp]},
                   "label": sentence("fix_set_tcp", station=s.name, tcp=_vec(tcp))}
            out.append(Hypothesis("move_sign_flipped", item, [], fl, fix, sentence(
                "hint_set_tcp", station=s.name)))
    return out


def _cloud_hypotheses(stations: list[StationObservation]) -> list[Hypothesis]:
    out = []
    for unit, f in UNIT_FACTORS.items():
        sc = [StationObservation(o.name, o.tcp, o.centres_cam * f) for o in stations]
        item = sentence("cloud_units", unit=unit, factor=f"{f:g}")
        fix = {"action": "scale_clouds", "changes": {"factor": f, "unit": unit},
               "label": sentence("fix_scale_clouds", unit=unit)}
        out.append(Hypothesis("cloud_units", item, [], sc, fix, sentence(
            "hint_cloud_units", unit=unit)))
    mx = [StationObservation(o.name, o.tcp, o.centres_cam * [-1.0, 1.0, 1.0]) for o in stations]
    item = sentence("camera_left_handed")
    fix = {"action": "mirror_x", "changes": {"axis": "x"},
           "label": sentence("fix_mirror_x")}
    out.append(Hypothesis("camera_left_handed", item, [], mx, fix, sentence(
        "hint_camera_left_handed")))
    return out


def _stale_hypotheses(board, touches, stations, noise, sigma) -> list[Hypothesis]:
    """One station's TCP wrong (stale, copied): the others agree without it."""
    out = []
    if len(stations) < 2:
        return out
    for i in _suspect_stations(board, touches, stations):
        s = stations[i]
        rest = stations[:i] + stations[i + 1:]
        fit = fit_rigid(board, touches, rest, noise=noise, sigma_camera_mm=sigma,
                        refine=False)
        if fit is None or not fit.consistent:
            continue
        q = board.points_mm()
        vis = s.visible
        seen = np.mean(q[vis] @ fit.board_R.T + fit.board_t - s.centres_cam[vis] @ fit.R.T
                       - fit.T, axis=0)  # the TCP the camera implies
        off = float(np.linalg.norm(seen - s.tcp))
        copied = [o.name for o in stations if o is not s
                  and np.linalg.norm(o.tcp - s.tcp) < 0.05]
        params = {"station": s.name, "tcp": _vec(s.tcp), "seen": _vec(seen), "mm": _mm(off, 1)}
        p0 = stations[0]
        seen_move, rec_move = seen - p0.tcp, s.tcp - p0.tcp
        along = [o.name for o in stations[1:] if o is not s and _angle_deg(
            seen_move, o.tcp - p0.tcp) < 15 and _angle_deg(rec_move, o.tcp - p0.tcp) > 45]
        if i > 0 and along:
            item = sentence("station_moved_wrong_axis", other=along[0], reference=p0.name,
                            move=_vec(rec_move), seen_move=_vec(seen_move), station=s.name)
        elif copied:
            item = sentence("station_tcp_copied", other=copied[0], **params)
        else:
            item = sentence("station_tcp_stale", **params)
        h = Hypothesis("station_tcp_stale", item, [], rest, None, sentence(
            "hint_recapture_station", station=s.name), specific=False, fit=fit)
        out.append(h)
    return out


# ---------------------------------------------------------------------------------------------
# the analysis


@dataclass
class ConsistencyReport:
    """What :func:`analyse` found. ``checked`` False: not enough data yet (nothing said)."""

    checked: bool
    consistent: bool = True
    finding: Hypothesis | None = None
    alternatives: list[Hypothesis] = field(default_factory=list)
    disagreements: list[dict[str, Any]] = field(default_factory=list)
    worst_mm: float = 0.0
    tolerance_mm: float = 0.0
    note: dict[str, Any] | None = None  # e.g. one touch merely off (left to the solver)

    @property
    def fix(self) -> dict[str, Any] | None:
        if self.finding is None or self.alternatives:
            return None
        return self.finding.fix

    def message_item(self) -> dict[str, Any]:
        if self.finding is not None:
            item = self.finding.item
            if self.alternatives:
                other = self.alternatives[0].item
                return sentence("mistake_ambiguous", first=item,
                                other=other)
            return item
        return sentence("no_single_mistake", mm=_mm(self.worst_mm))

    def to_dict(self) -> dict[str, Any]:
        item = self.message_item() if not self.consistent else None
        return {
            "checked": self.checked,
            "consistent": self.consistent,
            "code": None if self.consistent else (self.finding.code if self.finding
                                                  else "no_single_mistake"),
            "message": item["message"] if item else None,
            "message_code": item["code"] if item else None,
            "params": item["params"] if item else {},
            "finding": self.finding.to_dict() if self.finding else None,
            "alternatives": [a.to_dict() for a in self.alternatives],
            "fix": self.fix,
            "disagreements": self.disagreements,
            "worst_mm": round(self.worst_mm, 4),
            "tolerance_mm": round(self.tolerance_mm, 4),
            "note": self.note,
        }

    def error(self) -> InconsistentDataError:
        """The refusal: message, hint and the machine-readable finding, fix and problems."""
        item = self.message_item()
        if self.finding is not None and not self.alternatives:
            hint = self.finding.hint
        elif self.finding is not None:
            hint = sentence("hint_mistake_ambiguous")
        else:
            hint = sentence("hint_no_single_mistake")
        d = self.to_dict()
        return InconsistentDataError(
            item["message"], hint=hint["message"], message_code=item["code"],
            params=item["params"], hint_code=hint["code"], hint_params=hint["params"],
            mistake=d["code"], finding=d["finding"], alternatives=d["alternatives"],
            fix=d["fix"], problems=[{k: v for k, v in p.items()} for p in self.disagreements],
            worst_mm=d["worst_mm"], tolerance_mm=d["tolerance_mm"],
        )


def analyse(
    board: Board,
    touches: list[TouchObservation],
    stations: list[StationObservation],
    *,
    noise: NoiseModel | None = None,
) -> ConsistencyReport:
    """Check the data against the rigid model and name the gross mistake (module docstring).

    ``stations``: the first is P0 (camera-frame centres, mm, NaN = missing); one station is
    enough with three touches. Returns ``checked=False`` when there is too little to tell.
    """
    noise = noise or NoiseModel()
    stations = [o for o, sh in zip(stations, _shapes(board, [o.centres_cam for o in stations]),
                                   strict=True) if sh is not None]
    if not stations or len({t.index for t in touches}) < 3:
        return ConsistencyReport(checked=False)
    sigma = camera_sigma_mm(board, stations)
    base = fit_rigid(board, touches, stations, noise=noise, sigma_camera_mm=sigma)
    if base is None:
        return ConsistencyReport(checked=False)
    report = ConsistencyReport(True, base.consistent, worst_mm=base.worst_mm,
                               tolerance_mm=base.tol_touch_mm)
    if base.consistent:
        return report

    def fits(h: Hypothesis) -> bool:
        tt = h.touches or touches
        ss = h.stations or stations
        sg = camera_sigma_mm(board, ss) if h.code in ("cloud_units",) else sigma
        h.fit = h.fit or fit_rigid(board, tt, ss, noise=noise, sigma_camera_mm=sg,
                                   refine=False)
        if h.fit is None or not h.fit.consistent:
            return False
        return bool(base.sides) and not h.fit.sides or \
            base.worst_mm > DROP * max(h.fit.worst_mm, 1e-9)

    # tiers by what they change (all names / the clouds, one touch, station TCPs, one TCP
    # free): the first tier with a fitting alternative answers; rivals are sought within it
    tiers = [
        lambda: [*_label_hypotheses(board, touches), *_cloud_hypotheses(stations)],
        lambda: _touch_hypotheses(board, touches),
        lambda: (_station_hypotheses(stations, _suspect_stations(board, touches, stations))
                 if len(stations) >= 2 else []),
        lambda: _stale_hypotheses(board, touches, stations, noise, sigma),
    ]
    candidates, order = [], []
    for tier in tiers:
        hyps = tier()
        order = [id(h) for h in hyps]
        candidates = [h for h in hyps if fits(h)]
        if candidates:
            break
    if candidates:
        candidates.sort(key=lambda h: h.fit.worst_mm)
        best = candidates[0]
        # a rival counts when it fits about as well (within 3× of the best's worst residual)
        rivals = [h for h in candidates[1:] if h.fit.worst_mm < 3 * max(best.fit.worst_mm,
                                                                         base.tol_camera_mm / 3)]
        if rivals:  # equally good: name them in the fixed order of the hypothesis lists
            group = sorted([best, *rivals], key=lambda h: order.index(id(h)))
            best, rivals = group[0], group[1:]
        report.finding, report.alternatives = best, rivals
        report.disagreements = base.disagreements(touches)
        return report
    if len(touches) >= 4:
        for j, t in enumerate(touches):
            rest = touches[:j] + touches[j + 1:]
            f = fit_rigid(board, rest, stations, noise=noise, sigma_camera_mm=sigma,
                          refine=False)
            if f is not None and f.consistent:
                report.consistent = True  # the solver's robust weights handle one bad touch
                report.note = sentence("one_touch_off", touch=t.label, mm=_mm(base.touch_mm[j]))
                return report
    report.disagreements = base.disagreements(touches)
    return report


def check_consistency(board, touches, stations, *, noise=None) -> ConsistencyReport:
    """:func:`analyse`, raising :class:`InconsistentDataError` when the data disagree."""
    report = analyse(board, touches, stations, noise=noise)
    if report.checked and not report.consistent:
        raise report.error()
    return report


# ---------------------------------------------------------------------------------------------
# applying a fix to a session (the CLI's --apply-fix; the service applies its own records)


def apply_fix_observations(fix: dict[str, Any], board: Board,
                           touches: list[TouchObservation],
                           stations: list[StationObservation]):
    """``fix`` applied to observations (copies): ``(touches, stations)``. Touch indices follow
    ``touches``, station names ``stations``. Raises as :func:`apply_fix`."""
    action, ch = fix["action"], fix["changes"]
    touches, stations = list(touches), list(stations)
    by_name = {s.name: i for i, s in enumerate(stations)}

    def restation(name, tcp=None, centres=None):
        i = by_name[name]
        s = stations[i]
        stations[i] = StationObservation(s.name, s.tcp if tcp is None else tcp,
                                         s.centres_cam if centres is None else centres)

    if action == "rename_corners":
        touches = [TouchObservation(board.corner_index(ch["rename"][t.label]), t.base,
                                    ch["rename"][t.label]) if t.label in ch["rename"] else t
                   for t in touches]
    elif action == "rename_touch":
        t = touches[ch["index"]]
        touches[ch["index"]] = TouchObservation(board.corner_index(ch["corner"]), t.base,
                                                ch["corner"])
    elif action == "drop_touch":
        t = touches[ch["index"]]
        if ch.get("circle"):
            r, c = ch["circle"]
            touches[ch["index"]] = TouchObservation(board.index(r, c), t.base, f"({r}, {c})")
        else:
            del touches[ch["index"]]
    elif action == "swap_tcps":
        a, b = ch["stations"]
        ta, tb = stations[by_name[a]].tcp, stations[by_name[b]].tcp
        restation(a, tcp=tb)
        restation(b, tcp=ta)
    elif action == "set_tcp":
        restation(ch["station"], tcp=np.asarray(ch["tcp"], float))
    elif action == "scale_clouds":
        for s in list(stations):
            restation(s.name, centres=s.centres_cam * float(ch["factor"]))
    elif action == "mirror_x":
        for s in list(stations):
            restation(s.name, centres=s.centres_cam * [-1.0, 1.0, 1.0])
    else:
        raise DegenerateDataError(message_code="err_fix_not_automatic",
                                  params={"action": repr(action)},
                                  hint_code="hint_fix_measure_again")
    return touches, stations


def apply_fix(session, fix: dict[str, Any]) -> list[str]:
    """Apply ``fix`` (from a report) to a :class:`calib_core.session.Session` in place.

    Returns what was changed, one line each. Touch indices follow ``session.touches``,
    station names ``session.stations``.

    Raises
    ------
    DegenerateDataError
        The fix needs a new measurement (no automatic change is possible).
    """
    from .session import Touch

    action, ch = fix["action"], fix["changes"]
    board = session.board
    done = []
    if action == "rename_corners":
        new = []
        for t in session.touches:
            if t.corner in ch["rename"]:
                c = ch["rename"][t.corner]
                new.append(Touch(t.base, board.corner_row_col(c), c))
                done.append(f"touch {t.corner} → {c}")
            else:
                new.append(t)
        session.touches = new
    elif action == "rename_touch":
        t = session.touches[ch["index"]]
        session.touches[ch["index"]] = Touch(t.base, board.corner_row_col(ch["corner"]),
                                             ch["corner"])
        done.append(f"touch {ch['touch']} → {ch['corner']}")
    elif action == "drop_touch":
        t = session.touches[ch["index"]]
        if ch.get("circle"):  # touched the neighbour: keep it as the circle it is
            r, c = ch["circle"]
            session.touches[ch["index"]] = Touch(t.base, (int(r), int(c)), None)
            done.append(f"touch {ch['touch']} → circle (row {r}, col {c})")
        else:
            del session.touches[ch["index"]]
            done.append(f"touch {ch['touch']} dropped")
    elif action == "swap_tcps":
        a, b = (next(s for s in session.stations if s.name == n) for n in ch["stations"])
        a.tcp, b.tcp = b.tcp.copy(), a.tcp.copy()
        done.append(f"TCPs of {a.name} and {b.name} swapped")
    elif action == "set_tcp":
        s = next(s for s in session.stations if s.name == ch["station"])
        s.tcp = np.asarray(ch["tcp"], float)
        done.append(f"TCP of {s.name} → {_vec(s.tcp)} mm")
    elif action == "scale_clouds":
        for s in [*session.stations, *session.verification_stations]:
            s.cloud = (s.cloud * float(ch["factor"])).astype(np.float32)
        done.append(f"clouds read as {ch['unit']} (×{ch['factor']:g})")
    elif action == "mirror_x":
        for s in [*session.stations, *session.verification_stations]:
            s.cloud = (s.cloud * np.array([-1, 1, 1], np.float32)).astype(np.float32)
        done.append("x of every cloud negated")
    else:
        raise DegenerateDataError(message_code="err_fix_not_automatic",
                                  params={"action": repr(action)},
                                  hint_code="hint_fix_measure_again")
    return done


__all__ = [
    "ConsistencyReport",
    "InconsistentDataError",
    "RigidFit",
    "analyse",
    "apply_fix",
    "apply_fix_observations",
    "check_consistency",
    "fit_rigid",
]
