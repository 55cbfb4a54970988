"""Header/body read timeouts and the concurrent-upload cap, against a real uvicorn process."""

from __future__ import annotations

import json
import socket
import time

import pytest

from benchmarks._live import API, Server, request

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with Server(tmp_path_factory.mktemp("live"), "--source", "upload", "--header-timeout",
                "1.5", "--max-concurrent-uploads", "1", "--body-idle-timeout", "2") as s:
        yield s


def _open(port: int) -> socket.socket:
    return socket.create_connection(("127.0.0.1", port), timeout=30)


def _read_all(s: socket.socket) -> bytes:
    out = b""
    try:
        while chunk := s.recv(65536):
            out += chunk
    except (TimeoutError, ConnectionResetError):
        pass
    return out


def test_slow_loris_connections_are_closed_and_health_answers(server):
    socks = [_open(server.port) for _ in range(200)]
    for s in socks:
        s.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n")  # head never finished
    t0 = time.monotonic()
    assert request(server.conn(5), "GET", f"{API}/health")[0] == 200  # served meanwhile
    answers = [_read_all(s) for s in socks]
    waited = time.monotonic() - t0
    assert all(a.startswith(b"HTTP/1.1 408") for a in answers), answers[:2]
    assert waited < 1.5 + 5, waited
    for s in socks:
        s.close()


def test_idle_connection_without_a_byte_is_closed(server):
    s = _open(server.port)
    t0 = time.monotonic()
    data = _read_all(s)
    assert data.startswith(b"HTTP/1.1 408") and time.monotonic() - t0 < 6
    s.close()


def test_slow_body_is_dropped_with_408(server):
    s = _open(server.port)
    s.sendall(b"POST /api/v1/sessions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json"
              b"\r\nContent-Length: 100\r\n\r\n{")  # then nothing: idle timeout 2 s
    t0 = time.monotonic()
    data = _read_all(s)
    assert b" 408 " in data.split(b"\r\n")[0], data[:200]
    assert b"body_timeout" in data and 1.5 < time.monotonic() - t0 < 10
    s.close()


def test_oversized_headers_are_431(server):
    s = _open(server.port)
    s.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n" +
              b"".join(b"X-%d: %s\r\n" % (i, b"a" * 1000) for i in range(80)) + b"\r\n")
    assert _read_all(s).startswith(b"HTTP/1.1 431")
    s.close()


def test_second_large_upload_is_503_while_one_is_in_flight(server):
    first = _open(server.port)
    first.sendall(b"PUT /api/v1/sessions/x/stations/P0 HTTP/1.1\r\nHost: x\r\n"
                  b"Content-Type: multipart/form-data; boundary=b\r\n"
                  b"Content-Length: 5000000\r\n\r\n--b\r\n")  # holds the one slot
    time.sleep(0.3)
    status, body = request(server.conn(10), "PUT", f"{API}/sessions/x/stations/P0",
                           b"x" * 2_000_000, {"Content-Type": "multipart/form-data; boundary=b"})
    assert status == 503 and json.loads(body)["code"] == "busy_uploads"
    # small requests are not counted
    assert request(server.conn(5), "POST", f"{API}/sessions", {"operator": "ada"})[0] == 201
    first.close()
    deadline = time.time() + 10  # the slot is freed once the server sees the disconnect
    while True:
        time.sleep(0.3)
        try:
            status, _ = request(server.conn(10), "PUT", f"{API}/sessions/x/stations/P0",
                                b"x" * 2_000_000,
                                {"Content-Type": "multipart/form-data; boundary=b"})
        except OSError:  # a 503 answered before the body was sent: the pipe broke
            status = 503
        if status != 503 or time.time() > deadline:
            break
    assert status != 503
