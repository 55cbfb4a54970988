"""The session view: the JSON of a session record that the wizard, the API and OPC UA read.

Pure in the record (plus the consistency analysis' cache): ``view(rec)`` is what every
session answer carries; ``facts``/``next_action`` are the workflow's reading of the record.
"""

from __future__ import annotations

from typing import Any

from calib_core.board import Board
from calib_core.jsonable import jsonable
from calib_core.messages import sentence, untranslated
from calib_core.verify import DEFAULT_TOLERANCE_MM

from . import fixes, verdicts
from . import workflow as wf
from .session_steps import step_fields
from .store import SessionRec, StationRec, TouchRec


def board_of(rec: SessionRec) -> Board:
    return Board.from_dict(rec.setup["board"])


def fresh(items: dict) -> dict:
    return {k: v for k, v in items.items() if not v.stale}


def facts(rec: SessionRec) -> wf.Facts:
    v = rec.verification if not rec.verification_stale else None
    return wf.Facts(
        corners=frozenset(fresh(rec.touches)),
        stations=tuple(fresh(rec.stations)),
        verification_corners=frozenset(fresh(rec.verification_touches)),
        verification_stations=len(fresh(rec.verification_stations)),
        verification_mean_mm=(v or {}).get("mean_mm"),
        verification_max_mm=(v or {}).get("max_mm"),
        tolerance_mm=float(rec.setup.get("tolerance_mm", DEFAULT_TOLERANCE_MM)),
        verification_started=rec.verification_started,
    )


def next_action(rec: SessionRec) -> wf.NextAction:
    return wf.next_action(wf.State(rec.state), facts(rec))


def station_view(rec: SessionRec, s: StationRec, phase: str) -> dict:
    base = f"/api/v1/sessions/{rec.id}/{'' if phase == 'calibration' else 'verification/'}"
    return {
        "name": s.name, "tcp": s.tcp, "tcp_source": s.tcp_source, "stale": s.stale,
        "recorded_at": s.recorded_at, "width": s.width, "height": s.height,
        "circles_found": s.summary.get("circles_found"),
        "circles_expected": s.summary.get("circles_expected"),
        "valid_fraction": s.summary.get("valid_fraction"),
        "warnings": s.summary.get("warnings", []),
        "warning_items": s.summary.get("warning_items")
        or [untranslated(w) for w in s.summary.get("warnings", [])],
        "detection": s.summary.get("detection"),
        # circles found in the image without a valid 3D point (holes in the cloud)
        "holes": [i for i, p in enumerate(s.summary.get("centres_cam") or [])
                  if p is None or None in p],
        "image_url": f"{base}stations/{s.name}/image.png",
    }


def touch_view(t: TouchRec) -> dict:
    return {"corner": t.corner, "base": t.base, "source": t.source,
            "recorded_at": t.recorded_at, "stale": t.stale, "warnings": t.warnings,
            "warning_items": touch_items(t)}


def touch_items(t: TouchRec) -> list[dict]:
    """A touch's warnings as sentences (records from before sentences existed: text only)."""
    return t.warning_items or [untranslated(w) for w in t.warnings]


class SessionView:
    """Serializes session records; holds the consistency analysis' cache it shows."""

    def __init__(self, consistency: fixes.ConsistencyCache, camera_kind: str = "upload") -> None:
        self.consistency = consistency
        self.camera_kind = camera_kind  # the server's camera source (the step bar needs it)

    def view(self, rec: SessionRec) -> dict[str, Any]:
        def touches(d):
            return {k: {"corner": t.corner, "base": t.base, "source": t.source,
                        "recorded_at": t.recorded_at, "stale": t.stale, "warnings": t.warnings,
                        "warning_items": touch_items(t)}
                    for k, t in sorted(d.items())}

        def stations(d, phase):
            return [station_view(rec, s, phase) for s in d.values()]

        stale_list = [s for s in rec.stale if (
            (s["what"] == "result" and rec.result_stale)
            or (s["what"] == "verification_result" and rec.verification_stale)
            or (s["what"] == "verification_data" and any(
                i.stale for i in [*rec.verification_touches.values(),
                                  *rec.verification_stations.values()])))]
        out = jsonable({
            "id": rec.id,
            "state": rec.state,
            "revision": rec.revision,
            "next_action": next_action(rec).to_dict(),
            "created_at": rec.created_at,
            "updated_at": rec.updated_at,
            "setup": {k: v for k, v in rec.setup.items() if not k.startswith("_")},
            # what the wizard draws the board from (calib_core.board; not mirrored in JS)
            "board_geometry": board_of(rec).drawing_geometry(),
            "touches": touches(rec.touches),
            "touch_checks": rec.touch_checks.get("calibration", []),
            "stations": stations(rec.stations, "calibration"),
            "result": rec.result,
            "result_info": rec.result_info,
            "result_stale": rec.result_stale,
            "solve_verdict": verdicts.solve_verdict(rec),
            "touch_tolerance_mm": verdicts.touch_tolerance_mm(),
            "verification": {
                "started": rec.verification_started,
                "touches": touches(rec.verification_touches),
                "touch_checks": rec.touch_checks.get("verification", []),
                "stations": stations(rec.verification_stations, "verification"),
                "result": rec.verification,
                "result_stale": rec.verification_stale,
            },
            "stale": stale_list,
            "calibration_id": rec.calibration_id,
            **self.consistency_view(rec),
        })
        # the step bar as the server decides it (backend/session_steps.py)
        out.update(step_fields(rec, facts(rec), camera_kind=self.camera_kind,
                               mistake=out["next_action"]["code"] == "fix_mistake"))
        return out

    def consistency_view(self, rec: SessionRec) -> dict[str, Any]:
        """``consistency`` (gross-mistake analysis, from P0 + three corners on), the fixes
        applied so far and, while the data disagree, ``next_action`` = fix the mistake."""
        out: dict[str, Any] = {"consistency": None, "fixes_applied": rec.fixes_applied}
        if rec.state == wf.State.ACCEPTED.value:
            return out
        c = fixes.view(rec, self.consistency.report(rec, board_of(rec)))
        out["consistency"] = c
        if c and not c["consistent"]:
            out["next_action"] = {"code": "fix_mistake", "message": c["message"],
                                  "message_code": "fix_mistake", "fix": c["fix"], "params": {
                                      "mistake": sentence(c["message_code"], c["message"],
                                                          **c["params"])}}
        return out
