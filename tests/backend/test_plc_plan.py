"""The PLC-driven plan: next_move, capture on arrival (settled within tolerance), on the sim."""

from __future__ import annotations

import time

import numpy as np
import pytest

from .conftest import API, make_client, new_session, rotation_error_deg

SETTLE_S = 0.05


@pytest.fixture
def plc_client(tmp_path):
    with make_client(tmp_path, plc_settle_s=SETTLE_S, analysis_timeout_s=None) as c:
        yield c


def touched_session(c, **body) -> str:
    sid = new_session(c, **body)["id"]
    for k in "ABCD":
        assert c.put(f"{API}/sessions/{sid}/touches/{k}", json={"from_robot": True}).status_code \
            == 200
    return sid


def wait_for(c, sid, pred, timeout_s=20.0) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        m = c.get(f"{API}/sessions/{sid}/next_move").json()
        if pred(m):
            return m
        time.sleep(0.02)
    raise AssertionError(f"timed out: last answer {m}")


def play_plc(c, sid) -> list[str]:
    """The PLC: ask, move (push the TCP), wait for the capture; until done."""
    done = []
    m = c.get(f"{API}/sessions/{sid}/next_move").json()
    while not m.get("done"):
        assert m["last_error"] is None, m["last_error"]
        assert c.post(f"{API}/robot/tcp", json={"tcp": m["tcp"]}).status_code == 200
        name = m["station"]
        m = wait_for(c, sid, lambda x, n=name: x.get("done") or x["station"] != n
                     or x["last_error"] is not None)
        done.append(name)
    return done


def test_recommended_plan_captured_by_pushed_tcps_then_solves(plc_client):
    c = plc_client
    sid = touched_session(c)
    m = c.get(f"{API}/sessions/{sid}/next_move").json()
    assert m["station"] == "P0" and m["index"] == 1 and m["total"] == 14
    assert m["plan"] == "recommended" and m["tolerance_mm"] == 0.5 and m["settle_s"] == SETTLE_S
    names = play_plc(c, sid)
    assert len(names) == 14 and names[:3] == ["P0", "PX", "PY"]
    s = c.get(f"{API}/sessions/{sid}").json()
    assert sorted(st["name"] for st in s["stations"]) == sorted(names)
    plan = c.get(f"{API}/sessions/{sid}/plan").json()
    by_name = {st["name"]: st["tcp"] for st in s["stations"]}
    for st in plan["stations"]:  # every station was captured where the plan put it (sim noise)
        assert np.linalg.norm(np.subtract(by_name[st["name"]], st["tcp"])) < 0.5
    r = c.post(f"{API}/sessions/{sid}/solve")
    assert r.status_code == 200, r.text
    truth = c.get(f"{API}/sim/truth").json()
    R = np.array(r.json()["result"]["cam2tool"])[:3, :3]
    assert rotation_error_deg(R, np.array(truth["cam2tool"])[:3, :3]) < 0.1
    assert c.get(f"{API}/sessions/{sid}/next_move").json()["done"] is True


def test_paper_plan_has_three_stations(plc_client):
    c = plc_client
    sid = touched_session(c, plan="paper")
    assert c.get(f"{API}/sessions/{sid}/next_move").json()["total"] == 3
    assert play_plc(c, sid) == ["P0", "PX", "PY"]


def test_not_settled_no_capture_and_outside_tolerance_ignored(plc_client):
    c = plc_client
    sid = touched_session(c)
    m = c.get(f"{API}/sessions/{sid}/next_move").json()
    off = (np.array(m["tcp"]) + [0.6, 0, 0]).tolist()  # 0.6 mm > 0.5 mm tolerance
    c.post(f"{API}/robot/tcp", json={"tcp": off})
    time.sleep(SETTLE_S * 4)
    assert c.get(f"{API}/sessions/{sid}/next_move").json()["status"] == "moving"
    assert c.get(f"{API}/sessions/{sid}").json()["stations"] == []
    # arrives, then leaves before the settle time: no capture
    slow = {"tcp": m["tcp"]}
    with make_slow(c, 1.0):
        c.post(f"{API}/robot/tcp", json=slow)
        assert c.get(f"{API}/sessions/{sid}/next_move").json()["status"] == "settling"
        c.post(f"{API}/robot/tcp", json={"tcp": off})
        time.sleep(1.2)
    assert c.get(f"{API}/sessions/{sid}").json()["stations"] == []


class make_slow:
    """Temporarily a longer settle time on the app's planner."""

    def __init__(self, c, s):
        self.plc, self.s = c.app.state.service.plc, s

    def __enter__(self):
        self.old, self.plc.settle_s = self.plc.settle_s, self.s

    def __exit__(self, *a):
        self.plc.settle_s = self.old


