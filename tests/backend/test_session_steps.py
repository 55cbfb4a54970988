"""The step bar decided by the server (workflow.steps_view): one current step, statuses with
reasons, allowed events — in every state over sampled facts, in named situations, and in the
session view over the API."""

from __future__ import annotations

from dataclasses import replace

from hypothesis import given, settings
from hypothesis import strategies as st

from backend import workflow as wf
from backend.session_steps import plan_names
from backend.workflow import Facts, steps_view
from backend.workflow import State as S

from .conftest import API, new_session

PLAN = plan_names("recommended")
STATUSES = {"done", "current", "todo", "warn", "stale", "failed", "blocked"}
REASONS = {None, *wf.STEP_REASONS}
corners = st.frozensets(st.sampled_from("ABCD"))

facts_st = st.builds(
    Facts,
    corners=corners,
    stations=st.lists(st.sampled_from(PLAN), unique=True).map(tuple),
    verification_corners=corners,
    verification_stations=st.integers(0, 6),
    verification_started=st.booleans(),
    flagged_corners=corners,
    flagged_verification_corners=corners,
    result=st.sampled_from(["none", "fresh", "stale"]),
    verification_result=st.sampled_from(["none", "pass", "fail", "stale"]),
    verification_data_stale=st.booleans(),
    plan_stations=st.sampled_from([PLAN, plan_names("paper")]),
    camera_captures=st.booleans(),
    mistake=st.booleans(),
)


def by_step(view) -> dict:
    return {x["step"]: x for x in view["steps"]}


@settings(max_examples=300, deadline=None)
@given(state=st.sampled_from(list(S)), facts=facts_st)
def test_one_current_step_and_known_codes(state, facts):
    v = steps_view(state, facts)
    steps = by_step(v)
    assert list(steps) == list(wf.STEPS)
    assert v["allowed_events"] == [e.value for e in wf.allowed_events(state)]
    assert all(x["status"] in STATUSES and x["reason"] in REASONS for x in v["steps"])
    # done and to-do need no reason; every other status says why
    assert all((x["reason"] is None) == (x["status"] in ("done", "todo"))
               for x in v["steps"] if x["status"] != "current")
    if state is S.ACCEPTED:
        assert {x["status"] for x in v["steps"]} == {"done"}
        assert v["current_step"] == "accept"
        return
    nows = [x["step"] for x in v["steps"] if x["status"] == "current"]
    assert nows in ([v["current_step"]], [])
    if not nows:  # the only step without "current": a failed verification, shown as failed
        assert state is S.VERIFICATION_FAILED and steps["verify"]["status"] == "failed"
    assert steps["setup"]["status"] == "done" and v["current_step"] != "setup"


def test_mistake_at_p0_reads_now_on_one_step_only():
    """Issue 14 nit: with the mistake block shown after P0, Touch and Capture both read "now".
    The flow stays at the capture (the fix is offered there, or the next move tells which)."""
    f = Facts(corners=frozenset("ABCD"), stations=("P0",), plan_stations=PLAN, mistake=True)
    v = steps_view(S.CAPTURING, f)
    steps = by_step(v)
    assert v["current_step"] == "capture" and steps["capture"]["reason"] == "mistake"
    assert [x["step"] for x in v["steps"] if x["status"] == "current"] == ["capture"]
    assert steps["touch"]["status"] == "done"
    # a complete paper plan: the same, and the solve waits
    v = steps_view(S.READY_TO_SOLVE, replace(f, stations=("P0", "PX", "PY"),
                                             plan_stations=plan_names("paper")))
    assert v["current_step"] == "capture" and by_step(v)["solve"]["status"] == "todo"


def test_plan_pending_keeps_capture_current_with_solve_possible():
    f = Facts(corners=frozenset("ABCD"), stations=("P0", "PX", "PY", "PXn"), plan_stations=PLAN)
    v = steps_view(S.READY_TO_SOLVE, f)
    steps = by_step(v)
    assert v["current_step"] == "capture" and steps["capture"]["reason"] == "plan_stations_left"
    assert steps["solve"]["status"] == "todo" and "solve" in v["allowed_events"]
    # the paper's plan is complete with three: solve is the step
    v = steps_view(S.READY_TO_SOLVE, replace(f, plan_stations=plan_names("paper")))
    assert v["current_step"] == "solve"
    # while touching, the capture step is blocked and says why
    v = steps_view(S.TOUCHING, Facts(corners=frozenset("AB"), plan_stations=PLAN))
    assert by_step(v)["capture"] == {"step": "capture", "status": "blocked",
                                     "reason": "needs_touches"}


def test_verification_walks_four_stations_when_the_camera_captures():
    f = Facts(corners=frozenset("ABCD"), stations=PLAN, result="fresh", plan_stations=PLAN,
              verification_corners=frozenset("ABCD"), verification_stations=2,
              verification_started=True)
    assert steps_view(S.READY_TO_VERIFY, f)["current_step"] == "vcapture"
    assert by_step(steps_view(S.READY_TO_VERIFY, f))["verify"]["status"] == "todo"
    # uploads: verify is the step as soon as one station is there
    assert steps_view(S.READY_TO_VERIFY, replace(f, camera_captures=False))["current_step"] \
        == "verify"
    failed = steps_view(S.VERIFICATION_FAILED, replace(f, verification_result="fail"))
    assert failed["current_step"] == "verify"
    assert by_step(failed)["accept"] == {"step": "accept", "status": "blocked",
                                         "reason": "verification_failed"}


def test_the_session_view_carries_the_step_bar(client):
    s = new_session(client, operator="ada")
    assert s["current_step"] == "touch" and s["allowed_events"] == ["touch", "touches_done"]
    assert by_step(s)["solve"] == {"step": "solve", "status": "blocked",
                                   "reason": "needs_touches"}
    sid = s["id"]
    for c in "ABCD":
        r = client.put(f"{API}/sessions/{sid}/touches/{c}", json={"from_robot": True})
        assert r.status_code == 200, r.text
    s = client.get(f"{API}/sessions/{sid}").json()
    assert s["current_step"] == "capture"
    assert by_step(s)["capture"]["reason"] == "plan_stations_left"
    assert by_step(s)["touch"]["status"] == "done"


@settings(max_examples=200, deadline=None)
@given(state=st.sampled_from([s for s in S if s is not S.ACCEPTED]), facts=facts_st)
def test_current_step_does_what_next_action_says(state, facts):
    """Without a mistake or stations left to walk, the current step is next_action's step."""
    facts = replace(facts, mistake=False, plan_stations=())
    if state is S.TOUCHING:
        facts = replace(facts, corners=facts.corners - {"D"})
    if state is S.CAPTURING:
        facts = replace(facts, stations=tuple(n for n in facts.stations if n != "PY"))
    code = wf.next_action(state, facts).code
    step = {"touch_corner": "touch", "capture_station": "capture", "solve": "solve",
            "start_verification": "vtouch", "verification_touch": "vtouch",
            "verification_station": "vcapture", "verify": "verify",
            "redo_verification": "verify", "accept": "accept"}[code]
    v = steps_view(state, facts)
    if v["current_step"] == "vcapture" and step == "verify":
        assert state is S.READY_TO_VERIFY and facts.verification_stations < 4
    else:
        assert v["current_step"] == step
