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


def _capturing_session(server, sim_files) -> str:
    """A session whose four corners are touched: it takes station uploads."""
    conn = server.conn(30)
    status, body = request(conn, "POST", f"{API}/sessions",
                           {"operator": "ada", "board": sim_files.board})
    assert status == 201, body
    sid = json.loads(body)["id"]
    for corner, base in sim_files.touches.items():
        status, body = request(conn, "PUT", f"{API}/sessions/{sid}/touches/{corner}",
                               {"base": base})
        assert status == 200, body
    return sid


def _head_only(port: int, path: str, length: int, extra: bytes = b"") -> tuple[bytes, float]:
    """Send only the head of a multipart upload of ``length`` bytes; the whole answer (up to
    the server's close) and how long it took."""
    s = _open(port)
    t0 = time.monotonic()
    s.sendall(b"PUT " + path.encode() + b" HTTP/1.1\r\nHost: x\r\n"
              b"Content-Type: multipart/form-data; boundary=b\r\n" + extra +
              b"Content-Length: " + str(length).encode() + b"\r\n\r\n")
    data = _read_all(s)  # to EOF: the server closes after its answer
    s.close()
    return data, time.monotonic() - t0


def _answer(data: bytes) -> tuple[int, dict, dict]:
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.decode().split("\r\n")
    headers = dict(line.lower().split(": ", 1) for line in lines[1:])
    return int(lines[0].split()[1]), headers, json.loads(body)


def test_refused_uploads_are_answered_before_their_body_is_sent(server, sim_files):
    """No session, wrong state, over the cap, stale revision: answered at the headers (the
    body never sent; the body idle timeout is 2 s, so a server waiting for it would answer
    408 late) and the connection closed."""
    new = json.loads(request(server.conn(10), "POST", f"{API}/sessions",
                             {"operator": "ada", "board": sim_files.board})[1])["id"]
    cases = [
        (f"{API}/sessions/nosuch/stations/P0", 50_000_000, b"", 404, "session_not_found"),
        (f"{API}/sessions/{new}/stations/P0", 50_000_000, b"", 409, "invalid_transition"),
        (f"{API}/sessions/{new}/verification/stations/V1", 50_000_000, b"", 409,
         "invalid_transition"),
        (f"{API}/sessions/{new}/stations/P0", 50_000_000, b"If-Match: 9\r\n", 412,
         "stale_revision"),
        (f"{API}/sessions/{new}/stations/P0", 500_000_000, b"", 413, "too_large"),
    ]
    for path, length, extra, status, code in cases:
        data, took = _head_only(server.port, path, length, extra)
        got, headers, body = _answer(data)
        assert (got, body["code"]) == (status, code), (path, data[:300])
        assert headers.get("connection") == "close" and took < 1.5, (path, headers, took)


def test_second_large_upload_is_503_while_one_is_in_flight(server, sim_files):
    sid = _capturing_session(server, sim_files)
    first = _open(server.port)
    first.sendall(f"PUT {API}/sessions/{sid}/stations/P0 HTTP/1.1\r\nHost: x\r\n".encode() +
                  b"Content-Type: multipart/form-data; boundary=b\r\n"
                  b"Content-Length: 5000000\r\n\r\n--b\r\n")  # holds the one slot
    time.sleep(0.3)
    data, took = _head_only(server.port, f"{API}/sessions/{sid}/stations/PX", 2_000_000)
    status, headers, body = _answer(data)
    assert status == 503 and body["code"] == "busy_uploads", data[:300]
    assert body["message_code"] == "err_busy_uploads" and body["limit"] == 1
    assert headers["retry-after"] == "2" and headers["connection"] == "close" and took < 1.5
    # an unknown session is a 404 even then (no retry would help)
    data, _ = _head_only(server.port, f"{API}/sessions/nosuch/stations/P0", 2_000_000)
    assert _answer(data)[0] == 404
    # small requests are not counted
    assert request(server.conn(5), "POST", f"{API}/sessions", {"operator": "ada"})[0] == 201
    first.close()
    deadline = time.time() + 10  # the slot is freed once the server sees the disconnect
    while True:
        time.sleep(0.3)
        try:
            status, _ = request(server.conn(10), "PUT", f"{API}/sessions/{sid}/stations/PX",
                                b"x" * 2_000_000,
                                {"Content-Type": "multipart/form-data; boundary=b"})
        except OSError:  # a 503 answered before the body was sent: the pipe broke
            status = 503
        if status != 503 or time.time() > deadline:
            break
    assert status not in (503, 429), status


def test_a_client_sending_its_whole_body_first_reads_the_refusal(server):
    """Like Python's http.client or a gateway that writes the body before reading: the server
    answered at the headers, then discards the 20 MB instead of resetting the connection
    (a lingering close), so the client reads the 404, not "connection reset"."""
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    t0 = time.monotonic()
    conn.request("PUT", f"{API}/sessions/nosuch/stations/P0", body=b"\0" * 20_000_000,
                 headers={"Content-Type": "multipart/form-data; boundary=b"})
    r = conn.getresponse()
    body = json.loads(r.read())
    conn.close()
    assert (r.status, body["code"]) == (404, "session_not_found"), body
    assert r.getheader("connection") == "close" and time.monotonic() - t0 < 10


def test_a_lingering_close_is_bounded_in_time(server):
    """A client that keeps sending after the refusal is cut off within linger_idle_s of its
    last byte at the latest or linger_s in all (here: the server's defaults, 2 s / 10 s)."""
    s = _open(server.port)
    s.sendall(f"PUT {API}/sessions/nosuch/stations/P0 HTTP/1.1\r\nHost: x\r\n".encode() +
              b"Content-Type: multipart/form-data; boundary=b\r\n"
              b"Content-Length: 900000000\r\n\r\n")
    t0 = time.monotonic()
    sent, cut = 0, False
    while time.monotonic() - t0 < 20:
        try:
            sent += s.send(b"\0" * 65536)
        except OSError:
            cut = True
            break
    s.close()
    assert cut and time.monotonic() - t0 < 13, (sent, time.monotonic() - t0)


def test_a_client_flooding_uploads_gets_429_at_the_headers(server):
    """Last in the module: it spends this client's upload tokens (10 at once, then 2 / s)."""
    answers = []
    for _ in range(14):
        data, took = _head_only(server.port, f"{API}/sessions/nosuch/stations/P0", 5_000_000)
        status, headers, body = _answer(data)
        answers.append(status)
        assert headers["connection"] == "close" and took < 1.5
    assert answers[0] == 404 and answers[-1] == 429, answers
    assert body["code"] == "upload_rate_limited" and int(headers["retry-after"]) >= 1
