"""Session workflow: states, events, one (state, event) → state table and ``advance()``.

No web imports: the table is plain data so it can be read, tested exhaustively and drawn.

The method's steps (paper §2 and docs/architecture.md):
set up → touch corners A–D → capture P0, PX (moved along base X), PY (moved along base Y),
optional extra stations → solve → verification (board moved: touch A–D again, capture ≥1
station, normally 4) → verify → accept.

Events carry the completeness the caller observed (``TOUCHES_DONE`` = "a touch was recorded
and now all four corners are there"), so the next state is a pure function of (state, event).
Any step can be redone; a redo moves the session back to the first state that needs work and
the caller marks the dependents stale (see :data:`INVALIDATES`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from calib_core.board import CORNER_NAMES
from calib_core.messages import english, sentence
from calib_core.plan import DEFAULT_STEP_MM, PAPER_STATIONS
from calib_core.verify import DEFAULT_TOLERANCE_MM, VERIFICATION_STATIONS

CORNERS = CORNER_NAMES
REQUIRED_STATIONS = PAPER_STATIONS
#: stations whose TCP move from P0 is expected along one base axis (index into xyz)
STATION_AXIS = {"PX": 0, "PY": 1}
SUGGESTED_MOVE_MM = DEFAULT_STEP_MM
RECOMMENDED_VERIFICATION_STATIONS = len(VERIFICATION_STATIONS)


class State(StrEnum):
    TOUCHING = "touching"  # touching corners A–D
    CAPTURING = "capturing"  # touches done, capturing P0/PX/PY (+ extras)
    READY_TO_SOLVE = "ready_to_solve"  # calibration data complete, no fresh result
    SOLVED = "solved"  # fresh result, verification data not complete
    READY_TO_VERIFY = "ready_to_verify"  # verification touches A–D + ≥1 station
    VERIFIED = "verified"  # verification passed
    VERIFICATION_FAILED = "verification_failed"
    ACCEPTED = "accepted"  # terminal: the calibration is in the history


class Event(StrEnum):
    TOUCH = "touch"  # calibration touch recorded, corners still missing
    TOUCHES_DONE = "touches_done"  # calibration touch recorded, A–D all present
    STATION = "station"  # calibration station recorded, P0/PX/PY still missing
    STATIONS_DONE = "stations_done"  # calibration station recorded, P0/PX/PY present
    SOLVE = "solve"
    VERIFICATION_DATA = "verification_data"  # verification touch/station, still incomplete
    VERIFICATION_DATA_DONE = "verification_data_done"  # 4 touches + ≥1 station present
    VERIFY_PASS = "verify_pass"
    VERIFY_FAIL = "verify_fail"
    ACCEPT = "accept"


S, E = State, Event
_VERIFICATION_STATES = (S.SOLVED, S.READY_TO_VERIFY, S.VERIFIED, S.VERIFICATION_FAILED)
_AFTER_TOUCHES = (S.CAPTURING, S.READY_TO_SOLVE, *_VERIFICATION_STATES)

TRANSITIONS: dict[tuple[State, Event], State] = {
    (S.TOUCHING, E.TOUCH): S.TOUCHING,
    (S.TOUCHING, E.TOUCHES_DONE): S.CAPTURING,
    # re-touching a corner once all four exist: the calibration must be solved again
    (S.CAPTURING, E.TOUCHES_DONE): S.CAPTURING,
    **{(s, E.TOUCHES_DONE): S.READY_TO_SOLVE for s in (S.READY_TO_SOLVE, *_VERIFICATION_STATES)},
    (S.CAPTURING, E.STATION): S.CAPTURING,
    (S.CAPTURING, E.STATIONS_DONE): S.READY_TO_SOLVE,
    **{(s, E.STATIONS_DONE): S.READY_TO_SOLVE for s in (S.READY_TO_SOLVE, *_VERIFICATION_STATES)},
    (S.READY_TO_SOLVE, E.SOLVE): S.SOLVED,
    (S.SOLVED, E.SOLVE): S.SOLVED,
    # re-solving (another method or lift) keeps the verification data: verify again
    (S.READY_TO_VERIFY, E.SOLVE): S.READY_TO_VERIFY,
    (S.VERIFIED, E.SOLVE): S.READY_TO_VERIFY,
    (S.VERIFICATION_FAILED, E.SOLVE): S.READY_TO_VERIFY,
    (S.SOLVED, E.VERIFICATION_DATA): S.SOLVED,
    **{(s, E.VERIFICATION_DATA_DONE): S.READY_TO_VERIFY for s in _VERIFICATION_STATES},
    **{
        (s, ev): (S.VERIFIED if ev is E.VERIFY_PASS else S.VERIFICATION_FAILED)
        for s in (S.READY_TO_VERIFY, S.VERIFIED, S.VERIFICATION_FAILED)
        for ev in (E.VERIFY_PASS, E.VERIFY_FAIL)
    },
    (S.VERIFIED, E.ACCEPT): S.ACCEPTED,
}

#: what an event makes stale when it happens in a state where that thing already exists
INVALIDATES: dict[Event, tuple[str, ...]] = {
    E.TOUCHES_DONE: ("result", "verification_result", "verification_data"),
    E.STATIONS_DONE: ("result", "verification_result", "verification_data"),
    E.SOLVE: ("verification_result",),
    E.VERIFICATION_DATA: ("verification_result",),
    E.VERIFICATION_DATA_DONE: ("verification_result",),
}

INITIAL_STATE = S.TOUCHING


class InvalidTransition(Exception):
    """An event that the session's current state does not allow (answered as 409)."""

    code = "invalid_transition"

    def __init__(self, state: State, event: Event, hint: str = "") -> None:
        self.state = State(state)
        self.event = Event(event)
        self.allowed = allowed_events(self.state)
        self.hint_code = None if hint else _refusal_hint_code(self.state, self.event)
        self.hint = hint or english(self.hint_code)
        # "cannot {verb} while the session is {state}", both parts sentences of the catalog
        self.params = {"verb": sentence(f"verb_{_VERB_CODE[self.event]}"),
                       "state": sentence(f"state_is_{self.state.value}")}
        super().__init__(english("err_invalid_transition", self.params))

    def to_dict(self) -> dict:
        return {
            "code": self.code,
            "message": str(self),
            "hint": self.hint,
            "state": self.state.value,
            "event": self.event.value,
            "allowed_events": [e.value for e in self.allowed],
            "message_code": "err_invalid_transition",
            "params": self.params,
            **({"hint_items": [sentence(self.hint_code)]} if self.hint_code else {}),
        }


