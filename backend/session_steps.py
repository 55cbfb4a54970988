"""The session view's step bar: allowed events, current step, each step's status and reason.

The decision is :func:`backend.workflow.steps_view` (pure, on :class:`~backend.workflow.Facts`);
this module only reads what it needs from a stored session, so the browser draws what the server
decides instead of mirroring the state table.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np

from calib_core.plan import PLANS, paper_plan, recommended_plan

from . import workflow as wf


@lru_cache(maxsize=4)
def plan_names(kind: str) -> tuple[str, ...]:
    """The station names of a plan kind (``recommended``: 14, ``paper``: P0, PX, PY)."""
    make = paper_plan if kind == "paper" else recommended_plan
    return tuple(make(np.zeros(3)).names)


def _flagged(rec, phase: str) -> frozenset[str]:
    checks = rec.touch_checks.get(phase, [])
    return frozenset(c["corner"] for c in checks if not c.get("ok", True))


def step_fields(rec, facts: wf.Facts, *, camera_kind: str, mistake: bool) -> dict:
    """``allowed_events``, ``current_step`` and ``steps`` of the session view.

    ``facts``: the session's next-action facts (service ``_facts``); ``camera_kind``: the
    server's camera source (``sim``, ``folder``, ``upload``); ``mistake``: the consistency
    analysis names a gross mistake now."""
    items = [*rec.verification_touches.values(), *rec.verification_stations.values()]
    v = rec.verification
    facts = replace(
        facts,
        flagged_corners=_flagged(rec, "calibration"),
        flagged_verification_corners=_flagged(rec, "verification"),
        result="none" if rec.result is None else "stale" if rec.result_stale else "fresh",
        verification_result="none" if v is None else "stale" if rec.verification_stale
        else "pass" if v.get("passed") else "fail",
        verification_data_stale=any(i.stale for i in items),
        plan_stations=plan_names(rec.setup.get("plan") or PLANS[0]),
        camera_captures=camera_kind != "upload",
        mistake=mistake,
    )
    return wf.steps_view(wf.State(rec.state), facts)
