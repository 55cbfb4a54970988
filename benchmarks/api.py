"""API benchmark against a real uvicorn on loopback; prints a table.

- ``/transform``: 16 concurrent clients (one keep-alive connection each) for a fixed time,
  1 and 100 points per call → throughput, p50/p99 latency, errors. Target p99 ≤ 10 ms, 0 errors.
- Station upload: a 728×544 image (PNG) + organized cloud (.npy, 4.75 MB) as multipart → the
  detection summary. Target ≤ 300 ms.

- With ``--store``: the same against the PostgreSQL store, plus the time from an activation by
  another database client (as ``gantrycal registry activate``) until ``/transform`` answers
  with it (the server's cache dropped by NOTIFY, then one database read).

Usage: ``python benchmarks/api.py [--seconds 5] [--clients 16] [--uploads 10]
[--store sqlite|pg-temp|postgresql://…]`` (``pg-temp``: a throw-away cluster of Debian's
postgresql, as the tests start it). The server and the clients share this machine's cores: the
figures include that contention.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._live import API, free_port, multipart, request  # noqa: E402
from calib_core.formats import bundle_to_zip_bytes, write_npy  # noqa: E402
from calib_core.formats.images import encode_png  # noqa: E402
from calib_core.simulate import simulate_session  # noqa: E402


def _server_stack() -> str:
    """What uvicorn's "auto" picks in this environment (the server runs in the same one)."""
    import importlib.util

    http = "httptools" if importlib.util.find_spec("httptools") else "h11"
    loop = "uvloop" if importlib.util.find_spec("uvloop") else "asyncio"
    return f"{http} + {loop}"


def start_server(data_dir: str, store: str | None = None):
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("GANTRYCAL_TOKEN", None)
    env.pop("GANTRYCAL_STORE", None)
    extra = ["--store", store] if store else []
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "serve", "--port", str(port), "--data-dir",
         data_dir, "--source", "upload", "--no-viewer", "--log-level", "warning", *extra],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 30
    while time.time() < deadline:
        try:
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
            if request(c, "GET", f"{API}/health")[0] == 200:
                return proc, port
        except OSError:
            time.sleep(0.1)
    proc.kill()
    raise SystemExit("server did not start")


def pct(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))]


