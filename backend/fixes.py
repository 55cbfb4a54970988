"""Gross-mistake analysis of a stored session and the one-click fixes (calib_core.consistency).

The analysis runs on what the session already holds: the fresh calibration touches and the
camera-frame centres each station's capture stored (``summary["centres_cam"]``), so it is
there as soon as P0 and three corners exist, before PX/PY. A fix is applied to the records
(touch names, station TCPs, cloud blobs), recorded in ``SessionRec.fixes_applied`` (the
session's fix history, shown as ``fixes_applied``) and makes an earlier result stale.
"""

from __future__ import annotations

import io
import time
from typing import Any

import numpy as np

from calib_core.board import Board
from calib_core.consistency import ConsistencyReport, analyse
from calib_core.messages import sentence
from calib_core.solve import NoiseModel, StationObservation, TouchObservation

from .errors import Conflict
from .store import SessionRec, TouchRec

#: fixes the service can apply to the records (a dropped corner cannot go back in the workflow:
#: the operator touches it again instead, which the sentence says)
APPLICABLE = {"rename_corners", "rename_touch", "swap_tcps", "set_tcp", "scale_clouds",
              "mirror_x"}


def observations(rec: SessionRec, board: Board):
    """(touches, stations) of the fresh calibration data, in the pipeline's order."""
    touches = [TouchObservation(board.corner_index(t.corner), np.asarray(t.base, float),
                                t.corner)
               for t in sorted(rec.touches.values(), key=lambda t: t.corner) if not t.stale]
    stations = []
    for s in rec.stations.values():
        c = s.summary.get("centres_cam")
        if s.stale or not c:
            continue
        centres = np.array([[np.nan if v is None else v for v in p] for p in c], float)
        stations.append(StationObservation(s.name, np.asarray(s.tcp, float), centres))
    return touches, stations


def _key(rec: SessionRec) -> tuple:
    return (tuple((k, tuple(t.base), t.stale) for k, t in sorted(rec.touches.items())),
            tuple((s.name, tuple(s.tcp), s.cloud_blob, s.stale) for s in rec.stations.values()),
            str(rec.setup.get("board")))


class ConsistencyCache:
    """Reports by the session's data (the analysis of a mistaken session takes ~0.1–1 s)."""

    def __init__(self, size: int = 64) -> None:
        self._d: dict[tuple, ConsistencyReport] = {}
        self._size = size

    def report(self, rec: SessionRec, board: Board) -> ConsistencyReport:
        key = _key(rec)
        if key not in self._d:
            if len(self._d) >= self._size:
                self._d.pop(next(iter(self._d)))
            touches, stations = observations(rec, board)
            order = sorted(stations, key=lambda s: s.name != "P0")  # P0 first
            self._d[key] = analyse(board, touches, order, noise=NoiseModel())
        return self._d[key]


def offered_fix(rec: SessionRec, report: ConsistencyReport) -> dict[str, Any] | None:
    """The fix the service offers for this report (with its apply route), or None."""
    fix = report.fix
    if fix is None or fix["action"] not in APPLICABLE:
        return None
    code = report.finding.code
    return {**fix, "code": code, "apply": {
        "method": "POST", "url": f"/api/v1/sessions/{rec.id}/fixes/{code}/apply"}}


def view(rec: SessionRec, report: ConsistencyReport) -> dict[str, Any] | None:
    """``consistency`` of the session view: None until there is enough data to tell."""
    if not report.checked:
        return None
    d = report.to_dict()
    d["fix"] = offered_fix(rec, report)
    return d


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def apply(rec: SessionRec, fix: dict[str, Any], store) -> list[str]:
    """Apply an offered ``fix`` to the records in place; returns what changed (sentences)."""
    action, ch = fix["action"], fix["changes"]
    done = []
    if action == "rename_corners":
        fresh = {k: t for k, t in rec.touches.items() if not t.stale}
        renamed = {}
        for k, t in fresh.items():
            new = ch["rename"].get(k, k)
            renamed[new] = TouchRec(new, t.base, t.source, t.recorded_at)
        rec.touches = {**{k: t for k, t in rec.touches.items() if t.stale
                          and k not in renamed}, **renamed}
        done.append(", ".join(f"{a} → {b}" for a, b in ch["rename"].items()))
    elif action == "rename_touch":
        t = rec.touches.pop(ch["touch"])
        rec.touches[ch["corner"]] = TouchRec(ch["corner"], t.base, t.source, t.recorded_at)
        done.append(f"{ch['touch']} → {ch['corner']}")
    elif action == "swap_tcps":
        a, b = (rec.stations[n] for n in ch["stations"])
        a.tcp, b.tcp = b.tcp, a.tcp
        for s in (a, b):
            s.summary["tcp"] = s.tcp
        done.append(f"{a.name} ↔ {b.name}")
    elif action == "set_tcp":
        s = rec.stations[ch["station"]]
        s.tcp = [float(v) for v in ch["tcp"]]
        s.summary["tcp"] = s.tcp
        done.append(f"{s.name}: {s.tcp}")
    elif action in ("scale_clouds", "mirror_x"):
        m = (np.full(3, float(ch["factor"])) if action == "scale_clouds"
             else np.array([-1.0, 1.0, 1.0]))
        for s in [*rec.stations.values(), *rec.verification_stations.values()]:
            cloud = np.load(io.BytesIO(store.read_blob(s.cloud_blob)), allow_pickle=False)
            s.cloud_blob = store.put_blob(_npy((cloud * m).astype(np.float32)))
            c = s.summary.get("centres_cam")
            if c:  # lifted centres are linear in the cloud: transform them alike
                s.summary["centres_cam"] = [[None if v is None else float(v) * f
                                             for v, f in zip(p, m, strict=True)] for p in c]
        done.append(f"clouds × {m.tolist()}")
    else:
        raise Conflict(code="fix_not_applicable", message_code="err_fix_not_applicable",
                       params={"action": repr(action)},
                       hint_items=[sentence("hint_fix_measure_again")])
    rec.fixes_applied.append({
        "code": fix.get("code"), "action": action, "changes": ch, "applied_at": time.time(),
        "revision": rec.revision, "label": fix.get("label"), "done": done})
    return done