def test_failed_capture_is_reported_and_retried(plc_client, monkeypatch):
    c = plc_client
    sid = touched_session(c)
    m = c.get(f"{API}/sessions/{sid}/next_move").json()
    cam = c.app.state.service.camera
    real = cam.capture

    def looking_away(tcp=None, file=None):  # the camera sees no board this once
        monkeypatch.setattr(cam, "capture", real)
        cap = real(tcp, file)
        cap.image[:] = 255
        return cap

    monkeypatch.setattr(cam, "capture", looking_away)
    c.post(f"{API}/robot/tcp", json={"tcp": m["tcp"]})
    m2 = wait_for(c, sid, lambda x: x["last_error"] is not None)
    assert m2["station"] == "P0" and m2["last_error"]["code"] == "grid_not_found"
    assert m2["status"] == "moving"
    c.post(f"{API}/robot/tcp", json={"tcp": m["tcp"]})  # pushed again: retried
    m3 = wait_for(c, sid, lambda x: x["station"] == "PX")
    assert m3["last_error"] is None


def test_capture_refused_by_a_store_that_went_away_says_so(plc_client, monkeypatch):
    """The database gone during the settle: last_error is REST's 503 store_unavailable with
    the reason (was a generic capture_failed), and a push once it is back captures."""
    from backend.store import StoreUnavailable

    c = plc_client
    sid = touched_session(c)
    m = c.get(f"{API}/sessions/{sid}/next_move").json()
    sessions = c.app.state.service.sessions
    real = sessions.put_station_capture

    def down(*a, **k):
        monkeypatch.setattr(sessions, "put_station_capture", real)
        raise StoreUnavailable("connection refused", where="postgresql://db/gantrycal")

    monkeypatch.setattr(sessions, "put_station_capture", down)
    c.post(f"{API}/robot/tcp", json={"tcp": m["tcp"]})
    err = wait_for(c, sid, lambda x: x["last_error"] is not None)["last_error"]
    assert (err["code"], err["reason"], err["station"]) == (
        "store_unavailable", "connection refused", "P0")
    c.post(f"{API}/robot/tcp", json={"tcp": m["tcp"]})
    assert wait_for(c, sid, lambda x: x["station"] == "PX")["last_error"] is None


def test_next_move_refusals(plc_client, tmp_path):
    c = plc_client
    sid = new_session(c)["id"]
    r = c.get(f"{API}/sessions/{sid}/next_move")
    assert r.status_code == 409 and r.json()["code"] == "plan_touch_first"
    assert c.get(f"{API}/sessions/nope/next_move").status_code == 404
    r = c.post(f"{API}/sessions", json={"plan": "best"})
    assert r.status_code == 422


def test_upload_source_p0_is_manual(tmp_path):
    with make_client(tmp_path, source="upload") as c:
        sid = new_session(c)["id"]
        for k, b in {"A": [0, 0, 0], "B": [36, 0, 0], "C": [36, 120, 0],
                     "D": [0, 120, 0]}.items():
            c.put(f"{API}/sessions/{sid}/touches/{k}", json={"base": b})
        m = c.get(f"{API}/sessions/{sid}/next_move").json()
        assert m["station"] == "P0" and m["tcp"] is None and m["auto_capture"] is False
        assert m["status"] == "operator"


def test_failed_capture_image_is_served_and_sim_reset(plc_client):
    c = plc_client
    sid = touched_session(c)
    c.post(f"{API}/sim/jog", json={"delta": [500.0, 0, 0]})  # the board out of view
    r = c.put(f"{API}/sessions/{sid}/stations/P0", json={"capture": True})
    assert r.status_code == 422 and r.json()["code"] == "grid_not_found"
    url = r.json()["image_url"]
    img = c.get(url)
    assert img.status_code == 200 and img.content[:4] == b"\x89PNG"
    st = c.post(f"{API}/sim/reset").json()
    assert st["board_moves"] == 0 and st["tcp"] == st["p0_tcp"]
    r = c.put(f"{API}/sessions/{sid}/stations/P0", json={"capture": True})
    assert r.status_code == 200
    assert r.json()["station_result"]["holes"] == []
    assert c.get(url).status_code == 404  # a good capture drops the refused image


def test_new_session_on_sim_puts_the_board_back(plc_client):
    c = plc_client
    start = c.get(f"{API}/sim/truth").json()["board2base"]
    c.post(f"{API}/sim/board")
    assert c.get(f"{API}/sim/truth").json()["board2base"] != start
    new_session(c)
    assert c.get(f"{API}/sim/truth").json()["board2base"] == start


def test_solve_verdict_and_touch_threshold_in_the_view(plc_client):
    c = plc_client
    sid = touched_session(c, plan="paper")
    play_plc(c, sid)
    s = c.post(f"{API}/sessions/{sid}/solve").json()
    v = s["solve_verdict"]
    assert s["touch_tolerance_mm"] == 0.2
    assert 300 < v["working_distance_mm"] < 700 and v["verdict"] in ("pass", "warn")
    assert 0 < v["expected_error_mm"] < 1.0


def test_looking_without_arming_never_captures(plc_client):
    c = plc_client
    sid = touched_session(c)
    m = c.get(f"{API}/sessions/{sid}/next_move?arm=false").json()
    assert m["station"] == "P0" and m["status"] == "not_armed"
    c.post(f"{API}/robot/tcp", json={"tcp": m["tcp"]})
    time.sleep(SETTLE_S * 6)
    assert c.get(f"{API}/sessions/{sid}").json()["stations"] == []
