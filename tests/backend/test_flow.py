"""The whole wizard flow through the API, on the simulated rig and from uploaded files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calib_core.formats import read_bundle

from .conftest import (
    API,
    make_client,
    new_session,
    rotation_error_deg,
    solved_upload_session,
    touch_all,
    upload_station,
)


def capture(c, sid, name, tcp, phase="calibration"):
    prefix = "" if phase == "calibration" else "verification/"
    r = c.put(f"{API}/sessions/{sid}/{prefix}stations/{name}",
              json={"capture": True, "tcp": list(map(float, tcp))})
    assert r.status_code == 200, r.text
    return r.json()


def test_whole_flow_on_the_sim_rig(client):
    c = client
    s = new_session(c, operator="ada", robot_id="gantry1", camera_id="cam1")
    sid = s["id"]
    assert s["state"] == "touching" and s["next_action"]["code"] == "touch_corner"
    for k in "ABCD":
        r = c.put(f"{API}/sessions/{sid}/touches/{k}", json={"from_robot": True})
        assert r.status_code == 200, r.text
        assert r.json()["touch"]["source"] == "sim"
        assert r.json()["warnings"] == []  # sim touches agree with the board geometry
    assert r.json()["state"] == "capturing"
    assert len(r.json()["touch_checks"]) == 4
    sim = c.get(f"{API}/sim").json()
    p0 = np.array(sim["tcp"])
    j = capture(c, sid, "P0", p0)
    assert j["station_result"]["circles_found"] == 44
    assert "+40 mm along X" in j["next_action"]["message"]
    capture(c, sid, "PX", p0 + [40, 0, 0])
    j = capture(c, sid, "PY", p0 + [0, 40, 0])
    assert j["state"] == "ready_to_solve" and j["next_action"]["code"] == "solve"
    j = c.post(f"{API}/sessions/{sid}/solve", json={"method": "lsq"}).json()
    assert j["state"] == "solved" and j["next_action"]["code"] == "start_verification"
    truth = c.get(f"{API}/sim/truth").json()
    cam2tool = np.array(j["result"]["cam2tool"])
    true = np.array(truth["cam2tool"])
    assert rotation_error_deg(cam2tool[:3, :3], true[:3, :3]) < 0.05
    assert np.linalg.norm(cam2tool[:3, 3] - true[:3, 3]) < 0.3

    # verification: the first verification touch moves the sim board
    board_before = truth["board2base"]
    for k in "ABCD":
        r = c.put(f"{API}/sessions/{sid}/verification/touches/{k}", json={"from_robot": True})
        assert r.status_code == 200, r.text
    assert c.get(f"{API}/sim").json()["board_moves"] == 1
    assert c.get(f"{API}/sim/truth").json()["board2base"] != board_before
    centred = np.array(c.get(f"{API}/sim").json()["suggested_tcp"])
    for i, d in enumerate([(-25, -15, 0), (25, -15, 0), (20, 15, 0), (-10, 10, 60)]):
        j = capture(c, sid, f"V{i + 1}", centred + d, phase="verification")
    assert j["state"] == "ready_to_verify"
    j = c.post(f"{API}/sessions/{sid}/verify").json()
    assert j["state"] == "verified", j["verification"]["result"]
    v = j["verification"]["result"]
    assert v["passed"] and v["max_mm"] < 0.2 and len(v["points"]) == 16
    j = c.post(f"{API}/sessions/{sid}/accept", json={"name": "cell-1"}).json()
    assert j["state"] == "accepted" and j["next_action"]["code"] == "done"

    active = c.get(f"{API}/calibrations/active",
                   params={"robot_id": "gantry1", "camera_id": "cam1"}).json()
    assert active["active"] and active["session_id"] == sid and active["accepted_by"] == "ada"
    assert active["verification"]["passed"] and active["method"] == "lsq"
    history = c.get(f"{API}/calibrations").json()
    assert [h["id"] for h in history] == [active["id"]]

    # /transform: the camera's view of the true corners → their true base positions
    cap_tcp = centred + [5, -5, 0]
    board2base = np.array(c.get(f"{API}/sim/truth").json()["board2base"])
    corners_base = np.array([c.get(f"{API}/sim/truth").json()["corners_base"][k]
                             for k in "ABCD"])
    cam2base = true.copy()
    cam2base[:3, 3] += cap_tcp  # axis matrix is identity by default (square gantry)
    pts_cam = (np.linalg.inv(cam2base) @ np.c_[corners_base, np.ones(4)].T).T[:, :3]
    r = c.post(f"{API}/transform", json={"points": pts_cam.tolist(), "tcp": cap_tcp.tolist(),
                                         "robot_id": "gantry1", "camera_id": "cam1"})
    assert r.status_code == 200, r.text
    got = np.array(r.json()["points_base"])
    assert np.abs(got - corners_base).max() < 0.3, got - corners_base
    assert board2base.shape == (4, 4)
    by_name = c.post(f"{API}/transform", json={"points": pts_cam.tolist(),
                                               "tcp": cap_tcp.tolist(),
                                               "calibration_name": "cell-1"}).json()
    assert np.allclose(by_name["points_base"], got)
    # the lean ASGI path and the FastAPI route agree: a string id is left to the route
    via_route = c.post(f"{API}/transform", json={"points": pts_cam.tolist(),
                                                 "tcp": cap_tcp.tolist(),
                                                 "calibration_id": str(active["id"])}).json()
    assert np.allclose(via_route["points_base"], got, rtol=0, atol=1e-9)
    assert {k: v for k, v in via_route.items() if k != "points_base"} == {
        k: v for k, v in by_name.items() if k != "points_base"}
    # a pinned calibration of another pair than the one named is refused, never applied
    for pin in ({"calibration_name": "cell-1"}, {"calibration_id": active["id"]}):
        r = c.post(f"{API}/transform", json={"points": pts_cam.tolist(), "tcp": cap_tcp.tolist(),
                                             "robot_id": "gantry2", "camera_id": "cam1", **pin})
        assert r.status_code == 422 and r.json()["code"] == "calibration_other_pair", r.text
        assert r.json()["robot_id"] == "gantry1" and "'gantry2'" in r.json()["message"]
    r = c.post(f"{API}/transform", json={"points": pts_cam.tolist(), "tcp": cap_tcp.tolist(),
                                         "robot_id": "gantry1", "calibration_name": "cell-1"})
    assert r.status_code == 200 and np.allclose(r.json()["points_base"], got)


def test_redo_marks_dependents_stale_and_says_so(upload_client, sim_files):
    c = upload_client
    sid = solved_upload_session(c, sim_files)
    j = c.post(f"{API}/sessions/{sid}/verify").json()
    assert j["state"] == "verified"
    # re-solving with another method keeps the verification data: verify again
    j = c.post(f"{API}/sessions/{sid}/solve", json={"method": "paper"}).json()
    assert j["state"] == "ready_to_verify"
    assert j["verification"]["result_stale"] is True
    assert [s["what"] for s in j["stale"]] == ["verification_result"]
    assert j["result_info"]["method"] == "paper"
    j = c.post(f"{API}/sessions/{sid}/verify").json()
    assert j["state"] in ("verified", "verification_failed") and j["stale"] == []

    # re-touching C after the solve: the result is stale, and so is the verification
    base_c = sim_files.touches["C"]
    r = c.put(f"{API}/sessions/{sid}/touches/C", json={"base": base_c})
    j = r.json()
    assert j["state"] == "ready_to_solve"
    assert j["result_stale"] is True and j["result"] is not None
    stale = {s["what"]: s["reason"] for s in j["stale"]}
    assert stale["result"] == "touch C was redone"
    assert "verification_data" in stale
    assert all(t["stale"] for t in j["verification"]["touches"].values())
    assert j["next_action"]["code"] == "solve"
    j = c.post(f"{API}/sessions/{sid}/solve").json()
    assert j["state"] == "solved" and j["result_stale"] is False
    assert j["next_action"]["code"] == "start_verification"
    # stale verification data does not count: verify is refused until it is redone
    r = c.post(f"{API}/sessions/{sid}/verify")
    assert r.status_code == 409 and r.json()["state"] == "solved"


def test_extra_station_and_immediate_warnings(client):
    c = client
    sid = new_session(c)["id"]
    for k in "ABCD":
        c.put(f"{API}/sessions/{sid}/touches/{k}", json={"from_robot": True})
    p0 = np.array(c.get(f"{API}/sim").json()["tcp"])
    capture(c, sid, "P0", p0)
    j = capture(c, sid, "PX", p0 + [40, 12, 0])  # 17° off the X axis
    assert any("away from base X" in w for w in j["warnings"])
    capture(c, sid, "PY", p0 + [0, 40, 0])
    j = capture(c, sid, "S3", p0 + [0, 0, 40])  # a Z move: extra data for lsq
    assert j["state"] == "ready_to_solve"
    j = c.post(f"{API}/sessions/{sid}/solve").json()
    assert set(j["result_info"]["stations"]) == {"P0", "PX", "PY", "S3"}


def test_touch_checked_against_board_geometry_from_two_corners(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    r = c.put(f"{API}/sessions/{sid}/touches/A", json={"base": sim_files.touches["A"]})
    assert r.json()["touch_checks"] == []
    bad_b = (np.array(sim_files.touches["B"]) + [0, 1.5, 0]).tolist()
    r = c.put(f"{API}/sessions/{sid}/touches/B", json={"base": bad_b})
    assert r.status_code == 200
    assert r.json()["warnings"] and "A–B distance" in r.json()["warnings"][0]
    for k in "CD":
        r = c.put(f"{API}/sessions/{sid}/touches/{k}", json={"base": sim_files.touches[k]})
    assert any("corner B" in w for w in r.json()["warnings"]), r.json()["warnings"]
    assert r.json()["touches"]["B"]["warnings"]
    r = c.put(f"{API}/sessions/{sid}/touches/B", json={"base": sim_files.touches["B"]})
    assert r.json()["warnings"] == [] and r.json()["touches"]["B"]["warnings"] == []


def test_bundle_exported_reimported_and_solved_to_the_same_result(tmp_path, sim_files):
    with make_client(tmp_path / "a", source="upload") as c:
        sid = solved_upload_session(c, sim_files)
        first = c.post(f"{API}/sessions/{sid}/verify").json()
        r = c.get(f"{API}/sessions/{sid}/bundle")
        assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
        data = r.content
    # the same format as calib_core's: it reads back identically
    session = read_bundle(data)
    assert [s.name for s in session.stations] == ["P0", "PX", "PY"]
    assert len(session.verification_stations) == 4
    assert np.array_equal(session.stations[0].cloud, sim_files.session.stations[0].cloud,
                          equal_nan=True)
    with make_client(tmp_path / "b", source="upload") as c2:
        r = c2.post(f"{API}/bundles", content=data,
                    headers={"content-type": "application/zip"})
        assert r.status_code == 201, r.text
        again = r.json()
    assert again["id"] != sid and again["state"] == first["state"]
    assert np.allclose(again["result"]["cam2tool"], first["result"]["cam2tool"], atol=1e-9)
    assert again["verification"]["result"]["max_mm"] == pytest.approx(
        first["verification"]["result"]["max_mm"], abs=1e-9)
    assert {t["source"] for t in again["touches"].values()} == {"bundle"}


def test_bundle_multipart_upload(tmp_path, sim_files):
    with make_client(tmp_path, source="upload") as c:
        sid = solved_upload_session(c, sim_files, verification=False)
        data = c.get(f"{API}/sessions/{sid}/bundle").content
        r = c.post(f"{API}/bundles", files={"bundle": ("s.zip", data, "application/zip")})
        assert r.status_code == 201, r.text
        assert r.json()["state"] == "solved"


def test_verification_without_moving_the_board_is_flagged(upload_client, sim_files):
    c = upload_client
    sid = solved_upload_session(c, sim_files, verification=False)
    r = c.put(f"{API}/sessions/{sid}/verification/touches/A",
              json={"base": sim_files.touches["A"]})  # same place as the calibration touch
    assert any("seems not to have moved" in w for w in r.json()["warnings"])
    r = c.put(f"{API}/sessions/{sid}/verification/touches/B",
              json={"base": sim_files.verification_touches["B"]})
    assert not any("seems not to have moved" in w for w in r.json()["warnings"])


def test_health_answers_head(upload_client):
    assert upload_client.head(f"{API}/health").status_code == 200


def test_sessions_listed_fetched_and_deleted(upload_client):
    c = upload_client
    a = new_session(c, operator="x")
    b = new_session(c)
    ids = [s["id"] for s in c.get(f"{API}/sessions").json()]
    assert set(ids) == {a["id"], b["id"]}
    r = c.get(f"{API}/sessions/{a['id']}")
    assert r.headers["etag"] == '"1"' and r.json()["setup"]["operator"] == "x"
    assert c.delete(f"{API}/sessions/{a['id']}").status_code == 200
    assert c.get(f"{API}/sessions/{a['id']}").status_code == 404


def test_station_image_served_as_png(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    touch_all(c, sid, sim_files.touches)
    j = upload_station(c, sid, "P0", sim_files.stations["P0"]).json()
    r = c.get(j["station_result"]["image_url"])
    assert r.status_code == 200 and r.content[:4] == b"\x89PNG"


def test_robot_tcp_push_feeds_touches_and_uploads(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board, robot_id="r1")["id"]
    # before the first push: a state (200, tcp null, the reason), not an error status
    r = c.get(f"{API}/robot/tcp", params={"robot_id": "r1"})
    assert r.status_code == 200, r.text
    assert r.json()["tcp"] is None and r.json()["reason"]["code"] == "no_robot_tcp"
    assert "r1" in r.json()["reason"]["message"]
    # ... and what would use it is still refused
    r = c.put(f"{API}/sessions/{sid}/touches/A", json={"from_robot": True})
    assert r.status_code == 409 and r.json()["code"] == "no_robot_tcp", r.text
    for k, base in sim_files.touches.items():
        assert c.post(f"{API}/robot/tcp", json={"tcp": base, "robot_id": "r1"}).status_code == 200
        r = c.put(f"{API}/sessions/{sid}/touches/{k}", json={"from_robot": True})
        assert r.status_code == 200 and r.json()["touch"]["source"] == "robot"
        assert r.json()["touch"]["base"] == base
    tcp, png, npy = sim_files.stations["P0"]
    c.post(f"{API}/robot/tcp", json={"tcp": tcp, "robot_id": "r1"})
    r = c.put(f"{API}/sessions/{sid}/stations/P0",
              files={"image": ("P0.png", png), "cloud": ("P0.npy", npy)})
    assert r.status_code == 200, r.text
    assert r.json()["station_result"]["tcp"] == tcp
    assert r.json()["station_result"]["tcp_source"] == "robot"
    assert c.get(f"{API}/robot/tcp", params={"robot_id": "r1"}).json()["tcp"] == tcp


def test_session_events_stream(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    with c.stream("GET", f"{API}/sessions/{sid}/events", params={"max_events": 0}) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        text = "".join(r.iter_text())
    assert "event: snapshot" in text
    data = json.loads(text.split("data: ", 1)[1].split("\n", 1)[0])
    assert data["session"]["id"] == sid and data["session"]["state"] == "touching"


def test_folder_source_takes_the_newest_pair(tmp_path, sim_files):
    import os
    import time

    folder = tmp_path / "drop"
    folder.mkdir()
    with make_client(tmp_path, source="folder", folder=folder) as c:
        sid = new_session(c, board=sim_files.board)["id"]
        touch_all(c, sid, sim_files.touches)
        r = c.put(f"{API}/sessions/{sid}/stations/P0", json={"capture": True})
        assert r.status_code == 409 and r.json()["code"] == "capture_not_ready"
        for i, name in enumerate(["P0", "PX"]):
            tcp, png, npy = sim_files.stations[name]
            (folder / f"cap{i}.png").write_bytes(png)
            (folder / f"cap{i}.npy").write_bytes(npy)
            (folder / f"cap{i}.json").write_text(json.dumps({"tcp": tcp}))
            old = time.time() - 10 + i
            for ext in ("png", "npy", "json"):
                os.utime(folder / f"cap{i}.{ext}", (old, old))
        r = c.put(f"{API}/sessions/{sid}/stations/P0", json={"capture": True, "file": "cap0"})
        assert r.status_code == 200, r.text
        assert r.json()["station_result"]["tcp_source"] == "folder"
        r = c.put(f"{API}/sessions/{sid}/stations/PX", json={"capture": True})  # newest: cap1
        assert r.status_code == 200, r.text
        assert r.json()["station_result"]["tcp"] == sim_files.stations["PX"][0]
        cam = c.get(f"{API}/camera").json()
        assert cam["source"] == "folder" and [p["stem"] for p in cam["pairs"]] == ["cap1", "cap0"]
        assert cam["pairs"][0]["cloud"] == "cap1.npy"