def bench_transform(port, clients, seconds, n_points):
    """``clients`` keep-alive connections driven by one asyncio loop (a light client: 16
    Python threads would measure the client's GIL more than the server)."""
    import asyncio

    body = json.dumps({"points": [[1.0 + i, 2.0, 450.0] for i in range(n_points)],
                       "tcp": [300.0, 200.0, 100.0]}).encode()
    req = (f"POST {API}/transform HTTP/1.1\r\nHost: 127.0.0.1\r\n"
           f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
           ).encode() + body
    lat: list[float] = []
    errors = [0]

    async def one(stop_at):
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        sock = writer.get_extra_info("socket")
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        while time.perf_counter() < stop_at:
            t0 = time.perf_counter()
            writer.write(req)
            head = await reader.readuntil(b"\r\n\r\n")
            length = 0
            for line in head.split(b"\r\n"):
                if line[:15].lower() == b"content-length:":
                    length = int(line[15:])
            data = await reader.readexactly(length)
            lat.append(time.perf_counter() - t0)
            if not head.startswith(b"HTTP/1.1 200") or b"points_base" not in data:
                errors[0] += 1
        writer.close()

    async def run():
        stop_at = time.perf_counter() + seconds
        t0 = time.perf_counter()
        await asyncio.gather(*(one(stop_at) for _ in range(clients)))
        return time.perf_counter() - t0

    wall = asyncio.run(run())
    return {
        "requests": len(lat), "rps": len(lat) / wall,
        "p50_ms": pct(lat, 50) * 1e3, "p99_ms": pct(lat, 99) * 1e3,
        "max_ms": max(lat) * 1e3, "errors": errors[0],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--uploads", type=int, default=10)
    ap.add_argument("--store", default="sqlite",
                    help="sqlite (default), pg-temp (a throw-away local cluster) or a "
                    "postgresql:// URL (its schema is upgraded first)")
    args = ap.parse_args(argv)
    cluster, store = None, None
    if args.store == "pg-temp":
        from tests.backend.pg_cluster import Cluster

        cluster = Cluster().start()
        store = cluster.url(cluster.new_database())
    elif args.store != "sqlite":
        store = args.store
    if store:
        from cli.main import main as cli_main

        if cli_main(["db", "upgrade", "--store", store]) != 0:
            raise SystemExit("could not upgrade the database schema")
    try:
        return run(args, store)
    finally:
        if cluster is not None:
            cluster.stop()


def run(args, store: str | None) -> int:
    session, _ = simulate_session(3)
    flips = []
    with tempfile.TemporaryDirectory() as data_dir:
        proc, port = start_server(data_dir, store)
        try:
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
            # an accepted calibration: the simulated session through POST /bundles
            status, data = request(conn, "POST", f"{API}/bundles", bundle_to_zip_bytes(session),
                                   {"Content-Type": "application/zip"})
            assert status == 201, data[:300]
            sid = json.loads(data)["id"]
            status, data = request(conn, "POST", f"{API}/sessions/{sid}/accept",
                                   {"accepted_by": "bench"})
            assert status == 200, data[:300]

            rows = []
            for n in (1, 100):
                r = bench_transform(port, args.clients, args.seconds, n)
                rows.append((f"/transform, {n} point(s)/call, {args.clients} clients", r))

            if store:
                # the first /transform after each activation: cache dropped, one DB read
                conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
                status, data = request(conn, "POST", f"{API}/bundles",
                                       bundle_to_zip_bytes(session),
                                       {"Content-Type": "application/zip"})
                sid_b = json.loads(data)["id"]
                status, data = request(conn, "POST", f"{API}/sessions/{sid_b}/accept",
                                       {"accepted_by": "bench"})
                ids = [json.loads(data)["calibration"]["id"]]
                status, data = request(conn, "GET", f"{API}/calibrations")
                ids.append(next(c["id"] for c in json.loads(data) if c["id"] != ids[0]))
                body_t = {"points": [[1.0, 2.0, 450.0]], "tcp": [300.0, 200.0, 100.0]}
                from backend.store import open_store

                # activated from here, as `gantrycal registry activate` does at a desk: the
                # server learns of it only through NOTIFY
                desk = open_store(store, data_dir=data_dir + "/desk", cell_id="bench-desk")
                for i in range(60):
                    want = ids[i % 2]
                    desk.activate_calibration(want, actor="benchmark")
                    t0 = time.perf_counter()
                    while True:  # until the NOTIFY has landed: the answer names `want`
                        status, data = request(conn, "POST", f"{API}/transform", body_t)
                        if json.loads(data)["calibration_id"] == want:
                            break
                    flips.append(time.perf_counter() - t0)
                desk.close()

            # station uploads: redo P0 of a fresh session (same work every time)
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
            status, data = request(conn, "POST", f"{API}/sessions", {"operator": "bench"})
            sid2 = json.loads(data)["id"]
            for t in session.touches:
                request(conn, "PUT", f"{API}/sessions/{sid2}/touches/{t.corner}",
                        {"base": t.base.tolist()})
            st = session.stations[0]
            body, ctype = multipart({"tcp": json.dumps(st.tcp.tolist())},
                                    {"image": ("P0.png", encode_png(st.image)),
                                     "cloud": ("P0.npy", write_npy(st.cloud))})
            up = []
            for _ in range(args.uploads + 1):
                t0 = time.perf_counter()
                status, data = request(conn, "PUT", f"{API}/sessions/{sid2}/stations/P0", body,
                                       {"Content-Type": ctype})
                up.append(time.perf_counter() - t0)
                assert status == 200, data[:300]
            found = json.loads(data)["station_result"]["circles_found"]
            up = up[1:]  # the first includes the analysis worker's warm-up
        finally:
            proc.terminate()
            proc.wait(10)

    kind = "SQLite" if not store else "PostgreSQL " + _pg_version(store)
    print(f"gantrycal API benchmark — {os.cpu_count()} CPU(s), loopback, real uvicorn "
          f"({_server_stack()}), one asyncio client process, {kind} store")
    print()
    print(f"{'case':48} {'req':>7} {'req/s':>8} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} "
          f"{'errors':>6}")
    for name, r in rows:
        print(f"{name:48} {r['requests']:7d} {r['rps']:8.0f} {r['p50_ms']:8.2f} "
              f"{r['p99_ms']:8.2f} {r['max_ms']:8.2f} {r['errors']:6d}")
    print()
    mb = len(body) / 1e6
    print(f"{'station upload → detection summary':48} {len(up):7d} {'':>8} "
          f"{statistics.median(up) * 1e3:8.1f} {pct(up, 99) * 1e3:8.1f} {max(up) * 1e3:8.1f} "
          f"{0:6d}")
    print(f"  ({mb:.1f} MB multipart: 728×544 PNG + cloud .npy; {found} circles found)")
    if flips:
        print(f"{'first /transform after an activation':48} {len(flips):7d} {'':>8} "
              f"{statistics.median(flips) * 1e3:8.2f} {pct(flips, 99) * 1e3:8.2f} "
              f"{max(flips) * 1e3:8.2f} {0:6d}")
        print("  (activated by another database client, then /transform until it names the "
              "new calibration: NOTIFY + one database read)")
    ok_t = all(r["p99_ms"] <= 10 and r["errors"] == 0 for _, r in rows[:1])
    ok_u = statistics.median(up) <= 0.3
    print()
    print(f"targets: /transform p99 ≤ 10 ms, 0 errors (1 point/call): "
          f"{'met' if ok_t else 'NOT met'}; upload ≤ 300 ms (median): "
          f"{'met' if ok_u else 'NOT met'}")
    return 0


def _pg_version(url: str) -> str:
    import psycopg

    with psycopg.connect(url) as conn:
        return conn.execute("SHOW server_version").fetchone()[0].split()[0]


if __name__ == "__main__":
    sys.exit(main())
