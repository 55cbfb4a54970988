"""CPU time of ``solve_lsq`` against the number of stations (3…200), on exact synthetic data.

Prints a markdown table (quoted in docs/benchmarks.md): median CPU time (time.process_time,
not inflated by other processes on shared cores) over repeats, per station count, and the
ratio to the 5-station solve. Stations: the paper's three, then random moves of 15–60 mm in
X, Y and Z around P0; 44 circles (4 × 11 board), four touched corners, the default noise
(camera 0.01, robot 0.01, touch 0.02 mm).

Usage: python benchmarks/solve_time.py [--stations 3 5 ...] [--repeats 7] [--baseline-rev REV]
``--baseline-rev`` also times the solver of that git revision (its calib_core exported to a
temp dir and run in a subprocess on the same sessions) in an extra column.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
if os.environ.get("GANTRYCAL_CORE"):  # --baseline-rev: that revision's calib_core first
    sys.path.insert(0, os.environ["GANTRYCAL_CORE"])

from calib_core.solve import solve_lsq  # noqa: E402
from tests.core.synthetic import P0, PAPER_TCPS, observe, random_rig  # noqa: E402

COUNTS = (3, 5, 10, 14, 25, 50, 100, 200)


def session(n: int, seed: int):
    rng = np.random.default_rng(seed)
    board, R, T, b = random_rig(rng)
    extra = []
    while len(extra) < n - 3:
        m = rng.uniform(-60, 60, 3) * [1, 1, 0.5]
        if np.linalg.norm(m) >= 15:
            extra.append(P0 + m)
    return observe(rng, board, R, T, b, PAPER_TCPS + extra, cam_sigma=0.01, rob_sigma=0.01,
                   touch_sigma=0.02)


def times(counts, repeats):
    rows = {}
    for n in counts:
        t = []
        for rep in range(repeats):
            stations, touches = session(n, rep)
            c0 = time.process_time()
            solve_lsq(stations, touches)
            t.append(time.process_time() - c0)
        rows[n] = float(np.median(t)) * 1e3
    return rows


def baseline(rev, counts, repeats):
    """Median CPU ms of the solver at git revision ``rev`` (subprocess, same sessions)."""
    with tempfile.TemporaryDirectory() as d:
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "calib_core"],
                             capture_output=True, check=True).stdout
        tf = Path(d) / "core.tar"
        tf.write_bytes(tar)
        with tarfile.open(tf) as t:
            t.extractall(d, filter="data")
        out = subprocess.run(
            [sys.executable, __file__, "--json", "--repeats", str(repeats), "--stations",
             *map(str, counts)], env={**os.environ, "GANTRYCAL_CORE": d},
            capture_output=True, text=True, check=True).stdout
    return {int(k): v for k, v in json.loads(out).items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stations", type=int, nargs="+", default=list(COUNTS))
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--baseline-rev", default=None)
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    rows = times(args.stations, args.repeats)
    if args.json:
        print(json.dumps(rows))
        return
    base = baseline(args.baseline_rev, args.stations, args.repeats) if args.baseline_rev \
        else None
    cmd = "python benchmarks/solve_time.py" + (
        f" --baseline-rev {args.baseline_rev}" if base else "")
    print(f"## Solve time vs stations: `{cmd}`\n")
    print(f"median CPU ms over {args.repeats} sessions (44 circles, 4 touches)\n")
    hdr = "| stations | CPU ms | ÷ 5-station time |"
    if base:
        hdr += f" {args.baseline_rev} (dense) CPU ms | ÷ 5-station time |"
    print(hdr)
    print("|" + "---|" * (hdr.count("|") - 1))
    for n, ms in rows.items():
        line = f"| {n} | {ms:.1f} | " + (f"{ms / rows[5]:.1f}× |" if 5 in rows else "– |")
        if base:
            line += f" {base[n]:.1f} | " + (f"{base[n] / base[5]:.1f}× |" if 5 in base else "– |")
        print(line)


if __name__ == "__main__":
    main()
