"""The parser fuzzers (tests/hardening/fuzz_parsers.py) run one after another, each in its own
process, with a table of cases, wall time, peak RSS and outcome per parser.

Each fuzzer runs ``--examples`` hypothesis cases (default 10 000) in a child process started
with ``nice -n 10``; the child's peak RSS is its ``ru_maxrss`` (whole process: interpreter,
numpy, cv2, plus the reader's allocations). The property the fuzzers check is the tests':
only a result or a documented ``CalibError``, and a peak allocation per case within
``MEMORY_BOUND``. A failing fuzzer prints hypothesis's falsifying case and the run goes on
with the next one; the exit status is 1 if any failed.

Usage: ``python benchmarks/fuzz_soak.py [--examples 10000] [--only npy,ply,...]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _child(name: str) -> None:
    sys.path.insert(0, str(ROOT))
    from tests.hardening import fuzz_parsers

    t0 = time.perf_counter()
    error = ""
    try:
        fuzz_parsers.FUZZERS[name]()
    except BaseException as e:  # noqa: BLE001 - reported to the parent, which fails the run
        error = f"{type(e).__name__}: {str(e)[:2000]}"
    print(json.dumps({"cases": fuzz_parsers.CASES.get(name, 0),
                      "seconds": time.perf_counter() - t0, "error": error}), flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=10_000)
    ap.add_argument("--only", default="", help="comma-separated fuzzer names")
    ap.add_argument("--child", default="", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        _child(a.child)
        return 0
    sys.path.insert(0, str(ROOT))
    os.environ["GANTRYCAL_FUZZ_EXAMPLES"] = str(a.examples)
    from tests.hardening.fuzz_parsers import FUZZERS

    names = [n for n in (a.only.split(",") if a.only else FUZZERS) if n]
    print("| parser | cases | time s | cases/s | peak RSS MB | result | load avg |", flush=True)
    print("|---|---|---|---|---|---|---|", flush=True)
    failed = False
    for name in names:
        load0 = os.getloadavg()[0]
        p = subprocess.Popen(["nice", "-n", "10", sys.executable, __file__, "--child", name],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                             cwd=ROOT)  # stderr: libpng/tifffile warnings by the thousand
        out = p.stdout.read()
        _, status, usage = os.wait4(p.pid, 0)  # this child's own rusage (nice execs python)
        p.returncode = os.waitstatus_to_exitcode(status)
        rss_mb = usage.ru_maxrss / 1024
        lines = [ln for ln in out.splitlines() if ln.startswith("{")]
        r = json.loads(lines[-1]) if lines else {"cases": 0, "seconds": 0, "error": "no report"}
        ok = not r["error"] and p.returncode == 0
        failed |= not ok
        rate = r["cases"] / r["seconds"] if r["seconds"] else 0
        load = f"{load0:.1f}–{os.getloadavg()[0]:.1f}"
        print(f"| {name} | {r['cases']} | {r['seconds']:.0f} | {rate:.1f} | {rss_mb:.0f} | "
              f"{'passed' if ok else 'FAILED'} | {load} |", flush=True)
        if not ok:
            print(out[-4000:], r["error"], sep="\n", file=sys.stderr, flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
