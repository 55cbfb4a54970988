"""A user's mistake is never a 500: arbitrary JSON thrown at every write endpoint."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from .conftest import API, make_client

KEYS = ["base", "from_robot", "capture", "tcp", "file", "method", "lift", "tolerance_mm",
        "board", "cols", "rows", "spacing_mm", "diameter_mm", "polarity", "points", "robot_id",
        "camera_id", "calibration_id", "calibration_name", "name", "delta", "board2base",
        "operator"]

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=False, allow_infinity=False, width=64), st.text(max_size=8),
)
values = st.recursive(scalars, lambda kids: st.one_of(
    st.lists(kids, max_size=5),
    st.dictionaries(st.sampled_from(KEYS), kids, max_size=4)), max_leaves=12)
bodies = st.one_of(values, st.dictionaries(st.sampled_from(KEYS), values, max_size=5))

ENDPOINTS = [
    ("POST", "/sessions"), ("PUT", "/sessions/{sid}/touches/{x}"),
    ("PUT", "/sessions/{sid}/verification/touches/{x}"), ("PUT", "/sessions/{sid}/stations/{x}"),
    ("PUT", "/sessions/{sid}/verification/stations/{x}"), ("POST", "/sessions/{sid}/solve"),
    ("POST", "/sessions/{sid}/verify"), ("POST", "/sessions/{sid}/accept"),
    ("POST", "/robot/tcp"), ("POST", "/transform"), ("POST", "/sim/jog"), ("POST", "/sim/board"),
    ("POST", "/bundles"), ("DELETE", "/sessions/{x}"),
]


@settings(max_examples=120, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(endpoint=st.sampled_from(ENDPOINTS), body=bodies,
       x=st.one_of(st.sampled_from(["A", "D", "P0", "PX", "V1"]),
                   st.text(alphabet="abcAZ09_-.%", min_size=1, max_size=6)),
       if_match=st.one_of(st.none(), st.sampled_from(["1", "2", "x", "*", '"1"'])))
def test_no_500_for_any_json_body(tmp_path_factory, endpoint, body, x, if_match):
    c = _client(tmp_path_factory)
    sid = c.post(f"{API}/sessions", json={"operator": "ada"}).json()["id"]
    method, path = endpoint
    headers = {"If-Match": if_match} if if_match else {}
    r = c.request(method, API + path.format(sid=sid, x=x), json=body, headers=headers)
    assert r.status_code < 500, (endpoint, body, r.text)
    if r.status_code >= 400:
        assert {"code", "message", "hint"} <= set(r.json()), r.text


_CLIENT = {}


def _client(factory):
    # one app for all examples (a fresh one each would dominate the run time)
    if "c" not in _CLIENT:
        _CLIENT["c"] = make_client(factory.mktemp("fuzz"), raise_server_exceptions=False)
    return _CLIENT["c"]
