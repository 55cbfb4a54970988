"""What one bundle import costs the server process, and the copies that once stopped its loop.

1. ``gantrycal serve --source upload`` on loopback imports the same simulated bundle (3
   calibration + 4 verification stations, ~35 MB) ``--imports`` times in a row; the CPU time of
   the server process and of each worker process is read from /proc before and after, and
   printed per import (ms). The server process's share is what the PLC's ``/transform``
   competes with; the workers run niced (backend/workers.py).
2. The GIL-holding copies a bundle import used to make in the server process, each timed alone
   on this machine (ms, best of 3): joining the body's 64 KB chunks, pickling the body for a
   worker, pickling one station's cloud and unpickling it (docs/reliability.md §4 says why
   they mattered).

Usage: ``python benchmarks/import_cost.py [--imports 8]`` (Linux: reads /proc).
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
import tempfile
import time
from multiprocessing.reduction import ForkingPickler
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._live import API, Server, children, request  # noqa: E402
from calib_core.formats import bundle_to_zip_bytes  # noqa: E402
from calib_core.simulate import simulate_session  # noqa: E402

TICK_S = 1 / os.sysconf("SC_CLK_TCK")


def _process_cpu_s(pid: int) -> float:
    """CPU seconds (user + system) of process ``pid``, its ended threads included."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return 0.0
    fields = stat[stat.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S


def server_cost(bundle: bytes, imports: int) -> None:
    with tempfile.TemporaryDirectory() as data_dir:
        with Server(data_dir, "--source", "upload", "--import-share", "0") as srv:
            conn = srv.conn(120)
            status, body = request(conn, "POST", f"{API}/bundles", bundle,
                                   {"Content-Type": "application/zip"})  # warm the workers
            assert status == 201, body[:300]
            pid = srv.proc.pid
            kids = children(pid)
            before = (_process_cpu_s(pid), {k: _process_cpu_s(k) for k in kids})
            t0 = time.perf_counter()
            for _ in range(imports):
                status, body = request(conn, "POST", f"{API}/bundles", bundle,
                                       {"Content-Type": "application/zip"})
                assert status == 201, body[:300]
            wall = time.perf_counter() - t0
            after = (_process_cpu_s(pid), {k: _process_cpu_s(k) for k in children(pid)})
    print(f"{imports} imports of a {len(bundle) / 1e6:.1f} MB bundle: "
          f"{wall / imports * 1e3:.0f} ms wall each")
    print(f"  server process: {(after[0] - before[0]) / imports * 1e3:.0f} ms CPU per import")
    for k, s in sorted(after[1].items()):
        spent = (s - before[1].get(k, 0.0)) / imports * 1e3
        if spent >= 1:
            print(f"  worker pid {k}: {spent:.0f} ms CPU per import")


def _best_ms(fn, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best * 1e3


def copy_costs(bundle: bytes, cloud) -> None:
    chunks = [bundle[k:k + 65536] for k in range(0, len(bundle), 65536)]
    pickled = ForkingPickler.dumps(cloud)
    rows = [
        (f"join the body's {len(chunks)} chunks (request.body())", lambda: b"".join(chunks)),
        (f"pickle the {len(bundle) / 1e6:.1f} MB body for a worker",
         lambda: ForkingPickler.dumps(bundle)),
        (f"pickle one station's cloud ({cloud.nbytes / 1e6:.1f} MB)",
         lambda: ForkingPickler.dumps(cloud)),
        ("unpickle it", lambda: pickle.loads(pickled)),
    ]
    print("copies that hold the GIL (each alone, best of 3):")
    for label, fn in rows:
        print(f"  {label:52} {_best_ms(fn):6.1f} ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--imports", type=int, default=8)
    args = ap.parse_args(argv)
    session, _ = simulate_session(3)
    bundle = bundle_to_zip_bytes(session)
    server_cost(bundle, args.imports)
    copy_costs(bundle, session.stations[0].cloud)
    return 0


if __name__ == "__main__":
    sys.exit(main())
