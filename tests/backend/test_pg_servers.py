"""Two real servers (uvicorn processes, cells A and B) on one PostgreSQL database: one registry.

Concurrent accepts of one session from both cells: one wins, the other is refused (409/412);
an accept on A reaches B's /transform within a second; kill -9 of either loses no write it
acknowledged.
"""

from __future__ import annotations

import http.client
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from calib_core.formats import bundle_to_zip_bytes
from calib_core.simulate import simulate_session

from .pg_cluster import free_port

ROOT = Path(__file__).resolve().parents[2]
API = "/api/v1"


class Server:
    def __init__(self, url: str, data_dir: Path, cell: str) -> None:
        self.url, self.data_dir, self.cell = url, data_dir, cell
        self.proc: subprocess.Popen | None = None
        self.port = 0

    def start(self) -> Server:
        self.port = free_port()
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        for k in ("GANTRYCAL_TOKEN", "GANTRYCAL_STORE"):
            env.pop(k, None)
        if getattr(self, "log", None):
            self.log.close()
        self.log = open(self.data_dir.parent / f"{self.cell}.log", "ab")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "cli", "serve", "--port", str(self.port),
             "--data-dir", str(self.data_dir), "--source", "upload", "--no-viewer",
             "--store", self.url, "--cell-id", self.cell, "--log-level", "warning"],
            cwd=ROOT, env=env, stdout=self.log, stderr=self.log)
        return self

    def wait_ready(self) -> Server:
        deadline = time.time() + 60
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"server {self.cell} exited: "
                                     f"{(self.data_dir.parent / f'{self.cell}.log').read_text()}")
            try:
                status, body = self.req("GET", "/health", timeout=2)
                if status == 200 and body["store"]["shared_cache"]:
                    return self
            except OSError:
                pass
            time.sleep(0.1)
        raise AssertionError(f"server {self.cell} did not start")

    def req(self, method: str, path: str, body=None, headers=None, timeout=60):
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=timeout)
        try:
            h = dict(headers or {})
            if body is not None and not isinstance(body, bytes):
                body = json.dumps(body).encode()
                h.setdefault("Content-Type", "application/json")
            conn.request(method, API + path, body=body, headers=h)
            r = conn.getresponse()
            data = r.read()
            return r.status, (json.loads(data) if data else None)
        finally:
            conn.close()

    def kill9(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.log.close()


@pytest.fixture(scope="module")
def plant_db(pg_cluster):
    name = pg_cluster.new_database()
    yield pg_cluster.url(name)
    pg_cluster.drop_database(name)


@pytest.fixture(scope="module")
def cells(plant_db, tmp_path_factory):
    """Cells A and B (one server each, own data dirs) on one database, for this module."""
    from cli.main import main

    tmp = tmp_path_factory.mktemp("cells")
    assert main(["db", "upgrade", "--store", plant_db]) == 0  # the one upgrade of the plant
    a = Server(plant_db, tmp / "a", "cell-A").start()
    b = Server(plant_db, tmp / "b", "cell-B").start()
    try:
        yield a.wait_ready(), b.wait_ready()
    finally:
        a.stop()
        b.stop()


@pytest.fixture(scope="module")
def bundle() -> bytes:
    return bundle_to_zip_bytes(simulate_session(3)[0])


def _import(server: Server, bundle: bytes) -> dict:
    status, body = server.req("POST", "/bundles", bundle, {"Content-Type": "application/zip"})
    assert status == 201, body
    return body


def _transform(server: Server) -> dict:
    status, body = server.req("POST", "/transform", {"points": [[10.0, 20.0, 400.0]],
                                                     "tcp": [300.0, 200.0, 100.0]})
    assert status == 200, body
    return body


def test_two_cells_one_registry(cells, bundle, plant_db, capsys):
    a, b = cells
    s1 = _import(a, bundle)
    assert s1["state"] == "verified"
    # the same session accepted from both cells at once, on the revision both read
    out = {}
    go = threading.Barrier(2)

    def accept(server):
        go.wait()
        out[server.cell] = server.req("POST", f"/sessions/{s1['id']}/accept",
                                      {"accepted_by": server.cell},
                                      {"If-Match": str(s1["revision"])})

    threads = [threading.Thread(target=accept, args=(s,)) for s in (a, b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    statuses = sorted(r[0] for r in out.values())
    assert statuses[0] == 200 and statuses[1] in (409, 412), out
    winner = next(c for c, r in out.items() if r[0] == 200)
    cal1 = out[winner][1]["calibration"]
    assert cal1["cell_id"] == winner
    status, cals = b.req("GET", "/calibrations")
    assert [c["id"] for c in cals] == [cal1["id"]]  # one calibration, not two
    # the session's captures stay on cell A: B says so instead of failing
    status, body = b.req("GET", f"/sessions/{s1['id']}/stations/P0/image.png")
    assert status == 409 and body["code"] == "capture_not_on_this_cell", body
    assert body["cell_id"] == "cell-B"
    status, sessions = b.req("GET", "/sessions")
    assert [x["cell_id"] for x in sessions] == ["cell-A"]
    ta, tb = _transform(a), _transform(b)
    assert ta["calibration_id"] == tb["calibration_id"] == cal1["id"]
    assert ta["points_base"] == tb["points_base"]

    # B has the first one cached; a newer accept on A reaches B's /transform within a second
    s2 = _import(a, bundle)
    status, body = a.req("POST", f"/sessions/{s2['id']}/accept", {"name": "second"})
    assert status == 200, body
    acked = time.monotonic()
    cal2 = body["calibration"]["id"]
    _answers_within_a_second(b, cal2, acked)
    # and a roll-back on B reaches A
    status, body = b.req("POST", f"/calibrations/{cal1['id']}/activate")
    assert status == 200, body
    acked = time.monotonic()
    _answers_within_a_second(a, cal1["id"], acked)

    from cli.main import main

    capsys.readouterr()
    assert main(["registry", "audit", "--store", plant_db]) == 0
    audit = capsys.readouterr().out.splitlines()
    assert "activated" in audit[0] and "on cell cell-B" in audit[0]
    assert "accepted" in audit[1] and "on cell cell-A" in audit[1]
    assert f"on cell {winner}" in audit[2]


def _answers_within_a_second(server: Server, cal_id: int, acked: float) -> None:
    """Every /transform sent a second or more after ``acked`` answers with ``cal_id`` (the
    time a request spends in a loaded machine's queues is not the registry's delay)."""
    while True:
        sent = time.monotonic()
        got = _transform(server)["calibration_id"]
        if got == cal_id:
            return
        assert sent - acked < 1.0, f"cell {server.cell} still answers with calibration {got}"
        time.sleep(0.02)


def _hammer(server: Server, acked: list, stop: threading.Event) -> None:
    """Create sessions and move one touch until the server dies; record what it acknowledged."""
    n = 0
    while not stop.is_set():
        try:
            status, body = server.req("POST", "/sessions", {"operator": f"w{n}"}, timeout=5)
            if status != 201:
                return
            acked.append((body["id"], None))
            base = [float(n), 1.0, 2.0]
            status, body = server.req("PUT", f"/sessions/{body['id']}/touches/A",
                                      {"base": base}, timeout=5)
            if status != 200:
                return
            acked.append((body["id"], base))
        except (OSError, http.client.HTTPException):
            return
        n += 1


def test_kill9_of_either_cell_loses_no_acknowledged_write(cells):
    for victim in (0, 1):
        _kill9_while_writing(cells[victim], cells[1 - victim])


def _kill9_while_writing(dead: Server, alive: Server) -> None:
    acked: list[tuple[str, list | None]] = []  # (session, None) or (session, touch A)
    stop = threading.Event()
    writers = [threading.Thread(target=_hammer, args=(dead, acked, stop)) for _ in range(3)]
    for t in writers:
        t.start()
    deadline = time.time() + 40  # a loaded machine is slow, the kill must come mid-stream
    while len(acked) < 20 and time.time() < deadline:
        time.sleep(0.01)
    dead.kill9()
    stop.set()
    for t in writers:
        t.join(10)
    assert len(acked) >= 20
    status, sessions = alive.req("GET", "/sessions")
    assert status == 200
    have = {s["id"] for s in sessions}
    lost = [sid for sid, _ in acked if sid not in have]
    assert lost == [], f"{len(lost)} acknowledged sessions lost"
    for sid, base in acked:
        if base is not None:
            status, rec = alive.req("GET", f"/sessions/{sid}")
            touch = rec["touches"]["A"]
            assert touch["base"] == base
    # the killed cell comes back on its data dir and sees the same registry
    dead.start().wait_ready()
    status, again = dead.req("GET", "/sessions")
    assert {s["id"] for s in again} >= have
