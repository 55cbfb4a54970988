"""Every API action in every session state: refused with 409 exactly where the table says so.

Each action is probed with a request that the state check lets through only to fail right after
it (an empty touch body, a capture on an upload-only server, a negative tolerance), so a probe
never changes the session and one session per state serves all actions.
"""

from __future__ import annotations

import pytest

from backend import workflow as wf
from backend.workflow import Event as E
from backend.workflow import State as S

from .conftest import API, new_session, touch_all, upload_station

# action → (events that stand for it, probe, status+code when the state allows it)
ACTIONS = {
    "touch": ({E.TOUCH, E.TOUCHES_DONE}, ("PUT", "touches/A", {}), (422, "invalid_input")),
    "station": ({E.STATION, E.STATIONS_DONE}, ("PUT", "stations/S9", {"capture": True}),
                (409, "capture_unavailable")),
    "verification_touch": ({E.VERIFICATION_DATA, E.VERIFICATION_DATA_DONE},
                           ("PUT", "verification/touches/A", {}), (422, "invalid_input")),
    "verification_station": ({E.VERIFICATION_DATA, E.VERIFICATION_DATA_DONE},
                             ("PUT", "verification/stations/V9", {"capture": True}),
                             (409, "capture_unavailable")),
    "verify": ({E.VERIFY_PASS, E.VERIFY_FAIL}, ("POST", "verify", {"tolerance_mm": -1}),
               (422, "invalid_input")),
    "solve": ({E.SOLVE}, ("POST", "solve", {}), (200, None)),
    "accept": ({E.ACCEPT}, ("POST", "accept", {}), (200, None)),
}
ORDER = ["touch", "station", "verification_touch", "verification_station", "verify", "solve",
         "accept"]


def reach(c, sim_files, state: S) -> str:
    sid = new_session(c, board=sim_files.board)["id"]
    steps = list(S)
    target = steps.index(state)

    def at(s):
        return steps.index(s) <= target

    if at(S.CAPTURING):
        touch_all(c, sid, sim_files.touches)
    if at(S.READY_TO_SOLVE):
        for name, f in sim_files.stations.items():
            assert upload_station(c, sid, name, f).status_code == 200
    if at(S.SOLVED):
        assert c.post(f"{API}/sessions/{sid}/solve").status_code == 200
    if at(S.READY_TO_VERIFY):
        touch_all(c, sid, sim_files.verification_touches, "verification")
        f = sim_files.verification_stations["V1"]
        assert upload_station(c, sid, "V1", f, phase="verification").status_code == 200
    if state is S.VERIFICATION_FAILED:
        c.post(f"{API}/sessions/{sid}/verify", json={"tolerance_mm": 1e-4})
    elif at(S.VERIFIED):
        c.post(f"{API}/sessions/{sid}/verify")
    if at(S.ACCEPTED):
        c.post(f"{API}/sessions/{sid}/accept")
    assert c.get(f"{API}/sessions/{sid}").json()["state"] == state.value
    return sid


@pytest.mark.parametrize("state", list(S), ids=[s.value for s in S])
def test_every_action_in_every_state(upload_client, sim_files, state):
    c = upload_client
    sid = reach(c, sim_files, state)
    rev = c.get(f"{API}/sessions/{sid}").json()["revision"]
    allowed_events = set(wf.allowed_events(state))
    for action in ORDER:
        events, (method, path, body), (ok_status, ok_code) = ACTIONS[action]
        allowed = bool(events & allowed_events)
        if allowed and ok_status == 200:
            continue  # solve/accept really act: checked below, after the probes
        r = c.request(method, f"{API}/sessions/{sid}/{path}", json=body)
        if allowed:
            assert (r.status_code, r.json()["code"]) == (ok_status, ok_code), (action, r.text)
        else:
            assert r.status_code == 409, (action, r.text)
            j = r.json()
            assert j["code"] == "invalid_transition" and j["state"] == state.value, j
            assert j["next_action"]["code"] and j["hint"]
    assert c.get(f"{API}/sessions/{sid}").json()["revision"] == rev  # probes changed nothing
    for action in ("solve", "accept"):
        events, (method, path, body), _ = ACTIONS[action]
        if events & allowed_events:
            r = c.request(method, f"{API}/sessions/{sid}/{path}", json=body)
            assert r.status_code == 200, (action, r.text)
            break
