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

from calib_core.verify import DEFAULT_TOLERANCE_MM

CORNERS = ("A", "B", "C", "D")
REQUIRED_STATIONS = ("P0", "PX", "PY")
#: stations whose TCP move from P0 is expected along one base axis (index into xyz)
STATION_AXIS = {"PX": 0, "PY": 1}
SUGGESTED_MOVE_MM = 40.0
RECOMMENDED_VERIFICATION_STATIONS = 4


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
        self.hint = hint or _refusal_hint(self.state, self.event)
        self.hint_code = None if hint else _refusal_hint_code(self.state, self.event)
        super().__init__(
            f"cannot {_EVENT_VERB[self.event]} while the session is {_STATE_TEXT[self.state]}"
        )

    def to_dict(self) -> dict:
        return {
            "code": self.code,
            "message": str(self),
            "hint": self.hint,
            "state": self.state.value,
            "event": self.event.value,
            "allowed_events": [e.value for e in self.allowed],
            # the sentence for translated UIs: "cannot {verb} while the session is {state}"
            "message_code": "err_invalid_transition",
            "params": {
                "verb": {"code": f"verb_{_VERB_CODE[self.event]}", "params": {},
                         "message": _EVENT_VERB[self.event]},
                "state": {"code": f"state_is_{self.state.value}", "params": {},
                          "message": _STATE_TEXT[self.state]},
            },
            **({"hint_items": [{"code": self.hint_code, "params": {}, "message": self.hint}]}
               if self.hint_code else {}),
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


_STATE_TEXT = {
    S.TOUCHING: "waiting for the corner touches A–D",
    S.CAPTURING: "capturing the calibration stations",
    S.READY_TO_SOLVE: "ready to solve",
    S.SOLVED: "solved and waiting for verification data",
    S.READY_TO_VERIFY: "ready to verify",
    S.VERIFIED: "verified",
    S.VERIFICATION_FAILED: "failed verification",
    S.ACCEPTED: "accepted (closed)",
}
_EVENT_VERB = {
    E.TOUCH: "record a calibration touch",
    E.TOUCHES_DONE: "record a calibration touch",
    E.STATION: "record a calibration station",
    E.STATIONS_DONE: "record a calibration station",
    E.SOLVE: "solve",
    E.VERIFICATION_DATA: "record verification data",
    E.VERIFICATION_DATA_DONE: "record verification data",
    E.VERIFY_PASS: "verify",
    E.VERIFY_FAIL: "verify",
    E.ACCEPT: "accept",
}


_VERB_CODE = {
    E.TOUCH: "touch", E.TOUCHES_DONE: "touch", E.STATION: "station", E.STATIONS_DONE: "station",
    E.SOLVE: "solve", E.VERIFICATION_DATA: "verification_data",
    E.VERIFICATION_DATA_DONE: "verification_data", E.VERIFY_PASS: "verify",
    E.VERIFY_FAIL: "verify", E.ACCEPT: "accept",
}


def _refusal_hint_code(state: State, event: Event) -> str:
    """The sentence code of :func:`_refusal_hint` (same branches)."""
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


_REFUSAL_HINTS = {
    "refusal_closed": "this session is closed; start a new session to calibrate again",
    "refusal_touch_first": "touch the corners A–D first, then capture the stations",
    "refusal_solve_needs_data": "record the touches A–D and the stations P0, PX and PY first",
    "refusal_solve_first": "solve first; verification data is taken after a successful solve",
    "refusal_verify_needs_data": (
        "verification needs a fresh solve, the touches A–D again and at least one station"
    ),
    "refusal_failed": (
        "the verification failed: redo the touches or stations it names, then verify"
    ),
    "refusal_verify_first": (
        "verify the calibration first; only a passed verification can be accepted"
    ),
    "refusal_follow_next": "follow next_action",
}


def _refusal_hint(state: State, event: Event) -> str:
    """The English hint of a refused transition (one table with its sentence code)."""
    return _REFUSAL_HINTS[_refusal_hint_code(state, event)]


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


@dataclass(frozen=True)
class NextAction:
    """``code`` names the step; ``message_code`` + ``params`` name the sentence for translation
    (``message`` is its English text; see calib_core/messages.py)."""

    code: str
    message: str
    params: dict = field(default_factory=dict)
    message_code: str | None = None

    def to_dict(self) -> dict:
        return {"code": self.code, "message": self.message,
                "message_code": self.message_code or self.code, "params": dict(self.params)}


def next_action(state: State, facts: Facts) -> NextAction:
    """A machine code and one plain sentence for the operator."""
    state = State(state)
    missing_corners = [c for c in CORNERS if c not in facts.corners]
    if state is S.TOUCHING:
        c = missing_corners[0]
        return NextAction(
            "touch_corner",
            f"Touch the centre of circle {c} with the TCP and record it"
            + (f" ({', '.join(missing_corners)} still missing)." if len(missing_corners) > 1
               else "."),
            {"corner": c, "missing": missing_corners},
            "touch_corner" if len(missing_corners) > 1 else "touch_corner_last",
        )
    if state is S.CAPTURING:
        if "P0" not in facts.stations:
            return NextAction(
                "capture_station",
                "Move the gantry so the whole board is in view and capture P0.",
                {"station": "P0"}, "capture_p0",
            )
        for name, axis in STATION_AXIS.items():
            if name not in facts.stations:
                return NextAction(
                    "capture_station",
                    f"Move the gantry +{SUGGESTED_MOVE_MM:.0f} mm along {'XYZ'[axis]} from P0 "
                    f"and capture {name}.",
                    {"station": name, "axis": "XYZ"[axis], "mm": f"{SUGGESTED_MOVE_MM:.0f}"},
                    "capture_axis",
                )
    if state is S.READY_TO_SOLVE:
        more = " (or capture extra stations first for a better result)"
        return NextAction("solve", "Solve the calibration" + more + ".")
    if state is S.SOLVED:
        if not facts.verification_started:
            return NextAction(
                "start_verification",
                "Move the board to a new pose in view, then touch corners A–D again.",
            )
        missing_v = [c for c in CORNERS if c not in facts.verification_corners]
        if missing_v:
            return NextAction(
                "verification_touch",
                f"Touch verification corner {missing_v[0]} with the TCP"
                + (f" ({', '.join(missing_v)} still missing)." if len(missing_v) > 1 else "."),
                {"corner": missing_v[0], "missing": missing_v},
                "verification_touch" if len(missing_v) > 1 else "verification_touch_last",
            )
        return NextAction(
            "verification_station",
            f"Capture a verification station ({RECOMMENDED_VERIFICATION_STATIONS} recommended, "
            "from different gantry positions, one of them at least 50 mm higher in Z: a sensor "
            "scale error is invisible at the calibration distance).",
            {"n": str(RECOMMENDED_VERIFICATION_STATIONS)},
        )
    if state is S.READY_TO_VERIFY:
        n = facts.verification_stations
        if n < RECOMMENDED_VERIFICATION_STATIONS:
            return NextAction(
                "verify",
                f"Verify now, or capture {RECOMMENDED_VERIFICATION_STATIONS - n} more "
                "verification station(s) first for a stronger check.",
                {"n": str(RECOMMENDED_VERIFICATION_STATIONS - n)}, "verify_more",
            )
        return NextAction("verify", "Verify the calibration against the verification touches.")
    worst = facts.verification_max_mm if facts.verification_max_mm is not None else float("nan")
    mean = facts.verification_mean_mm if facts.verification_mean_mm is not None else float("nan")
    if state is S.VERIFIED:
        return NextAction(
            "accept",
            f"Verification passed (worst point {worst:.3f} mm ≤ {facts.tolerance_mm:g} mm, "
            f"mean {mean:.3f} mm): accept the calibration to make it active.",
            {"max": f"{worst:.3f}", "tol": f"{facts.tolerance_mm:g}", "mean": f"{mean:.3f}"},
        )
    if state is S.VERIFICATION_FAILED:
        return NextAction(
            "redo_verification",
            f"Verification failed (worst point {worst:.3f} mm > {facts.tolerance_mm:g} mm, mean "
            f"{mean:.3f} mm): re-touch the verification corners carefully, or redo the "
            "calibration touches and stations.",
            {"max": f"{worst:.3f}", "tol": f"{facts.tolerance_mm:g}", "mean": f"{mean:.3f}"},
        )
    return NextAction("done", "This calibration is accepted and active; nothing left to do.")
