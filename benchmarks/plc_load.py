"""PLC-style load against a real ``gantrycal serve``: throughput, p50/p99, errors, memory.

Traffic for ``--seconds`` per phase, on keep-alive connections from one asyncio process:
- ``POST /robot/tcp`` at 50 Hz (the gateway), ``POST /transform`` (100 points) at 50 Hz from
  each of 2 PLC clients, ``GET /sessions/{id}`` at 5 Hz and ``GET /health`` at 1 Hz (status),
- 2 browsers following ``GET /events`` (server-sent events): events received.
Phase "calm" is that alone; phase "flood" adds a hostile client (its own process, as it
would be another machine): 4 connections uploading
5 MB station files and 20 MB bundles back to back (503 ``busy_uploads`` is the expected
refusal there, counted apart) and 300 slow-loris connections re-opened as they are closed.
Server memory (RSS, with its analysis worker) is sampled every second.

Usage: ``python benchmarks/plc_load.py [--seconds 60] [--phases calm,flood]``
Targets: 0 errors on the PLC routes, memory flat (≤ 30 MB growth over the calm phase), and
``/transform`` p99 < 20 ms in both phases.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._live import API, Server, multipart, request  # noqa: E402
from calib_core.formats import bundle_to_zip_bytes, write_npy  # noqa: E402
from calib_core.formats.images import encode_png  # noqa: E402
from calib_core.simulate import simulate_session  # noqa: E402


def pct(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))] if s else float("nan")


class Http:
    """One keep-alive HTTP/1.1 connection."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.reader = self.writer = None

    async def open(self):
        self.reader, self.writer = await asyncio.open_connection("127.0.0.1", self.port)
        self.writer.get_extra_info("socket").setsockopt(socket.IPPROTO_TCP,
                                                        socket.TCP_NODELAY, 1)
        return self

    async def call(self, method: str, path: str, body: bytes = b"",
                   ctype: str = "application/json") -> tuple[int, bytes]:
        head = (f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: {ctype}\r\n"
                f"Content-Length: {len(body)}\r\n\r\n").encode()
        self.writer.write(head + body)
        raw = await self.reader.readuntil(b"\r\n\r\n")
        status = int(raw[9:12])
        length = 0
        close = False
        for line in raw.split(b"\r\n"):
            low = line.lower()
            if low.startswith(b"content-length:"):
                length = int(line[15:])
            if low.startswith(b"connection:") and b"close" in low:
                close = True
        data = await self.reader.readexactly(length)
        if close:
            self.writer.close()
            await self.open()
        return status, data

    def close(self):
        if self.writer is not None:
            self.writer.close()


class Stats:
    def __init__(self) -> None:
        self.lat: dict[str, list[float]] = {}
        self.errors: dict[str, int] = {}
        self.refused: dict[str, int] = {}
        self.answers: dict[str, dict[str, int]] = {}  # hostile: "status code" -> count

    def answer(self, name, what):
        d = self.answers.setdefault(name, {})
        d[what] = d.get(what, 0) + 1

    def add(self, name, dt, ok=True, refused=False):
        self.lat.setdefault(name, []).append(dt)
        self.errors.setdefault(name, 0)
        if refused:
            self.refused[name] = self.refused.get(name, 0) + 1
        elif not ok:
            self.errors[name] += 1


async def periodic(port, stats, name, hz, stop, make):
    c = await Http(port).open()
    period = 1.0 / hz
    nxt = time.perf_counter()
    i = 0
    while time.perf_counter() < stop:
        method, path, body = make(i)
        t0 = time.perf_counter()
        try:
            status, _ = await c.call(method, path, body)
            stats.add(name, time.perf_counter() - t0, ok=status == 200)
        except (OSError, asyncio.IncompleteReadError):
            stats.add(name, time.perf_counter() - t0, ok=False)
            c = await Http(port).open()
        i += 1
        nxt += period
        await asyncio.sleep(max(0.0, nxt - time.perf_counter()))
    c.close()


async def sse_follower(port, counts, key, stop):
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(f"GET {API}/events HTTP/1.1\r\nHost: x\r\nAccept: text/event-stream\r\n\r\n"
                 .encode())
    await reader.readuntil(b"\r\n\r\n")
    counts[key] = 0
    while time.perf_counter() < stop:
        try:
            line = await asyncio.wait_for(reader.readline(), max(0.01, stop - time.perf_counter()))
        except TimeoutError:
            break
        if line.startswith(b"data:"):
            counts[key] += 1
    writer.close()


