"""Checks that tell the operator what went wrong and what to redo. Each finding is a sentence.

All lengths in mm; touch residuals in base axes; rigidity in the camera frame.
"""

from __future__ import annotations

import numpy as np

from .board import Board
from .lift import _weighted_kabsch
from .messages import mm, sentence
from .move_length import move_length_ratio
from .session import Touch
from .solve import Diagnostic, NoiseModel, SolveResult, StationObservation

TOUCH_TOLERANCE_MM = 0.2
RIGIDITY_WARN_MM = 0.1
AXES = "XYZ"


def _axis_phrase(v) -> str:
    """'0.98 mm off along +Y' for the dominant component of a residual vector (base axes)."""
    return _axis_parts(v)[0]


def _axis_parts(v) -> tuple[str, str, dict]:
    """The axis phrase, its template variant (``axis`` | ``vec``) and its params."""
    v = np.asarray(v, dtype=float)
    a = int(np.argmax(np.abs(v)))
    share = abs(v[a]) / max(np.linalg.norm(v), 1e-12)
    sign = "+" if v[a] >= 0 else "−"
    norm = mm(np.linalg.norm(v))
    if share > 0.8:
        axis = f"{sign}{AXES[a]}"
        return f"{norm} mm off along {axis}", "axis", {"mm": norm, "axis": axis}
    vec = f"({v[0]:+.2f}, {v[1]:+.2f}, {v[2]:+.2f})"
    return f"{norm} mm off {vec}", "vec", {"mm": norm, "vec": vec}


def check_touches(board: Board, touches: list[Touch], *, tol_mm: float = TOUCH_TOLERANCE_MM):
    """Compare touched circles with the board geometry, as soon as two exist.

    Returns a list of dicts ``{"corner", "deviation_mm", "residual_mm", "message", "ok"}``,
    each with the sentence's ``code`` and ``params`` (calib_core.messages) for translation.
    Two touches: their distance against the board's. Three: the three distances (the touch whose
    two distances are off is named). Four or more: each touch against the rigid board fitted to
    the others (leave-one-out), so a single bad touch is named with its axis.
    """
    label = [t.corner or f"({t.circle[0]}, {t.circle[1]})" for t in touches]
    B = board.points_mm()[[board.index(*t.circle) for t in touches]]
    P = np.array([t.base for t in touches], dtype=float)
    n = len(touches)
    out = []
    if n < 2:
        return out
    if n <= 3:
        dev = np.zeros(n)
        worst_pair = {}
        for i in range(n):
            for j in range(i + 1, n):
                d = np.linalg.norm(P[i] - P[j]) - np.linalg.norm(B[i] - B[j])
                worst_pair[(i, j)] = d
        for i in range(n):
            ds = [abs(d) for (a, b), d in worst_pair.items() if i in (a, b)]
            dev[i] = min(ds) if n == 3 else ds[0]
        for i in range(n):
            ok = dev[i] <= tol_mm
            if n == 2:
                d = worst_pair[(0, 1)]
                code = ("touch_pair_ok" if ok else
                        "touch_pair_longer" if d > 0 else "touch_pair_shorter")
                params = {"a": label[0], "b": label[1], "mm": mm(abs(d))}
                msg = (
                    f"{label[0]}–{label[1]} distance matches the board within {abs(d):.2f} mm"
                    if ok
                    else f"{label[0]}–{label[1]} distance is {abs(d):.2f} mm "
                    f"{'longer' if d > 0 else 'shorter'} than on the board: touch one of them "
                    "again (a third corner will tell which)"
                )
            else:
                code = "touch_corner_ok" if ok else "touch_corner_off_distances"
                params = {"corner": label[i], "mm": mm(dev[i])}
                msg = (
                    f"corner {label[i]} agrees with the board geometry ({dev[i]:.2f} mm)"
                    if ok
                    else f"corner {label[i]}: its distances to the others are off by ≥ "
                    f"{dev[i]:.2f} mm — touch {label[i]} again"
                )
            out.append(
                {"corner": label[i], "deviation_mm": float(dev[i]), "residual_mm": None,
                 "message": msg, "ok": bool(ok), "code": code, "params": params}
            )
        return out
    # leave-one-out against the rigid board fitted to the others; a flagged touch is dropped
    # from later fits so that one bad touch does not make its neighbours look bad too
    flagged: set[int] = set()
    res_all = [np.zeros(3)] * n
    while True:
        good = [i for i in range(n) if i not in flagged]
        if len(good) < 4:
            break
        worst, worst_dev = None, tol_mm
        for i in good:
            others = np.array([j for j in good if j != i])
            R, t = _weighted_kabsch(B[others], P[others], np.ones(len(others)))
            res_all[i] = P[i] - (R @ B[i] + t)
            if np.linalg.norm(res_all[i]) > worst_dev:
                worst, worst_dev = i, float(np.linalg.norm(res_all[i]))
        if worst is None:
            break
        flagged.add(worst)
    good = [i for i in range(n) if i not in flagged]
    if len(good) >= 3:
        R, t = _weighted_kabsch(B[good], P[good], np.ones(len(good)))
        for i in flagged:
            res_all[i] = P[i] - (R @ B[i] + t)
    for i in range(n):
        res = res_all[i]
        dev = float(np.linalg.norm(res))
        ok = i not in flagged
        phrase, variant, params = _axis_parts(res)
        msg = (
            f"corner {label[i]} agrees with the board geometry ({dev:.2f} mm)"
            if ok
            else f"corner {label[i]} is {phrase} — touch {label[i]} again"
        )
        code = "touch_corner_ok" if ok else f"touch_corner_off_{variant}"
        params = {"corner": label[i], "mm": mm(dev)} if ok else {"corner": label[i], **params}
        out.append(
            {"corner": label[i], "deviation_mm": dev, "residual_mm": res.tolist(),
             "message": msg, "ok": bool(ok), "code": code, "params": params}
        )
    return out


