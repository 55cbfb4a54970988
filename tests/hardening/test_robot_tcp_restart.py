"""A robot TCP read back after a restart is stale: shown with its age, refused for from_robot
touches and captures (and /transform without a tcp: the same check), until the gateway pushes
again."""

from __future__ import annotations

import time

from tests.backend.conftest import API, make_client, new_session


def test_restored_tcp_is_stale_until_pushed_again(tmp_path, sim_files):
    base = sim_files.touches["A"]
    with make_client(tmp_path, source="upload") as c:
        sid = new_session(c, board=sim_files.board, robot_id="r1")["id"]
        for k in "BCD":
            r = c.put(f"{API}/sessions/{sid}/touches/{k}", json={"base": sim_files.touches[k]})
            assert r.status_code == 200, r.text
        assert c.post(f"{API}/robot/tcp", json={"tcp": base, "robot_id": "r1"}).status_code == 200
        e = c.get(f"{API}/robot/tcp", params={"robot_id": "r1"}).json()
        assert e["stale"] is False and 0 <= e["age_s"] < 5
    time.sleep(1.1)
    with make_client(tmp_path, source="upload") as c:  # the same data folder: a restart
        e = c.get(f"{API}/robot/tcp", params={"robot_id": "r1"}).json()
        assert e["tcp"] == base and e["stale"] is True and e["age_s"] >= 1.0, e
        r = c.put(f"{API}/sessions/{sid}/touches/A", json={"from_robot": True})
        assert r.status_code == 409, r.text
        body = r.json()
        assert body["code"] == "robot_tcp_stale" and body["message_code"] == "err_robot_tcp_stale"
        assert body["params"]["robot_id"] == "r1" and float(body["params"]["s"]) >= 1
        assert "restarted" in body["message"] and "push the TCP again" in body["hint"]
        assert body["hint_items"][0]["code"] == "hint_robot_tcp_stale"
        assert "A" not in c.get(f"{API}/sessions/{sid}").json()["touches"]  # nothing recorded
        # the gateway pushes again: fresh, used
        assert c.post(f"{API}/robot/tcp", json={"tcp": base, "robot_id": "r1"}).status_code == 200
        assert c.get(f"{API}/robot/tcp", params={"robot_id": "r1"}).json()["stale"] is False
        r = c.put(f"{API}/sessions/{sid}/touches/A", json={"from_robot": True})
        assert r.status_code == 200 and r.json()["touch"]["base"] == base, r.text
    with make_client(tmp_path, source="upload") as c:  # again: a capture is refused too
        tcp, png, npy = sim_files.stations["P0"]
        r = c.put(f"{API}/sessions/{sid}/stations/P0",
                  files={"image": ("P0.png", png), "cloud": ("P0.npy", npy)})
        assert r.status_code == 409 and r.json()["code"] == "robot_tcp_stale", r.text
        assert c.get(f"{API}/sessions/{sid}").json()["stations"] == []
        assert c.post(f"{API}/robot/tcp", json={"tcp": tcp, "robot_id": "r1"}).status_code == 200
        r = c.put(f"{API}/sessions/{sid}/stations/P0",
                  files={"image": ("P0.png", png), "cloud": ("P0.npy", npy)})
        assert r.status_code == 200 and r.json()["station_result"]["tcp"] == tcp, r.text