async def hostile_uploads(port, stats, stop, station_body, station_ctype, bundle):
    c = await Http(port).open()
    k = 0
    while time.perf_counter() < stop:
        k += 1
        if k % 4:
            path, body, ctype, name = (f"{API}/sessions/nosuch/stations/P0", station_body,
                                       station_ctype, "upload (hostile)")
        else:
            path, body, ctype, name = (f"{API}/bundles", bundle, "application/zip",
                                       "bundle (hostile)")
        t0 = time.perf_counter()
        try:
            status, data = await c.call("PUT" if "stations" in path else "POST", path, body,
                                        ctype)
            stats.add(name, time.perf_counter() - t0, ok=status < 500 or status == 503,
                      refused=status == 503)
            try:
                code = json.loads(data).get("code", "")
            except (ValueError, AttributeError):
                code = ""
            stats.answer(name, f"{status} {code}".strip())
        except (OSError, asyncio.IncompleteReadError):
            stats.answer(name, "connection reset before an answer")
            c.close()
            try:
                c = await Http(port).open()
            except OSError:
                await asyncio.sleep(0.05)
                c = await Http(port).open()
    c.close()


async def slow_loris(port, stop, n, held):
    async def one():
        while time.perf_counter() < stop:
            try:
                r, w = await asyncio.open_connection("127.0.0.1", port)
                w.write(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n")
                held[0] += 1
                while time.perf_counter() < stop:
                    w.write(b"X-a: b\r\n")
                    await asyncio.sleep(1.0)
                    if r.at_eof():
                        break
                    try:
                        await asyncio.wait_for(r.read(1), 0.001)
                        break
                    except TimeoutError:
                        pass
                w.close()
            except OSError:
                await asyncio.sleep(0.5)
    await asyncio.gather(*(one() for _ in range(n)))


def run_phase(server, sid, seconds, flood, files):
    stats = Stats()
    sse: dict = {}
    held = [0]
    rss: list[tuple[float, float]] = []
    tcp_body = json.dumps({"tcp": [300.0, 200.0, 100.0]}).encode()
    tf_body = json.dumps({"points": [[1.0 + i, 2.0, 450.0] for i in range(100)],
                          "tcp": [300.0, 200.0, 100.0]}).encode()

    async def sampler(stop):
        t0 = time.perf_counter()
        while time.perf_counter() < stop:
            rss.append((time.perf_counter() - t0, server.rss_mb()))
            await asyncio.sleep(1.0)

    async def main():
        stop = time.perf_counter() + seconds
        p = server.port
        tasks = [
            periodic(p, stats, "POST /robot/tcp 50 Hz", 50, stop,
                     lambda i: ("POST", f"{API}/robot/tcp", tcp_body)),
            periodic(p, stats, "POST /transform 100 pts, PLC 1 @ 50 Hz", 50, stop,
                     lambda i: ("POST", f"{API}/transform", tf_body)),
            periodic(p, stats, "POST /transform 100 pts, PLC 2 @ 50 Hz", 50, stop,
                     lambda i: ("POST", f"{API}/transform", tf_body)),
            periodic(p, stats, "GET /sessions/{id} 5 Hz", 5, stop,
                     lambda i: ("GET", f"{API}/sessions/{sid}", b"")),
            periodic(p, stats, "GET /health 1 Hz", 1, stop,
                     lambda i: ("GET", f"{API}/health", b"")),
            sse_follower(p, sse, "browser 1", stop), sse_follower(p, sse, "browser 2", stop),
            sampler(stop),
        ]
        await asyncio.gather(*tasks)

    hostile = None
    if flood:  # its own process (another machine, in a real cell): its CPU is not the PLC's
        ctx = multiprocessing.get_context("fork")
        out = ctx.Queue()
        hostile = ctx.Process(target=_hostile_process, args=(server.port, seconds, files, out))
        hostile.start()
    asyncio.run(main())
    if hostile is not None:
        h_stats, held[0] = out.get(timeout=120)
        hostile.join(30)
        for name, lat in h_stats.lat.items():
            stats.lat[name] = lat
            stats.errors[name] = h_stats.errors[name]
            stats.refused[name] = h_stats.refused.get(name, 0)
        stats.answers = h_stats.answers
    return stats, sse, rss, held[0]


def _hostile_process(port, seconds, files, out) -> None:
    """The hostile client: 4 connections flooding uploads and bundles, 300 slow-loris."""
    os.nice(10)  # on a real cell another machine: its own CPU should not be the server's
    stats, held = Stats(), [0]
    station_body, station_ctype, bundle = files

    async def main():
        stop = time.perf_counter() + seconds
        await asyncio.gather(*[hostile_uploads(port, stats, stop, station_body, station_ctype,
                                               bundle) for _ in range(4)],
                             slow_loris(port, stop, 300, held))

    asyncio.run(main())
    out.put((stats, held[0]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--phases", default="calm,flood")
    args = ap.parse_args(argv)
    session, _ = simulate_session(3)
    st = session.stations[0]
    station_body, station_ctype = multipart(
        {"tcp": json.dumps(st.tcp.tolist())},
        {"image": ("P0.png", encode_png(st.image)), "cloud": ("P0.npy", write_npy(st.cloud))})
    bundle = bundle_to_zip_bytes(session)
    ok = True
    with tempfile.TemporaryDirectory() as data_dir:
        with Server(data_dir, "--source", "upload") as server:
            conn = server.conn(120)
            status, data = request(conn, "POST", f"{API}/bundles", bundle,
                                   {"Content-Type": "application/zip"})
            assert status == 201, data[:300]
            sid = json.loads(data)["id"]
            assert request(conn, "POST", f"{API}/sessions/{sid}/accept",
                           {"accepted_by": "bench"})[0] == 200
            print(f"gantrycal PLC load — {os.cpu_count()} CPU(s), loopback, real uvicorn, "
                  f"{args.seconds:.0f} s per phase, one asyncio client process")
            summary = []
            for phase in args.phases.split(","):
                load0 = os.getloadavg()[0]
                stats, sse, rss, held = run_phase(server, sid, args.seconds, phase == "flood",
                                                  (station_body, station_ctype, bundle))
                load1 = os.getloadavg()[0]
                print(f"\nphase {phase}, load average (1 min) {load0:.1f} → {load1:.1f}" +
                      (f" (slow-loris connections opened: {held})" if phase == "flood" else ""))
                print(f"{'route':44} {'req':>6} {'req/s':>6} {'p50 ms':>7} {'p99 ms':>7} "
                      f"{'max ms':>7} {'errors':>6} {'503':>5}")
                for name, lat in stats.lat.items():
                    print(f"{name:44} {len(lat):6d} {len(lat) / args.seconds:6.1f} "
                          f"{pct(lat, 50) * 1e3:7.2f} {pct(lat, 99) * 1e3:7.2f} "
                          f"{max(lat) * 1e3:7.1f} {stats.errors[name]:6d} "
                          f"{stats.refused.get(name, 0):5d}")
                    if "hostile" not in name and stats.errors[name]:
                        ok = False
                    if name.startswith("POST /transform") and pct(lat, 99) * 1e3 >= 20:
                        ok = False
                for name, answers in stats.answers.items():
                    print(f"  {name} answers: " + ", ".join(
                        f"{k} ×{v}" for k, v in sorted(answers.items(), key=lambda kv: -kv[1])))
                tf = [stats.lat[n] for n in stats.lat if n.startswith("POST /transform")]
                summary.append((phase, f"{load0:.1f}–{load1:.1f}", *(
                    f"{pct(lat, 50) * 1e3:.1f} / {pct(lat, 99) * 1e3:.1f}" for lat in tf),
                    f"{sum(len(lat) for lat in tf) / len(tf) / args.seconds:.1f}"))
                print("SSE events received: " + ", ".join(f"{k} {v}" for k, v in sse.items()))
                mem = [m for _, m in rss]
                tail = mem[len(mem) // 5:]  # after the first fifth (warm-up)
                growth = tail[-1] - tail[0] if tail else float("nan")
                print(f"server RSS: start {mem[0]:.0f} MB, end {mem[-1]:.0f} MB, max "
                      f"{max(mem):.0f} MB; growth after warm-up {growth:+.1f} MB")
                if phase == "calm" and growth > 30:
                    ok = False
    print(f"\n{'phase':6} {'load avg':>10} {'/transform PLC 1 p50 / p99 ms':>30} "
          f"{'PLC 2 p50 / p99 ms':>20} {'req/s':>6}")
    for phase, load, *tf, rate in summary:
        print(f"{phase:6} {load:>10} {tf[0]:>30} {tf[-1]:>20} {rate:>6}")
    print("\nresult:", "PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