def advance(state: State, event: Event) -> State:
    """The state after ``event``; raises :class:`InvalidTransition` if it is not allowed."""
    state, event = State(state), Event(event)
    try:
        return TRANSITIONS[(state, event)]
    except KeyError:
        raise InvalidTransition(state, event) from None


def allowed_events(state: State) -> list[Event]:
    return [ev for (s, ev) in TRANSITIONS if s is State(state)]


def touch_event(corners_present: set[str] | frozenset[str]) -> Event:
    """The event for a calibration touch, given the corners present after recording it."""
    return E.TOUCHES_DONE if set(CORNERS) <= set(corners_present) else E.TOUCH


def station_event(names_present: set[str] | frozenset[str]) -> Event:
    return E.STATIONS_DONE if set(REQUIRED_STATIONS) <= set(names_present) else E.STATION


def verification_event(corners_present, station_count: int) -> Event:
    done = set(CORNERS) <= set(corners_present) and station_count >= 1
    return E.VERIFICATION_DATA_DONE if done else E.VERIFICATION_DATA


_VERB_CODE = {
    E.TOUCH: "touch", E.TOUCHES_DONE: "touch", E.STATION: "station", E.STATIONS_DONE: "station",
    E.SOLVE: "solve", E.VERIFICATION_DATA: "verification_data",
    E.VERIFICATION_DATA_DONE: "verification_data", E.VERIFY_PASS: "verify",
    E.VERIFY_FAIL: "verify", E.ACCEPT: "accept",
}


def _refusal_hint_code(state: State, event: Event) -> str:
    """The sentence code of the hint of a refused transition."""
    if state is S.ACCEPTED:
        return "refusal_closed"
    if event in (E.STATION, E.STATIONS_DONE) and state is S.TOUCHING:
        return "refusal_touch_first"
    if event is E.SOLVE:
        return "refusal_solve_needs_data"
    if event in (E.VERIFICATION_DATA, E.VERIFICATION_DATA_DONE):
        return "refusal_solve_first"
    if event in (E.VERIFY_PASS, E.VERIFY_FAIL):
        return "refusal_verify_needs_data"
    if event is E.ACCEPT:
        if state is S.VERIFICATION_FAILED:
            return "refusal_failed"
        return "refusal_verify_first"
    return "refusal_follow_next"


# --------------------------------------------------------------------------- next action


