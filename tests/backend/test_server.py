"""A real uvicorn process: SIGKILL mid-flow loses nothing acknowledged; SSE; `gantrycal serve`."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from cli.main import main as gantrycal

ROOT = Path(__file__).resolve().parents[2]
API = "/api/v1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, data_dir: Path, *args: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        env.pop("GANTRYCAL_TOKEN", None)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "cli", "serve", "--port", str(self.port),
             "--data-dir", str(data_dir), "--source", "sim", "--no-viewer",
             "--log-level", "warning", *args],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )
        self.first_line = self.proc.stdout.readline()
        deadline = time.time() + 30
        while time.time() < deadline:
            try:
                if httpx.get(self.url + API + "/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        self.proc.kill()
        raise RuntimeError("server did not start: " + self.first_line + self.proc.stdout.read())

    def kill9(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdout.close()


@pytest.fixture
def server_factory(tmp_path):
    started: list[Server] = []

    def start(*args, data_dir=None):
        s = Server(data_dir or tmp_path / "data", *args)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


def test_sigkill_mid_flow_loses_nothing_acknowledged(server_factory, tmp_path):
    data = tmp_path / "data"
    srv = server_factory(data_dir=data)
    assert srv.first_line.startswith("gantrycal: serving on http://127.0.0.1:")
    c = httpx.Client(base_url=srv.url + API, timeout=30)
    sid = c.post("/sessions", json={"operator": "kill-test"}).json()["id"]
    touched = {}
    for k in "ABCD":
        r = c.put(f"/sessions/{sid}/touches/{k}", json={"from_robot": True})
        assert r.status_code == 200
        touched[k] = r.json()["touch"]["base"]
    p0 = np.array(c.get("/sim").json()["tcp"])
    r = c.put(f"/sessions/{sid}/stations/P0", json={"capture": True, "tcp": p0.tolist()})
    assert r.status_code == 200
    board_after_p0 = c.get("/sim/truth").json()["board2base"]

    # a writer hammers touch A (tiny offsets) while the server is killed under it
    acked: list[tuple[int, list[float]]] = []
    sent: list[list[float]] = []
    stop = threading.Event()

    def writer():
        wc = httpx.Client(base_url=srv.url + API, timeout=5)
        i = 0
        while not stop.is_set():
            base = (np.array(touched["A"]) + [1e-4 * i, 0, 0]).tolist()
            sent.append(base)
            try:
                r = wc.put(f"/sessions/{sid}/touches/A", json={"base": base})
            except httpx.HTTPError:
                return
            if r.status_code == 200:
                acked.append((r.json()["revision"], base))
            i += 1

    t = threading.Thread(target=writer)
    t.start()
    while len(acked) < 15:
        time.sleep(0.01)
    srv.kill9()
    stop.set()
    t.join(10)
    last_rev, last_base = acked[-1]

    srv2 = server_factory(data_dir=data)
    c2 = httpx.Client(base_url=srv2.url + API, timeout=30)
    s = c2.get(f"/sessions/{sid}").json()
    assert s["revision"] in (last_rev, last_rev + 1)  # + the one in flight, if it committed
    expected = last_base if s["revision"] == last_rev else sent[sent.index(last_base) + 1]
    assert s["touches"]["A"]["base"] == expected
    assert {k: s["touches"][k]["base"] for k in "BCD"} == {k: touched[k] for k in "BCD"}
    assert [st["name"] for st in s["stations"]] == ["P0"]
    assert c2.get(f"/sessions/{sid}/stations/P0/image.png").status_code == 200
    assert c2.get("/sim/truth").json()["board2base"] == board_after_p0  # sim state kept
    # and the flow goes on from there
    for name, d in (("PX", [40, 0, 0]), ("PY", [0, 40, 0])):
        r = c2.put(f"/sessions/{sid}/stations/{name}",
                   json={"capture": True, "tcp": (p0 + d).tolist()})
        assert r.status_code == 200, r.text
    r = c2.post(f"/sessions/{sid}/solve")
    assert r.status_code == 200 and r.json()["state"] == "solved"


def test_sse_over_real_http_sees_writes_of_another_client(server_factory):
    srv = server_factory()
    c = httpx.Client(base_url=srv.url + API, timeout=30)
    sid = c.post("/sessions", json={}).json()["id"]
    got: list[dict] = []
    ready = threading.Event()

    def listen():
        with httpx.stream("GET", f"{srv.url}{API}/sessions/{sid}/events",
                          params={"max_events": 2}, timeout=30) as r:
            for line in r.iter_lines():
                if line.startswith("data: "):
                    got.append(json.loads(line[6:]))
                    ready.set()

    t = threading.Thread(target=listen)
    t.start()
    assert ready.wait(10)  # the snapshot arrived: subscribed
    c.put(f"/sessions/{sid}/touches/A", json={"from_robot": True})  # "the PLC"
    c.put(f"/sessions/{sid}/touches/B", json={"from_robot": True})
    t.join(10)
    assert [e["type"] for e in got] == ["snapshot", "session", "session"]
    assert [e.get("revision") for e in got[1:]] == [2, 3]
    assert got[1]["what"] == "calibration_touch" and got[1]["corner"] == "A"
    assert got[2]["next_action"]["code"] == "touch_corner"


def test_global_events_and_folder_watch(server_factory, tmp_path):
    drop = tmp_path / "drop"
    drop.mkdir()
    srv = server_factory("--source", "folder", "--folder", str(drop))
    got: list[dict] = []
    ready = threading.Event()

    def listen():
        with httpx.stream("GET", f"{srv.url}{API}/events", params={"max_events": 2},
                          timeout=30) as r:
            ready.set()
            for line in r.iter_lines():
                if line.startswith("data: "):
                    got.append(json.loads(line[6:]))

    t = threading.Thread(target=listen)
    t.start()
    assert ready.wait(10)
    time.sleep(0.3)
    httpx.post(f"{srv.url}{API}/robot/tcp", json={"tcp": [1, 2, 3], "robot_id": "g"})
    (drop / "c1.png").write_bytes(b"png")  # the watcher only looks at names and times
    (drop / "c1.npy").write_bytes(b"npy")
    t.join(15)
    assert [e["type"] for e in got] == ["robot_tcp", "camera"]
    assert got[0]["tcp"] == [1.0, 2.0, 3.0] and got[1]["stem"] == "c1"


def test_token_on_a_real_server(server_factory):
    srv = server_factory("--token", "tok")
    assert "token required" in srv.first_line
    r = httpx.post(f"{srv.url}{API}/sessions", json={})
    assert r.status_code == 401 and r.json()["code"] == "unauthorized"
    r = httpx.post(f"{srv.url}{API}/sessions", json={},
                   headers={"Authorization": "Bearer tok"})
    assert r.status_code == 201


def test_serve_refuses_a_public_bind_without_token(capsys, monkeypatch):
    monkeypatch.delenv("GANTRYCAL_TOKEN", raising=False)
    assert gantrycal(["serve", "--host", "0.0.0.0"]) == 2
    assert "refusing to bind 0.0.0.0 without a token" in capsys.readouterr().err
    assert gantrycal(["serve", "--source", "folder"]) == 2


def test_serve_allows_a_public_bind_with_token_or_insecure(monkeypatch):
    calls = []
    import uvicorn

    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: calls.append(kw))
    monkeypatch.chdir(ROOT)
    for extra in (["--token", "t"], ["--insecure"]):
        assert gantrycal(["serve", "--host", "0.0.0.0", "--no-viewer", "--data-dir",
                         str(ROOT / "tests" / "artifacts" / "cli-data"), *extra]) == 0
    assert [c["host"] for c in calls] == ["0.0.0.0", "0.0.0.0"]
