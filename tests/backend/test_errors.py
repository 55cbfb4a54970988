"""Every error the API answers: status, code and the one body shape. Never a 500 for a mistake."""

from __future__ import annotations

import io
import time
import zipfile

import numpy as np
import pytest

from calib_core.formats import write_npy
from calib_core.formats.images import encode_png

from .conftest import (
    API,
    make_client,
    new_session,
    solved_upload_session,
    touch_all,
    upload_station,
)


def assert_error(r, status: int, code: str) -> dict:
    assert r.status_code == status, r.text
    body = r.json()
    assert body["code"] == code, body
    assert isinstance(body["message"], str) and body["message"]
    assert "hint" in body
    return body


# ------------------------------------------------------------------ 401 / 403


def test_token_required_on_writes_and_transform(tmp_path):
    with make_client(tmp_path, token="s3cret", source="upload") as c:
        assert c.get(f"{API}/health").json()["auth_required"] is True
        assert c.get(f"{API}/sessions").status_code == 200  # reads stay open
        r = c.post(f"{API}/sessions", json={})
        assert_error(r, 401, "unauthorized")
        assert r.headers["www-authenticate"] == "Bearer"
        assert_error(c.post(f"{API}/sessions", json={}, headers={"Authorization": "Bearer no"}),
                     403, "bad_token")
        assert_error(c.post(f"{API}/sessions", json={}, headers={"Authorization": "Basic x"}),
                     403, "bad_token")
        assert_error(c.post(f"{API}/transform", json={"points": [], "tcp": [0, 0, 0]}),
                     401, "unauthorized")
        ok = c.post(f"{API}/sessions", json={"operator": "ada"},
                    headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 201
        sid = ok.json()["id"]
        assert_error(c.delete(f"{API}/sessions/{sid}"), 401, "unauthorized")
        assert_error(c.post(f"{API}/robot/tcp", json={"tcp": [1, 2, 3]}), 401, "unauthorized")


# ------------------------------------------------------------------ 404


def test_not_found(upload_client):
    c = upload_client
    assert_error(c.get(f"{API}/sessions/nope"), 404, "session_not_found")
    assert_error(c.put(f"{API}/sessions/nope/touches/A", json={"base": [1, 2, 3]}), 404,
                 "session_not_found")
    assert_error(c.get(f"{API}/sessions/nope/events"), 404, "session_not_found")
    assert_error(c.get(f"{API}/sessions/nope/bundle"), 404, "session_not_found")
    assert_error(c.get(f"{API}/calibrations/42"), 404, "calibration_not_found")
    assert_error(c.get(f"{API}/calibrations/active"), 404, "no_active_calibration")
    assert_error(c.post(f"{API}/transform", json={"points": [[0, 0, 1]], "tcp": [0, 0, 0]}),
                 404, "no_active_calibration")
    assert_error(c.post(f"{API}/transform", json={"points": [], "tcp": [0, 0, 0],
                                                  "calibration_id": 3}),
                 404, "calibration_not_found")
    assert_error(c.get(f"{API}/no/such/endpoint"), 404, "not_found")
    sid = new_session(c)["id"]
    assert_error(c.get(f"{API}/sessions/{sid}/stations/P0/image.png"), 404, "station_not_found")


def test_method_not_allowed_has_the_same_shape(upload_client):
    assert_error(upload_client.patch(f"{API}/health"), 405, "method_not_allowed")


# ------------------------------------------------------------------ 409


def test_invalid_transition_answers_current_state_and_what_to_do(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    body = assert_error(upload_station(c, sid, "P0", sim_files.stations["P0"]), 409,
                        "invalid_transition")
    assert body["state"] == "touching"
    assert body["next_action"]["code"] == "touch_corner"
    assert "touch the corners A–D first" in body["hint"]
    assert body["allowed_events"] == ["touch", "touches_done"]
    body = assert_error(c.post(f"{API}/sessions/{sid}/solve"), 409, "invalid_transition")
    assert body["revision"] == 1
    assert_error(c.post(f"{API}/sessions/{sid}/verify"), 409, "invalid_transition")
    assert_error(c.post(f"{API}/sessions/{sid}/accept"), 409, "invalid_transition")
    assert_error(c.put(f"{API}/sessions/{sid}/verification/touches/A", json={"base": [1, 2, 3]}),
                 409, "invalid_transition")
    # nothing was recorded by the refusals
    assert c.get(f"{API}/sessions/{sid}").json()["revision"] == 1


def test_accepted_session_is_closed(upload_client, sim_files):
    c = upload_client
    sid = solved_upload_session(c, sim_files)
    c.post(f"{API}/sessions/{sid}/verify")
    assert c.post(f"{API}/sessions/{sid}/accept", json={"name": "n1"}).status_code == 200
    body = assert_error(c.put(f"{API}/sessions/{sid}/touches/A",
                              json={"base": sim_files.touches["A"]}), 409, "invalid_transition")
    assert body["state"] == "accepted" and "new session" in body["hint"]
    # a second accepted calibration may not reuse the name
    sid2 = solved_upload_session(c, sim_files)
    c.post(f"{API}/sessions/{sid2}/verify")
    assert_error(c.post(f"{API}/sessions/{sid2}/accept", json={"name": "n1"}), 409, "name_taken")
    assert c.post(f"{API}/sessions/{sid2}/accept").status_code == 200
    cals = c.get(f"{API}/calibrations").json()
    assert [x["active"] for x in cals] == [True, False]  # newest first, one active per pair
    old = cals[1]["id"]
    assert c.post(f"{API}/calibrations/{old}/activate").json()["active"] is True
    assert c.get(f"{API}/calibrations/active").json()["id"] == old
    # with a calibration active, bad points are a 422 naming the point
    body = assert_error(c.post(f"{API}/transform", json={"points": [[0, 0, 1], [1, 2]],
                                                         "tcp": [0, 0, 0]}), 422, "invalid_input")
    assert body["field"] == "points[1]"
    assert_error(c.post(f"{API}/transform", json={"points": [[0, 0, 1]], "tcp": [0, 0]}), 422,
                 "invalid_input")


def test_accept_refused_after_failed_verification(upload_client, sim_files):
    c = upload_client
    sid = solved_upload_session(c, sim_files)
    j = c.post(f"{API}/sessions/{sid}/verify", json={"tolerance_mm": 0.001}).json()
    assert j["state"] == "verification_failed"
    assert j["next_action"]["code"] == "redo_verification"
    body = assert_error(c.post(f"{API}/sessions/{sid}/accept"), 409, "invalid_transition")
    assert "failed" in body["hint"]


def test_ambiguous_active_calibration(upload_client, sim_files):
    c = upload_client
    for robot in ("r1", "r2"):
        sid = new_session(c, board=sim_files.board, robot_id=robot)["id"]
        touch_all(c, sid, sim_files.touches)
        for name, f in sim_files.stations.items():
            upload_station(c, sid, name, f)
        c.post(f"{API}/sessions/{sid}/solve")
        touch_all(c, sid, sim_files.verification_touches, "verification")
        upload_station(c, sid, "V1", sim_files.verification_stations["V1"], phase="verification")
        c.post(f"{API}/sessions/{sid}/verify")
        assert c.post(f"{API}/sessions/{sid}/accept").status_code == 200
    body = assert_error(c.get(f"{API}/calibrations/active"), 409, "ambiguous_calibration")
    assert sorted(body["pairs"]) == [["r1", "default"], ["r2", "default"]]
    assert c.get(f"{API}/calibrations/active", params={"robot_id": "r2"}).status_code == 200
    r = c.post(f"{API}/transform", json={"points": [[0, 0, 400]], "robot_id": "r1"})
    assert_error(r, 409, "no_robot_tcp")  # no tcp given and none pushed


def test_capture_unavailable_and_sim_disabled_on_upload_source(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    touch_all(c, sid, sim_files.touches)
    assert_error(c.put(f"{API}/sessions/{sid}/stations/P0", json={"capture": True}), 409,
                 "capture_unavailable")
    assert_error(c.post(f"{API}/sim/jog", json={"tcp": [0, 0, 0]}), 409, "sim_disabled")
    assert_error(c.get(f"{API}/sim"), 409, "sim_disabled")
    assert_error(c.put(f"{API}/sessions/{sid}/touches/A", json={"from_robot": True}), 409,
                 "no_robot_tcp")


# ------------------------------------------------------------------ 412


def test_stale_revision(upload_client, sim_files):
    c = upload_client
    s = new_session(c, board=sim_files.board)
    sid, rev = s["id"], s["revision"]
    r = c.put(f"{API}/sessions/{sid}/touches/A", json={"base": sim_files.touches["A"]},
              headers={"If-Match": f'"{rev}"'})
    assert r.status_code == 200 and r.json()["revision"] == rev + 1
    assert r.headers["etag"] == f'"{rev + 1}"'
    # a second writer still holding the old revision is refused, nothing changes
    body = assert_error(c.put(f"{API}/sessions/{sid}/touches/A", json={"base": [0, 0, 0]},
                              headers={"If-Match": str(rev)}), 412, "stale_revision")
    assert body["revision"] == rev + 1 and body["if_match"] == rev
    assert c.get(f"{API}/sessions/{sid}").json()["touches"]["A"]["base"] == sim_files.touches["A"]
    assert_error(upload_station(c, sid, "P0", sim_files.stations["P0"],
                                headers={"If-Match": "1"}), 412, "stale_revision")
    assert_error(c.post(f"{API}/sessions/{sid}/solve", headers={"If-Match": "1"}), 412,
                 "stale_revision")
    assert_error(c.delete(f"{API}/sessions/{sid}", headers={"If-Match": "1"}), 412,
                 "stale_revision")
    assert_error(c.put(f"{API}/sessions/{sid}/touches/B", json={"base": [0, 0, 0]},
                       headers={"If-Match": "seven"}), 422, "invalid_if_match")
    # '*' and W/"n" are accepted forms
    assert c.put(f"{API}/sessions/{sid}/touches/B", json={"base": sim_files.touches["B"]},
                 headers={"If-Match": "*"}).status_code == 200
    assert c.put(f"{API}/sessions/{sid}/touches/C", json={"base": sim_files.touches["C"]},
                 headers={"If-Match": 'W/"3"'}).status_code == 200


# ------------------------------------------------------------------ 413


def test_too_large(tmp_path, sim_files):
    with make_client(tmp_path, source="upload", max_upload_bytes=200_000,
                     max_transform_points=10, max_bundle_bytes=1000) as c:
        sid = new_session(c, board=sim_files.board)["id"]
        touch_all(c, sid, sim_files.touches)
        body = assert_error(upload_station(c, sid, "P0", sim_files.stations["P0"]), 413,
                            "too_large")
        assert body["limit_bytes"] == 200_000
        r = c.post(f"{API}/transform", json={"points": [[0, 0, 1]] * 11, "tcp": [0, 0, 0]})
        assert_error(r, 413, "too_large")
        assert_error(c.post(f"{API}/bundles", content=b"x" * 2000,
                            headers={"content-type": "application/zip"}), 413, "too_large")

        # chunked upload without Content-Length is counted while streaming
        def chunks():
            for _ in range(50):
                yield b"y" * 10_000

        r = c.post(f"{API}/sessions", content=chunks(),
                   headers={"content-type": "application/json"})
        assert_error(r, 413, "too_large")


def test_zip_bomb_refused(tmp_path):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("session.json", b"{}")
        z.writestr("cal/big.npy", b"\0" * 50_000_000)
    with make_client(tmp_path, source="upload", max_bundle_uncompressed_bytes=10_000_000) as c:
        assert_error(c.post(f"{API}/bundles", content=buf.getvalue(),
                            headers={"content-type": "application/zip"}), 413, "too_large")
    with make_client(tmp_path / "b", source="upload") as c:  # the core's ratio check
        r = c.post(f"{API}/bundles", content=buf.getvalue(),
                   headers={"content-type": "application/zip"})
        assert r.status_code in (413, 422), r.text


def test_zip_path_escape_refused(upload_client):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("session.json", b"{}")
        z.writestr("../../evil.txt", b"x")
    r = upload_client.post(f"{API}/bundles", content=buf.getvalue(),
                           headers={"content-type": "application/zip"})
    assert_error(r, 422, "invalid_input")


# ------------------------------------------------------------------ 422


def test_bad_requests(upload_client):
    c = upload_client
    body = assert_error(c.post(f"{API}/sessions", json={"method": "magic"}), 422,
                        "invalid_request")
    assert body["errors"][0]["field"] == "method"
    assert_error(c.post(f"{API}/sessions", json={"unknown_field": 1}), 422, "invalid_request")
    assert_error(c.post(f"{API}/sessions", content=b"{not json",
                        headers={"content-type": "application/json"}), 422, "invalid_request")
    assert_error(c.post(f"{API}/sessions", json={"board": {"cols": 1}}), 422, "invalid_input")
    assert_error(c.post(f"{API}/sessions", json={"board": {"diameter_mm": 50}}), 422,
                 "invalid_input")
    assert_error(c.post(f"{API}/sessions", json={"tolerance_mm": -1}), 422, "invalid_input")
    sid = new_session(c)["id"]
    assert_error(c.put(f"{API}/sessions/{sid}/touches/E", json={"base": [1, 2, 3]}), 422,
                 "invalid_input")
    assert_error(c.put(f"{API}/sessions/{sid}/touches/A", json={"base": [1, 2]}), 422,
                 "invalid_input")
    assert_error(c.put(f"{API}/sessions/{sid}/touches/A", json={}), 422, "invalid_input")
    assert_error(c.put(f"{API}/sessions/{sid}/touches/A",
                       json={"base": [1, 2, 3], "from_robot": True}), 422, "invalid_input")
    assert_error(c.put(f"{API}/sessions/{sid}/touches/A", json={"base": ["x", 2, 3]}), 422,
                 "invalid_request")
    assert_error(c.post(f"{API}/robot/tcp", json={"tcp": [1, 2]}), 422, "invalid_input")
    assert_error(c.post(f"{API}/bundles", content=b"not a zip",
                        headers={"content-type": "application/zip"}), 422, "invalid_input")
    assert_error(c.post(f"{API}/bundles", content=b""), 422, "invalid_input")


def test_bad_station_uploads(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    touch_all(c, sid, sim_files.touches)
    tcp, png, npy = sim_files.stations["P0"]
    url = f"{API}/sessions/{sid}/stations/P0"
    assert_error(c.put(url, files={"image": ("a.png", png)}, data={"tcp": str(tcp)}), 422,
                 "invalid_input")
    assert_error(c.put(url, files={"image": ("a.png", b"garbage"), "cloud": ("c.npy", npy)},
                       data={"tcp": str(tcp)}), 422, "invalid_input")
    assert_error(c.put(url, files={"image": ("a.png", png), "cloud": ("c.npy", b"\x93NUMPY")},
                       data={"tcp": str(tcp)}), 422, "invalid_input")
    assert_error(c.put(url, files={"image": ("a.png", png), "cloud": ("c.npy", npy)},
                       data={"tcp": "[1, 2"}), 422, "invalid_input")
    assert_error(c.put(url, files={"image": ("a.png", png), "cloud": ("c.npy", npy)},
                       data={"tcp": "[1, 2, 3, 4]"}), 422, "invalid_input")
    assert_error(c.put(f"{API}/sessions/{sid}/stations/bad%20name",
                       files={"image": ("a.png", png), "cloud": ("c.npy", npy)},
                       data={"tcp": str(tcp)}), 422, "invalid_input")
    assert_error(c.put(url, content=b"x", headers={"content-type": "text/plain"}), 422,
                 "invalid_input")
    assert_error(c.put(url, json={"capture": False}), 422, "invalid_request")
    too_many = {f"f{i}": (f"{i}.png", png) for i in range(6)}
    assert_error(c.put(url, files=too_many), 422, "invalid_request")
    assert_error(c.put(url, content=b"--x\r\nbroken", headers={
        "content-type": "multipart/form-data; boundary=x"}), 422, "invalid_input")
    # mismatched sizes: image from another camera
    small = encode_png(np.zeros((100, 120), np.uint8))
    assert_error(c.put(url, files={"image": ("a.png", small), "cloud": ("c.npy", npy)},
                       data={"tcp": str(tcp)}), 422, "invalid_input")


def test_grid_not_found_returns_the_detections_reason(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    touch_all(c, sid, sim_files.touches)
    tcp, png, npy = sim_files.stations["P0"]
    blank = encode_png(np.full((544, 728), 200, np.uint8))
    body = assert_error(upload_station(c, sid, "P0", (tcp, blank, npy)), 422, "grid_not_found")
    assert body["station"] == "P0"
    assert body["detection"]["found"] is False
    assert body["detection"]["reason"] and body["detection"]["reason"] in body["message"]
    assert c.get(f"{API}/sessions/{sid}").json()["stations"] == []


def test_too_few_valid_points(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    touch_all(c, sid, sim_files.touches)
    tcp, png, _ = sim_files.stations["P0"]
    cloud = sim_files.session.stations[0].cloud.copy()
    cloud[::, 1::2] = np.nan  # every other column lost
    cloud[1::2, :] = np.nan
    body = assert_error(upload_station(c, sid, "P0", (tcp, png, write_npy(cloud))), 422,
                        "too_few_valid_points")
    assert body["valid_fraction"] < 0.5


def test_move_too_short_and_board_leaving_view(tmp_path):
    with make_client(tmp_path, analysis_timeout_s=2.0) as c:
        _move_checks(c)


def _move_checks(c):
    sid = new_session(c)["id"]
    for k in "ABCD":
        c.put(f"{API}/sessions/{sid}/touches/{k}", json={"from_robot": True})
    p0 = np.array(c.get(f"{API}/sim").json()["tcp"])
    c.put(f"{API}/sessions/{sid}/stations/P0", json={"capture": True})
    body = assert_error(c.put(f"{API}/sessions/{sid}/stations/PX",
                              json={"capture": True, "tcp": (p0 + [6, 0, 0]).tolist()}),
                        422, "move_too_short")
    assert body["move_mm"] == pytest.approx(6.0) and body["reference"] == "P0"
    body = assert_error(c.put(f"{API}/sessions/{sid}/stations/PX",
                              json={"capture": True, "tcp": (p0 + [150, 0, 0]).tolist()}),
                        422, "grid_not_found")
    assert "out of view" in body["hint"]
    # a board far out of view: the detector answers at once with its reason (it used to spin
    # until the analysis time limit stopped it)
    t0 = time.perf_counter()
    body = assert_error(c.put(f"{API}/sessions/{sid}/stations/PX",
                              json={"capture": True, "tcp": (p0 + [300, 0, 0]).tolist()}),
                        422, "grid_not_found")
    assert time.perf_counter() - t0 < 3.0
    assert "expected 44" in body["detection"]["reason"] and "in view" in body["hint"]
    assert c.put(f"{API}/sessions/{sid}/stations/PX",  # and the worker is back
                 json={"capture": True, "tcp": (p0 + [40, 0, 0]).tolist()}).status_code == 200
    body = assert_error(c.post(f"{API}/sim/jog", json={"tcp": [1e5, 0, 0]}), 422, "out_of_reach")
    assert body["message_code"] == "err_sim_out_of_reach"  # a catalog sentence, en + zh-CN
    assert body["message"].startswith("TCP [100000.0, 0.0, 0.0] is outside the simulated")
    assert [h["code"] for h in body["hint_items"]] == ["hint_sim_jog_within"]
    assert_error(c.post(f"{API}/sim/jog", json={"tcp": [1, 2, 3], "delta": [1, 0, 0]}), 422,
                 "invalid_input")


def test_analysis_over_its_time_limit_is_a_specific_422(tmp_path):
    # the safety net: a limit no analysis can meet. The worker is shared by the process and a
    # cold one gets a start-up grace period, so P0 may pass; then PX runs into the limit.
    with make_client(tmp_path, analysis_timeout_s=0.001) as c:
        sid = new_session(c)["id"]
        for k in "ABCD":
            c.put(f"{API}/sessions/{sid}/touches/{k}", json={"from_robot": True})
        p0 = np.array(c.get(f"{API}/sim").json()["tcp"])
        r = c.put(f"{API}/sessions/{sid}/stations/P0", json={"capture": True})
        name = "P0"
        if r.status_code == 200:
            name = "PX"
            r = c.put(f"{API}/sessions/{sid}/stations/PX",
                      json={"capture": True, "tcp": (p0 + [40, 0, 0]).tolist()})
        body = assert_error(r, 422, "analysis_timeout")
        assert body["station"] == name and body["timeout_s"] == 0.001
        assert "did not finish within the 0.001 s limit" in body["message"]
        assert "report it" in body["hint"]


def test_degenerate_solve_is_422_not_500(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    touch_all(c, sid, sim_files.touches)
    tcp0, png, npy = sim_files.stations["P0"]
    # PX and PY along the same direction: the rotation is undetermined
    upload_station(c, sid, "P0", sim_files.stations["P0"])
    upload_station(c, sid, "PX", sim_files.stations["PX"])
    px_tcp = sim_files.stations["PX"][0]
    far = (2 * np.array(px_tcp) - np.array(tcp0)).tolist()
    upload_station(c, sid, "PY", (far, sim_files.stations["PX"][1], sim_files.stations["PX"][2]))
    r = c.post(f"{API}/sessions/{sid}/solve")
    assert r.status_code == 422, r.text
    # PY's capture is PX's but its TCP is 40 mm further: the consistency check names it first
    assert r.json()["code"] == "inconsistent_data"
    assert r.json()["mistake"] == "station_tcp_stale" and "PY" in r.json()["message"]
    assert c.get(f"{API}/sessions/{sid}").json()["state"] == "ready_to_solve"


# ------------------------------------------------------------------ 500


def test_unexpected_error_is_a_logged_generic_500(tmp_path, caplog):
    with make_client(tmp_path, source="upload", raise_server_exceptions=False) as c:
        def boom(*a, **k):
            raise RuntimeError("secret internals")

        c.app.state.service.sessions.list_sessions = boom
        r = c.get(f"{API}/sessions")
        body = assert_error(r, 500, "internal_error")
        assert "secret" not in r.text and body["hint"]
    assert any("secret internals" in (rec.exc_text or "") or rec.exc_info
               for rec in caplog.records)


# ------------------------------------------------------------------ refused before the body


def test_station_upload_refusals_come_before_its_body_is_parsed(upload_client, sim_files,
                                                                monkeypatch):
    """No session, a bad name, a stale revision, the wrong state, no free slot: each is the
    same error as before, decided at the headers (the worker that parses bodies never runs)."""
    from backend import upload_parsing

    def parse(*a, **k):
        raise AssertionError("the body was parsed")

    c = upload_client
    f = sim_files.stations["P0"]
    monkeypatch.setattr(upload_parsing, "run", parse)
    body = assert_error(upload_station(c, "nope", "P0", f), 404, "session_not_found")
    assert body["message_code"] == "err_no_session" and body["session_id"] == "nope"
    sid = new_session(c, board=sim_files.board)["id"]
    assert_error(upload_station(c, sid, "P0", f), 409, "invalid_transition")
    assert_error(upload_station(c, sid, "P 0", f), 422, "invalid_input")
    assert_error(upload_station(c, sid, "P0", f, headers={"If-Match": "7"}), 412,
                 "stale_revision")
    assert_error(upload_station(c, sid, "V1", f, phase="verification"), 409,
                 "invalid_transition")
    touch_all(c, sid, sim_files.touches)
    slots = c.app.state.upload_slots
    slots.in_flight["uploads"] = slots.caps["uploads"]  # every slot taken
    try:
        r = upload_station(c, sid, "P0", f)
        body = assert_error(r, 503, "busy_uploads")
        assert r.headers["retry-after"] == "2" and body["limit"] == 2
        assert body["message_code"] == "err_busy_uploads" and "2 large uploads" in body["message"]
        # a permanent refusal wins over the busy one (no retry would help)
        assert_error(upload_station(c, "nope", "P0", f), 404, "session_not_found")
    finally:
        slots.in_flight["uploads"] = 0
    monkeypatch.undo()
    r = upload_station(c, sid, "P0", f)
    assert r.status_code == 200, r.text
    assert slots.in_flight == {"uploads": 0, "bundles": 0}