def mark_reported_touches(touch_checks: list[dict], diagnostics) -> list[dict]:
    """``touch_checks`` (:func:`check_touches`) with ``"reported_as": "touch_outlier"`` on each
    failed check whose corner a solve finding (``touch_outlier``) already names, so one bad
    touch is one finding: the solve's, which weighs it against camera and touches and carries
    the retouch action. New dicts; the checks themselves (deviation, ok) are unchanged."""
    named = {d.extra.get("corner") for d in diagnostics if d.code == "touch_outlier"}
    return [{**c, "reported_as": "touch_outlier"} if not c.get("ok", True)
            and c.get("corner") in named else dict(c) for c in touch_checks]


def touch_check_findings(touch_checks: list[dict], diagnostics) -> list[dict]:
    """The failed touch checks to list beside the solve's findings: those whose corner no
    ``touch_outlier`` finding names (works on stored records without ``reported_as``)."""
    marked = mark_reported_touches(touch_checks, diagnostics)
    return [c for c in marked if not c.get("ok", True) and "reported_as" not in c]


def board_rigidity(points_cam, board: Board):
    """Similarity fit of the board model to lifted centres (N, 3) camera mm, NaN allowed.

    Returns ``{"rms_mm", "max_mm", "worst_index", "scale_ppm", "n"}``: the residual after the
    best rigid+scale fit and the scale of the lifted board against the printed one.
    """
    P = np.asarray(points_cam, dtype=float)
    ok = np.all(np.isfinite(P), axis=1)
    B = board.points_mm()
    if ok.sum() < 4:
        return None
    Bo, Po = B[ok], P[ok]
    R, t = _weighted_kabsch(Bo, Po, np.ones(len(Bo)))
    # scale from the Umeyama closed form
    cb, cp = Bo.mean(0), Po.mean(0)
    s = float(np.sum((Po - cp) * ((Bo - cb) @ R.T)) / np.sum((Bo - cb) ** 2))
    rigid_res = np.linalg.norm(Po - (Bo @ R.T + t), axis=1)
    res = np.linalg.norm(Po - cp - s * (Bo - cb) @ R.T, axis=1)
    worst = int(np.flatnonzero(ok)[np.argmax(rigid_res)])
    return {
        "rms_mm": float(np.sqrt(np.mean(rigid_res**2))),
        "max_mm": float(rigid_res.max()),
        "similarity_rms_mm": float(np.sqrt(np.mean(res**2))),
        "worst_index": worst,
        "scale_ppm": (s - 1.0) * 1e6,
        "n": int(ok.sum()),
    }


