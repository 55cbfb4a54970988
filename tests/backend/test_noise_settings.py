"""Noise settings of a session (SessionIn robot_repeatability_mm / touch_sigma_mm) reach the
solve as its prior; out-of-range values are a 422 with the field named."""

from __future__ import annotations

import numpy as np

from .conftest import API, new_session


def test_out_of_range_noise_setting_is_refused(client):
    for body in ({"touch_sigma_mm": 0}, {"robot_repeatability_mm": -0.01},
                 {"robot_repeatability_mm": 9.0}, {"touch_sigma_mm": "a lot"}):
        r = client.post(f"{API}/sessions", json=body)
        assert r.status_code == 422, (body, r.text)
        assert next(iter(body)) in r.text


def test_noise_settings_are_the_solver_prior(client):
    c = client
    sid = new_session(c, robot_repeatability_mm=0.004, touch_sigma_mm=0.05)["id"]
    for k in "ABCD":
        assert c.put(f"{API}/sessions/{sid}/touches/{k}", json={"from_robot": True}).is_success
    p0 = np.array(c.get(f"{API}/sim").json()["tcp"])
    for name, d in (("P0", [0, 0, 0]), ("PX", [40, 0, 0]), ("PY", [0, 40, 0])):
        r = c.put(f"{API}/sessions/{sid}/stations/{name}",
                  json={"capture": True, "tcp": list(map(float, p0 + d))})
        assert r.status_code == 200, r.text
    r = c.post(f"{API}/sessions/{sid}/solve", json={"method": "lsq"})
    assert r.status_code == 200, r.text
    noise = r.json()["result"]["noise"]
    assert noise["prior"] == {"robot_mm": 0.004, "touch_mm": 0.05, "camera_mm": None}
    assert set(noise["source"].values()) <= {"estimated", "prior"}
    assert all(noise[k] > 0 for k in ("camera_mm", "robot_mm", "touch_mm"))
