"""PLC-style load against a real ``gantrycal serve``: throughput, p50/p99, errors, memory.

Traffic for ``--seconds`` per phase, on keep-alive connections from one asyncio process:
- ``POST /robot/tcp`` at 50 Hz (the gateway), ``POST /transform`` (100 points) at 50 Hz from
  each of 2 PLC clients, ``GET /sessions/{id}`` at 5 Hz and ``GET /health`` at 1 Hz (status),
- 2 browsers following ``GET /events`` (server-sent events): events received.
Phase "calm" is that alone; phase "flood" adds a hostile client (its own process, as it
would be another machine): 4 connections uploading
5 MB station files and 20 MB bundles back to back (503 ``busy_uploads`` is the expected
refusal there, counted apart) and 300 slow-loris connections re-opened as they are closed.
Server memory (RSS of the server process, and of its workers apart) is sampled every second.

Per phase it prints each route's p50/p99, the hostile client's answers by status and code,
the CPU seconds of the server and of its workers, and the ``/transform`` calls made while a
bundle import ran apart from the rest; at the end one table (phase, load average, p50/p99 of
both PLC clients, req/s, CPU). ``--realtime`` (root) runs the server and the PLC clients
SCHED_FIFO, so that other jobs on a shared machine do not show in their latency (it also
hides the competition with the server's own workers: not a real cell's conditions).

Usage: ``python benchmarks/plc_load.py [--seconds 60] [--phases calm,flood]
[--hostile stations,bundles] [--serve-arg=--upload-rate --serve-arg=0] [--realtime]``
Targets: 0 errors on the PLC routes, the server process's memory flat (≤ 30 MB growth after
the first fifth of each phase), and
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
        self.spans: dict[str, list[tuple[float, float, int]]] = {}  # (start, end, status)

    def answer(self, name, what):
        d = self.answers.setdefault(name, {})
        d[what] = d.get(what, 0) + 1

    def add(self, name, dt, ok=True, refused=False, status=0):
        self.lat.setdefault(name, []).append(dt)
        end = time.perf_counter()  # CLOCK_MONOTONIC: comparable between the two processes
        self.spans.setdefault(name, []).append((end - dt, end, status))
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


async def hostile_uploads(port, stats, stop, station_body, station_ctype, bundle, kinds):
    c = await Http(port).open()
    k = 0
    while time.perf_counter() < stop:
        k += 1
        if (k % 4 and "stations" in kinds) or "bundles" not in kinds:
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
                      refused=status == 503, status=status)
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


def run_phase(server, sid, seconds, flood, files, kinds=("stations", "bundles")):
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
            rss.append((time.perf_counter() - t0, *server.rss_parts_mb()))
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
        hostile = ctx.Process(target=_hostile_process,
                              args=(server.port, seconds, files, out, kinds))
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
        stats.spans.update(h_stats.spans)
    return stats, sse, rss, held[0]


def _hostile_process(port, seconds, files, out, kinds) -> None:
    """The hostile client: 4 connections flooding uploads and bundles, 300 slow-loris."""
    if os.sched_getscheduler(0) != os.SCHED_OTHER:  # --realtime: the hostile client is not
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    os.nice(10)  # on a real cell another machine: its own CPU should not be the server's
    stats, held = Stats(), [0]
    station_body, station_ctype, bundle = files

    async def main():
        stop = time.perf_counter() + seconds
        await asyncio.gather(*[hostile_uploads(port, stats, stop, station_body, station_ctype,
                                               bundle, kinds) for _ in range(4)],
                             slow_loris(port, stop, 300, held))

    asyncio.run(main())
    out.put((stats, held[0]))


def realtime(pid: int) -> None:
    """SCHED_FIFO for every thread of ``pid`` (0: this process); the threads and processes
    they start inherit it, except the upload workers and the hostile client, which drop it."""
    tids = [0] if pid == 0 else [int(t.name) for t in Path(f"/proc/{pid}/task").iterdir()]
    for tid in tids:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(10))


def cpu_seconds(pid: int) -> tuple[float, float]:
    """CPU time (user + system, s) of the server process and of its children (the workers)
    alive now; a child that ended is not counted."""
    tick = os.sysconf("SC_CLK_TCK")

    def one(p):
        try:
            f = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            return (int(f[11]) + int(f[12])) / tick
        except (OSError, IndexError, ValueError):
            return 0.0

    kids = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids.update(int(k) for k in (task / "children").read_text().split())
        except OSError:
            pass
    return one(pid), sum(one(k) for k in kids)


def _attribution(stats: Stats) -> None:
    """The PLC's /transform calls split by what the hostile client was doing meanwhile: a
    bundle being imported (answered 201), or not (the rest of the flood)."""
    imports = sorted((a, b) for a, b, st in stats.spans.get("bundle (hostile)", ()) if st == 201)
    if not imports:
        return
    during, other = [], []
    for name, spans in stats.spans.items():
        if not name.startswith("POST /transform"):
            continue
        for a, b, _ in spans:
            (during if any(a < y and b > x for x, y in imports) else other).append(b - a)
    busy = sum(y - x for x, y in imports)
    print(f"  /transform while a bundle import ran ({busy:.1f} s of the phase): "
          f"{len(during)} calls, p99 {pct(during, 99) * 1e3:.1f} ms; the rest: {len(other)} "
          f"calls, p99 {pct(other, 99) * 1e3:.1f} ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--phases", default="calm,flood")
    ap.add_argument("--hostile", default="stations,bundles",
                    help="what the flood sends: stations (to an unknown session), bundles")
    ap.add_argument("--serve-arg", action="append", default=[],
                    help="one more argument for gantrycal serve (repeatable)")
    ap.add_argument("--realtime", action="store_true",
                    help="run the server and the PLC clients SCHED_FIFO (root): on a shared "
                    "machine, the other jobs then take no time from them (the upload workers "
                    "and the hostile client stay ordinary processes)")
    args = ap.parse_args(argv)
    session, _ = simulate_session(3)
    st = session.stations[0]
    station_body, station_ctype = multipart(
        {"tcp": json.dumps(st.tcp.tolist())},
        {"image": ("P0.png", encode_png(st.image)), "cloud": ("P0.npy", write_npy(st.cloud))})
    bundle = bundle_to_zip_bytes(session)
    ok = True
    with tempfile.TemporaryDirectory() as data_dir:
        with Server(data_dir, "--source", "upload", *args.serve_arg) as server:
            conn = server.conn(120)
            status, data = request(conn, "POST", f"{API}/bundles", bundle,
                                   {"Content-Type": "application/zip"})
            assert status == 201, data[:300]
            sid = json.loads(data)["id"]
            assert request(conn, "POST", f"{API}/sessions/{sid}/accept",
                           {"accepted_by": "bench"})[0] == 200
            if args.realtime:
                realtime(server.proc.pid)
                realtime(0)
            print(f"gantrycal PLC load — {os.cpu_count()} CPU(s), loopback, real uvicorn, "
                  f"{args.seconds:.0f} s per phase, one asyncio client process"
                  + (", server and PLC clients SCHED_FIFO" if args.realtime else ""))
            summary = []
            for phase in args.phases.split(","):
                load0 = os.getloadavg()[0]
                cpu0 = cpu_seconds(server.proc.pid)
                stats, sse, rss, held = run_phase(server, sid, args.seconds, phase == "flood",
                                                  (station_body, station_ctype, bundle),
                                                  tuple(args.hostile.split(",")))
                load1 = os.getloadavg()[0]
                cpu1 = cpu_seconds(server.proc.pid)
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
                _attribution(stats)
                cpu = (cpu1[0] - cpu0[0], cpu1[1] - cpu0[1])
                tf = [stats.lat[n] for n in stats.lat if n.startswith("POST /transform")]
                summary.append((phase, f"{load0:.1f}–{load1:.1f}", *(
                    f"{pct(lat, 50) * 1e3:.1f} / {pct(lat, 99) * 1e3:.1f}" for lat in tf),
                    f"{sum(len(lat) for lat in tf) / len(tf) / args.seconds:.1f}",
                    f"{cpu[0]:.1f} / {cpu[1]:.1f}"))
                print(f"CPU used: server {cpu[0]:.1f} s, its workers {cpu[1]:.1f} s "
                      f"({cpu[0] / args.seconds * 100:.0f} % and "
                      f"{cpu[1] / args.seconds * 100:.0f} % of one core)")
                print("SSE events received: " + ", ".join(f"{k} {v}" for k, v in sse.items()))
                mem = [m for _, m, _ in rss]
                kids = [k for _, _, k in rss]
                tail = mem[len(mem) // 5:]  # after the first fifth (warm-up)
                growth = tail[-1] - tail[0] if tail else float("nan")
                print(f"server process RSS: start {mem[0]:.0f} MB, end {mem[-1]:.0f} MB, max "
                      f"{max(mem):.0f} MB; growth after warm-up {growth:+.1f} MB; its workers "
                      f"{min(kids):.0f}–{max(kids):.0f} MB (each capped, heaps vary by job)")
                if growth > 30:
                    ok = False
    print(f"\n{'phase':6} {'load avg':>10} {'/transform PLC 1 p50 / p99 ms':>30} "
          f"{'PLC 2 p50 / p99 ms':>20} {'req/s':>6} {'CPU s server / workers':>23}")
    for phase, load, *tf, rate, cpu in summary:
        print(f"{phase:6} {load:>10} {tf[0]:>30} {tf[-1]:>20} {rate:>6} {cpu:>23}")
    print("\nresult:", "PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