def solve_diagnostics(
    result: SolveResult,
    stations: list[StationObservation],
    board: Board,
    *,
    tol_mm: float = TOUCH_TOLERANCE_MM,
    rigidity: list[dict | None] | None = None,
    prior: NoiseModel | None = None,
) -> list[Diagnostic]:
    """Sentences about the solved calibration: bad touches, rigidity, move-length ratio (± 1σ).

    ``rigidity`` may give each station's :func:`board_rigidity` of the measured centres (when the
    observations hold board-model-fitted centres, whose rigidity is 0 by construction).
    ``prior``: the session's noise prior, for the move-length σ of a method that estimates no
    noise (``result.noise`` None; default :class:`NoiseModel`).
    """
    out: list[Diagnostic] = []
    for tr in result.touch_residuals:
        if tr.weight < 0.5 or tr.norm_mm > tol_mm:
            phrase, variant, params = _axis_parts(tr.residual_mm)
            out.append(
                Diagnostic(
                    "touch_outlier",
                    "warning",
                    "",  # rendered from the catalog (message_code below)
                    tr.norm_mm,
                    {"corner": tr.label, "residual_mm": tr.residual_mm.tolist(), "action":
                     f"retouch:{tr.label}", "message_code": f"touch_outlier_{variant}",
                     "params": {"corner": tr.label, "weight": f"{tr.weight:.2f}", **params}},
                )
            )
    for i, s in enumerate(stations):
        rig = rigidity[i] if rigidity is not None else board_rigidity(s.centres_cam, board)
        if rig is None:
            continue
        sev = "warning" if rig["rms_mm"] > RIGIDITY_WARN_MM else "info"
        r, c = board.row_col(rig["worst_index"])
        msg = (
            f"Station {s.name}: the {rig['n']} lifted centres fit the printed board with "
            f"{rig['rms_mm']:.3f} mm RMS (worst circle ({r}, {c}) {rig['max_mm']:.3f} mm)."
        )
        if sev == "warning":
            msg += f" Check the cloud around circle ({r}, {c}) and capture {s.name} again."
        params = {"station": s.name, "n": str(rig["n"]), "rms": mm(rig["rms_mm"], 3),
                  "circle": f"({r}, {c})", "max": mm(rig["max_mm"], 3)}
        out.append(
            Diagnostic("board_rigidity", sev, msg, rig["rms_mm"], {"station": s.name, **rig,
                       "action": f"recapture:{s.name}" if sev == "warning" else None,
                       "message_code": f"board_rigidity_{sev}", "params": params})
        )
    ratio = _move_length_finding(stations, result.noise, prior or NoiseModel())
    if ratio is not None:
        out.append(ratio)
    return out


#: a significant move-length deviation beyond this (ppm) asks to check units and sensor
MOVE_RATIO_CHECK_PPM = 2000.0


def _move_length_finding(stations: list[StationObservation], noise: dict | None,
                         prior: NoiseModel):
    """The camera-vs-commanded move length (calib_core.move_length) as one sentence with its 1σ
    from the solve's noise (``noise``: ``SolveResult.noise``; ``prior`` when the method
    estimates none). A deviation is named only beyond SIGNIFICANT_SIGMA·σ."""
    if noise:
        robot, camera = noise.get("robot_mm"), noise.get("camera_mm")
    else:
        robot, camera = prior.robot_mm, prior.camera_mm
    r = move_length_ratio(stations, robot_mm=robot, camera_mm=camera)
    if r is None:
        return None
    ppm = r.ppm
    shown = {"ppm": f"{abs(ppm):.0f}", "signed": f"{ppm:+.0f}", "sigma": f"{r.sigma_ppm:.0f}",
             "n": str(r.moves), "length": f"{r.length_mm:.0f}"}
    check = r.significant and abs(ppm) > MOVE_RATIO_CHECK_PPM
    if not np.isfinite(r.sigma_ppm):
        variant = "unknown"
    elif r.significant:
        variant = ("longer" if ppm > 0 else "shorter") + ("_check" if check else "")
    else:
        variant = "noise"
    said = sentence(f"move_ratio_{variant}", **shown)
    return Diagnostic("move_length_ratio", "warning" if check else "info", said["message"], ppm, {
        "sigma_ppm": r.sigma_ppm, "significant": r.significant, "moves": r.moves,
        "length_mm": r.length_mm, "message_code": said["code"], "params": said["params"]})
