"""A real ``gantrycal serve`` process on loopback for the soak scripts and live tests."""

from __future__ import annotations

import http.client
import json
import os
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
API = "/api/v1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def request(conn, method, path, body=None, headers=None):
    h = dict(headers or {})
    if isinstance(body, dict | list):
        body = json.dumps(body).encode()
        h.setdefault("Content-Type", "application/json")
    conn.request(method, path, body=body, headers=h)
    r = conn.getresponse()
    return r.status, r.read()


def multipart(fields: dict, files: dict) -> tuple[bytes, str]:
    """A multipart/form-data body and its Content-Type: text ``fields`` and ``files`` as
    ``{name: (file name, bytes)}``."""
    boundary = uuid.uuid4().hex
    parts = [f'--{boundary}\r\nContent-Disposition: form-data; name="{k}"\r\n\r\n{v}\r\n'
             .encode() for k, v in fields.items()]
    for k, (fname, data) in files.items():
        parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{k}"; '
                     f'filename="{fname}"\r\nContent-Type: application/octet-stream\r\n\r\n'
                     .encode() + data + b"\r\n")
    parts.append(f"--{boundary}--\r\n".encode())
    return b"".join(parts), f"multipart/form-data; boundary={boundary}"


class Server:
    """``gantrycal serve`` in a subprocess (its own process group); ``kill()`` is SIGKILL."""

    def __init__(self, data_dir, *args: str, port: int | None = None, log=None) -> None:
        self.data_dir = str(data_dir)
        self.args = list(args)
        self.port = port or free_port()
        self.log = log
        self.proc: subprocess.Popen | None = None

    def start(self, timeout_s: float = 60) -> Server:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        env.pop("GANTRYCAL_TOKEN", None)
        out = self.log if self.log is not None else subprocess.DEVNULL
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "cli", "serve", "--port", str(self.port),
             "--data-dir", self.data_dir, "--no-viewer", "--log-level", "warning",
             *self.args], cwd=ROOT, env=env, stdout=out, stderr=out, start_new_session=True)
        deadline = time.time() + timeout_s
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}")
            try:
                if request(self.conn(2), "GET", f"{API}/health")[0] == 200:
                    return self
            except OSError:
                time.sleep(0.05)
        self.kill()
        raise RuntimeError("server did not start")

    def conn(self, timeout: float = 60) -> http.client.HTTPConnection:
        return http.client.HTTPConnection("127.0.0.1", self.port, timeout=timeout)

    def rss_mb(self) -> float:
        """Resident memory of the server process and its children (the worker processes)."""
        return sum(self.rss_parts_mb())

    def rss_parts_mb(self) -> tuple[float, float]:
        """Resident memory (MB) of the server process alone, and of its worker processes
        together (each bounded by its address-space cap, their heaps vary with their last
        job)."""
        kid_pids = children(self.proc.pid)
        return _rss_kb(self.proc.pid) / 1024, sum(_rss_kb(p) for p in kid_pids) / 1024

    def kill(self) -> None:
        """SIGKILL the server and its process group (the analysis worker too)."""
        if self.proc is not None and self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, 9)
            except ProcessLookupError:
                pass
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()

    def __enter__(self) -> Server:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _rss_kb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def children(pid: int) -> list[int]:
    """The child processes of ``pid``, whichever of its threads started them (a worker pool
    spawns from a request thread: /proc lists it under that thread, not the main one)."""
    kids: list[int] = []
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return kids
    for tid in tids:
        try:
            kids += [int(p) for p in Path(f"/proc/{pid}/task/{tid}/children").read_text().split()]
        except OSError:
            continue
    return sorted(set(kids))