@dataclass(frozen=True)
class Facts:
    """What a session holds (fresh items only), enough to say what to do next."""

    corners: frozenset[str] = frozenset()
    stations: tuple[str, ...] = ()
    verification_corners: frozenset[str] = frozenset()
    verification_stations: int = 0
    verification_mean_mm: float | None = None
    verification_max_mm: float | None = None
    tolerance_mm: float = DEFAULT_TOLERANCE_MM
    verification_started: bool = False
    # --- what the step bar needs beyond the next action (see :func:`steps_view`)
    flagged_corners: frozenset[str] = frozenset()  # calibration touches the check flags
    flagged_verification_corners: frozenset[str] = frozenset()
    result: str = "none"  # "none" | "fresh" | "stale"
    verification_result: str = "none"  # "none" | "pass" | "fail" | "stale"
    verification_data_stale: bool = False  # a verification touch or station is stale
    plan_stations: tuple[str, ...] = ()  # the names of the session's station plan, in order
    camera_captures: bool = True  # the server's camera source captures by itself (not upload)
    mistake: bool = False  # the data disagree (a gross mistake is named, backend/fixes.py)


@dataclass(frozen=True)
class NextAction:
    """``code`` names the step; ``message_code`` (default ``code``) + ``params`` name the sentence
    of the catalog (calib_core/catalog/); ``message`` is its English text."""

    code: str
    params: dict = field(default_factory=dict)
    message_code: str | None = None

    @property
    def message(self) -> str:
        return english(self.message_code or self.code, self.params)

    def to_dict(self) -> dict:
        return {"code": self.code, "message": self.message,
                "message_code": self.message_code or self.code, "params": dict(self.params)}


def next_action(state: State, facts: Facts) -> NextAction:
    """A machine code and one plain sentence for the operator (its text: the catalog)."""
    state = State(state)
    missing_corners = [c for c in CORNERS if c not in facts.corners]
    if state is S.TOUCHING:
        c = missing_corners[0]
        return NextAction("touch_corner", {"corner": c, "missing": missing_corners},
                          "touch_corner" if len(missing_corners) > 1 else "touch_corner_last")
    if state is S.CAPTURING:
        if "P0" not in facts.stations:
            return NextAction("capture_station", {"station": "P0"}, "capture_p0")
        for name, axis in STATION_AXIS.items():
            if name not in facts.stations:
                return NextAction(
                    "capture_station",
                    {"station": name, "axis": "XYZ"[axis], "mm": f"{SUGGESTED_MOVE_MM:.0f}"},
                    "capture_axis",
                )
    if state is S.READY_TO_SOLVE:
        return NextAction("solve")
    if state is S.SOLVED:
        if not facts.verification_started:
            return NextAction("start_verification")
        missing_v = [c for c in CORNERS if c not in facts.verification_corners]
        if missing_v:
            return NextAction(
                "verification_touch", {"corner": missing_v[0], "missing": missing_v},
                "verification_touch" if len(missing_v) > 1 else "verification_touch_last",
            )
        return NextAction("verification_station", {"n": str(RECOMMENDED_VERIFICATION_STATIONS)})
    if state is S.READY_TO_VERIFY:
        n = facts.verification_stations
        if n < RECOMMENDED_VERIFICATION_STATIONS:
            return NextAction("verify", {"n": str(RECOMMENDED_VERIFICATION_STATIONS - n)},
                              "verify_more")
        return NextAction("verify")
    worst = facts.verification_max_mm if facts.verification_max_mm is not None else float("nan")
    mean = facts.verification_mean_mm if facts.verification_mean_mm is not None else float("nan")
    numbers = {"max": f"{worst:.3f}", "tol": f"{facts.tolerance_mm:g}", "mean": f"{mean:.3f}"}
    if state is S.VERIFIED:
        return NextAction("accept", numbers)
    if state is S.VERIFICATION_FAILED:
        return NextAction("redo_verification", numbers)
    return NextAction("done")


# --------------------------------------------------------------------------- the step bar

#: the wizard's steps, in order (frontend/app.js draws them; the server says their status)
STEPS = ("setup", "touch", "capture", "solve", "vtouch", "vcapture", "verify", "accept")
#: why a step has its status (the browser's "reason.<code>" texts)
STEP_REASONS = (
    "mistake", "plan_stations_left", "verification_stations_left", "corner_flagged",
    "needs_touches", "needs_stations", "result_stale", "needs_solve", "verification_data_stale",
    "needs_verification_touches", "verification_failed", "verification_stale",
    "needs_verification_data", "needs_passed_verification",
)
#: the step of each state's next action (SOLVED: see :func:`current_step`)
_STEP_OF_STATE = {
    S.TOUCHING: "touch", S.CAPTURING: "capture", S.READY_TO_SOLVE: "solve",
    S.READY_TO_VERIFY: "verify", S.VERIFIED: "accept", S.VERIFICATION_FAILED: "verify",
}


