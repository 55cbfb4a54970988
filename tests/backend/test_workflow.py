"""backend/workflow.py: every (state, event) pair, valid and invalid, against the spec below."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from pathlib import Path

import pytest

from backend import workflow as wf
from backend.workflow import Event as E
from backend.workflow import Facts, InvalidTransition, advance, next_action
from backend.workflow import State as S

V = (S.SOLVED, S.READY_TO_VERIFY, S.VERIFIED, S.VERIFICATION_FAILED)

# The spec, written out independently of the module's table: (state, event) → next state.
SPEC: dict[tuple[S, E], S] = {
    (S.TOUCHING, E.TOUCH): S.TOUCHING,
    (S.TOUCHING, E.TOUCHES_DONE): S.CAPTURING,
    (S.CAPTURING, E.TOUCHES_DONE): S.CAPTURING,
    (S.READY_TO_SOLVE, E.TOUCHES_DONE): S.READY_TO_SOLVE,
    (S.CAPTURING, E.STATION): S.CAPTURING,
    (S.CAPTURING, E.STATIONS_DONE): S.READY_TO_SOLVE,
    (S.READY_TO_SOLVE, E.STATIONS_DONE): S.READY_TO_SOLVE,
    (S.READY_TO_SOLVE, E.SOLVE): S.SOLVED,
    (S.SOLVED, E.SOLVE): S.SOLVED,
    (S.READY_TO_VERIFY, E.SOLVE): S.READY_TO_VERIFY,
    (S.VERIFIED, E.SOLVE): S.READY_TO_VERIFY,
    (S.VERIFICATION_FAILED, E.SOLVE): S.READY_TO_VERIFY,
    (S.SOLVED, E.VERIFICATION_DATA): S.SOLVED,
    (S.VERIFIED, E.ACCEPT): S.ACCEPTED,
}
for s in V:
    # redoing calibration data after a solve: solve again
    SPEC[(s, E.TOUCHES_DONE)] = S.READY_TO_SOLVE
    SPEC[(s, E.STATIONS_DONE)] = S.READY_TO_SOLVE
    SPEC[(s, E.VERIFICATION_DATA_DONE)] = S.READY_TO_VERIFY
for s in (S.READY_TO_VERIFY, S.VERIFIED, S.VERIFICATION_FAILED):
    SPEC[(s, E.VERIFY_PASS)] = S.VERIFIED
    SPEC[(s, E.VERIFY_FAIL)] = S.VERIFICATION_FAILED

ALL_PAIRS = list(itertools.product(S, E))


@pytest.mark.parametrize(("state", "event"), ALL_PAIRS, ids=[f"{s.value}-{e.value}"
                                                           for s, e in ALL_PAIRS])
def test_every_state_event_pair(state, event):
    if (state, event) in SPEC:
        assert advance(state, event) is SPEC[(state, event)]
        assert event in wf.allowed_events(state)
    else:
        with pytest.raises(InvalidTransition, match="cannot") as info:
            advance(state, event)
        body = info.value.to_dict()
        assert body["code"] == "invalid_transition"
        assert body["state"] == state.value and body["event"] == event.value
        assert body["hint"], "a refusal says what to do instead"
        assert event.value not in body["allowed_events"]


def test_table_is_exactly_the_spec():
    assert wf.TRANSITIONS == SPEC


def test_accepted_is_terminal():
    assert wf.allowed_events(S.ACCEPTED) == []
    with pytest.raises(InvalidTransition, match="accepted") as info:
        advance(S.ACCEPTED, E.TOUCHES_DONE)
    assert "new session" in info.value.hint


def test_every_state_is_reachable_from_the_initial_state():
    seen, frontier = {wf.INITIAL_STATE}, [wf.INITIAL_STATE]
    while frontier:
        s = frontier.pop()
        for ev in wf.allowed_events(s):
            t = advance(s, ev)
            if t not in seen:
                seen.add(t)
                frontier.append(t)
    assert seen == set(S)


def test_accept_refused_after_failed_verification_says_why():
    with pytest.raises(InvalidTransition) as info:
        advance(S.VERIFICATION_FAILED, E.ACCEPT)
    assert "failed" in info.value.hint


@pytest.mark.parametrize(
    ("present", "expected"),
    [(set(), E.TOUCH), ({"A", "B", "C"}, E.TOUCH), ({"A", "B", "C", "D"}, E.TOUCHES_DONE)],
)
def test_touch_event(present, expected):
    assert wf.touch_event(present) is expected


@pytest.mark.parametrize(
    ("present", "expected"),
    [({"P0"}, E.STATION), ({"P0", "PX", "S3"}, E.STATION), ({"P0", "PX", "PY"},
                                                             E.STATIONS_DONE)],
)
def test_station_event(present, expected):
    assert wf.station_event(present) is expected


def test_verification_event_needs_four_touches_and_one_station():
    assert wf.verification_event({"A", "B", "C", "D"}, 0) is E.VERIFICATION_DATA
    assert wf.verification_event({"A", "B", "C"}, 4) is E.VERIFICATION_DATA
    assert wf.verification_event({"A", "B", "C", "D"}, 1) is E.VERIFICATION_DATA_DONE


def test_invalidates_names_only_known_dependents():
    known = {"result", "verification_result", "verification_data"}
    for ev, what in wf.INVALIDATES.items():
        assert set(what) <= known, ev
    assert "result" in wf.INVALIDATES[E.TOUCHES_DONE]  # re-touching C after a solve


@pytest.mark.parametrize(
    ("state", "facts", "code", "words"),
    [
        (S.TOUCHING, Facts(corners=frozenset("AB")), "touch_corner", "circle C"),
        (S.CAPTURING, Facts(corners=frozenset("ABCD")), "capture_station", "P0"),
        (S.CAPTURING, Facts(stations=("P0",)), "capture_station", "+40 mm along X"),
        (S.CAPTURING, Facts(stations=("P0", "PX")), "capture_station", "along Y"),
        (S.READY_TO_SOLVE, Facts(), "solve", "Solve"),
        (S.SOLVED, Facts(), "start_verification", "Move the board"),
        (S.SOLVED, Facts(verification_started=True, verification_corners=frozenset("A")),
         "verification_touch", "corner B"),
        (S.SOLVED, Facts(verification_started=True, verification_corners=frozenset("ABCD")),
         "verification_station", "4 recommended"),
        (S.READY_TO_VERIFY, Facts(verification_stations=1), "verify", "3 more"),
        (S.READY_TO_VERIFY, Facts(verification_stations=4), "verify", "Verify"),
        (S.VERIFIED, Facts(verification_mean_mm=0.05, verification_max_mm=0.1), "accept",
         "0.100 mm"),
        (S.VERIFICATION_FAILED, Facts(verification_mean_mm=0.3, verification_max_mm=0.5),
         "redo_verification", "0.500 mm > 0.2 mm"),
        (S.ACCEPTED, Facts(), "done", "accepted"),
    ],
)
def test_next_action_code_and_sentence(state, facts, code, words):
    a = next_action(state, facts)
    assert a.code == code
    assert words in a.message
    assert a.message.endswith(".")


def test_workflow_imports_no_web_framework():
    code = ("import sys, backend.workflow; "
            "bad = [m for m in ('fastapi', 'starlette', 'pydantic') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    root = Path(__file__).resolve().parents[2]
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root,
                       env={**os.environ, "PYTHONPATH": str(root)})
    assert r.returncode == 0, r.stdout + r.stderr
