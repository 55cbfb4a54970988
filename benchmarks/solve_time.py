"""CPU time of ``solve_lsq`` against the number of stations (3…200), on exact synthetic data.

Prints a markdown table (quoted in docs/benchmarks.md): median CPU time (time.process_time,
not inflated by other processes on shared cores) over repeats, per station count, and the
ratio to the 5-station solve. Stations: the paper's three, then random moves of 15–60 mm in
X, Y and Z around P0; 44 circles (4 × 11 board), four touched corners, the default noise
(camera 0.01, robot 0.01, touch 0.02 mm).

Usage: python benchmarks/solve_time.py [--stations 3 5 ...] [--repeats 7]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stations", type=int, nargs="+", default=list(COUNTS))
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    rows = {}
    for n in args.stations:
        times = []
        for rep in range(args.repeats):
            stations, touches = session(n, rep)
            c0 = time.process_time()
            solve_lsq(stations, touches)
            times.append(time.process_time() - c0)
        rows[n] = float(np.median(times)) * 1e3
    print("## Solve time vs stations: `python benchmarks/solve_time.py`\n")
    print(f"median CPU ms over {args.repeats} sessions (44 circles, 4 touches)\n")
    print("| stations | CPU ms | ÷ 5-station time |")
    print("|---|---|---|")
    ref = rows.get(5)
    for n, ms in rows.items():
        ratio = f"{ms / ref:.1f}×" if ref else "–"
        print(f"| {n} | {ms:.1f} | {ratio} |")


if __name__ == "__main__":
    main()