def plan_pending(state: State, facts: Facts) -> bool:
    """The session's plan still has stations to capture before the solve."""
    return (State(state) in (S.CAPTURING, S.READY_TO_SOLVE) and facts.result != "fresh"
            and any(n not in facts.stations for n in facts.plan_stations))


def verification_stations_left(state: State, facts: Facts) -> bool:
    """Verification walks the recommended stations first (a capturing camera source); the
    operator may still verify earlier."""
    return (State(state) is S.READY_TO_VERIFY and facts.verification_result == "none"
            and facts.camera_captures
            and facts.verification_stations < RECOMMENDED_VERIFICATION_STATIONS)


def current_step(state: State, facts: Facts) -> tuple[str, str | None]:
    """The one step the session is at and why (``reason``: None, ``mistake``,
    ``plan_stations_left`` or ``verification_stations_left``)."""
    state = State(state)
    if state is S.ACCEPTED:
        return "accept", None
    if facts.mistake:  # named from P0 on: the fix, or the move that tells which one, is next
        return ("capture" if facts.stations else "touch"), "mistake"
    if plan_pending(state, facts):
        return "capture", "plan_stations_left"
    if verification_stations_left(state, facts):
        return "vcapture", "verification_stations_left"
    if state is S.SOLVED:  # as next_action: touch A–D again, then capture
        touched = facts.verification_started and set(CORNERS) <= facts.verification_corners
        return ("vcapture" if touched else "vtouch"), None
    return _STEP_OF_STATE[state], None


def _other_step(step: str, state: State, facts: Facts) -> tuple[str, str | None]:
    """(status, reason) of a step that is not the current one."""
    allowed = set(allowed_events(state))
    touched = set(CORNERS) <= facts.corners
    solved = facts.result == "fresh"
    v_corners = len(set(CORNERS) & facts.verification_corners)
    vr = facts.verification_result
    if step == "setup":
        return "done", None
    if step == "touch":
        if facts.flagged_corners:
            return "warn", "corner_flagged"
        return ("done", None) if touched else ("todo", None)
    if step == "capture":
        if set(REQUIRED_STATIONS) <= set(facts.stations):
            return "done", None
        return ("todo", None) if allowed & {E.STATION, E.STATIONS_DONE} else (
            "blocked", "needs_touches")
    if step == "solve":
        if solved:
            return "done", None
        if facts.result == "stale":
            return "stale", "result_stale"
        if E.SOLVE in allowed:
            return "todo", None
        return "blocked", "needs_stations" if touched else "needs_touches"
    if step in ("vtouch", "vcapture"):
        if not solved:
            return (("stale", "verification_data_stale") if facts.verification_data_stale
                    else ("blocked", "needs_solve"))
        if step == "vtouch":
            if facts.flagged_verification_corners:
                return "warn", "corner_flagged"
            if v_corners == 4:
                return "done", None
            if facts.verification_data_stale and v_corners == 0:
                return "stale", "verification_data_stale"
            return "todo", None
        if facts.verification_stations > 0:
            return "done", None
        return ("todo", None) if v_corners == 4 else ("blocked", "needs_verification_touches")
    if step == "verify":
        if vr == "pass":
            return "done", None
        if vr == "fail":
            return "failed", "verification_failed"
        if vr == "stale":
            return "stale", "verification_stale"
        if state is S.READY_TO_VERIFY:
            return "todo", None
        return "blocked", "needs_verification_data"
    # accept
    if state is S.VERIFICATION_FAILED:
        return "blocked", "verification_failed"
    return "blocked", "needs_passed_verification"


def steps_view(state: State, facts: Facts) -> dict:
    """What the wizard draws in its step bar, decided here rather than mirrored in the browser:
    the events the state allows, the current step, and each step's status (``done``,
    ``current``, ``todo``, ``warn``, ``stale``, ``failed``, ``blocked``) with a reason code for
    all but done/todo. Exactly one step is ``current_step``; its status is ``current`` (or
    ``failed`` after a failed verification); an accepted session has every step done."""
    state = State(state)
    cur, cur_reason = current_step(state, facts)
    steps = []
    for step in STEPS:
        if state is S.ACCEPTED:
            status, reason = "done", None
        elif step == cur:
            failed = step == "verify" and state is S.VERIFICATION_FAILED
            status, reason = ("failed", "verification_failed") if failed else (
                "current", cur_reason)
        else:
            status, reason = _other_step(step, state, facts)
        steps.append({"step": step, "status": status, "reason": reason})
    return {"allowed_events": [e.value for e in allowed_events(state)],
            "current_step": cur, "steps": steps}
