"""CPU time of the solve against the number of stations (3…200), on rendered sessions.

Prints a markdown table (quoted in docs/benchmarks.md): per station count the median CPU time
(time.process_time: not inflated by other processes on shared cores, but a busy machine still
slows caches, so the load is printed) of

- ``solve``: :func:`calib_core.solve.solve` as :func:`calib_core.pipeline.solve_analyses` calls
  it (``lsq``, the session's noise prior, variance components estimated, refusal checks);
- ``step 2``: the whole :func:`calib_core.pipeline.solve_analyses`, what ``gantrycal solve`` and
  the service run after detection and lifting (consistency check, protocol checks, systematic
  errors, the solve, its diagnostics), defaults (``lsq`` + ``plane``, no corrections);
- the parts of step 2, each timed alone with the arguments ``solve_analyses`` gives it
  (:data:`PARTS`), in a second table with their sum and the ratio 50 ÷ 5 stations;

and the ratio of each to its 5-station time. A third table times the move-sign check on its
refusal path (:data:`REFUSALS`): the same stations with the last one's recorded move reversed
(the check refits and names it), with two moves reversed, and with the last move recorded twice
its length (the fit is bad, no single reversal mends it, nobody is named), with the fit's rms
and what the check said (at 3 stations a rotation absorbs any reversal: no refusal path).

Per session the median over ``--repeats`` runs, per row the median over the sessions. Before
every timed run the consistency check's memo of station poses is emptied, so each run costs
what a first solve of that session costs.

Data (``--data rendered``, default): each seed is its own harsh rig (``rig_config("real",
seed)``, the simulator of accuracy.py, nothing of its truth handed over); stations P0, PX, PY
(the paper's 40 mm moves), then random moves within the recommended plan's envelope (±40 mm in
X and Y, 0–40 mm in Z, ≥ 15 mm from P0); every capture detected and lifted (``plane``) as the
CLI does; a station whose grid is not found is replaced by another draw. The first ``n``
stations of a session make its ``n``-station row. ``--seeds`` sessions of 14 stations serve the
rows up to 14 stations, the first ``--big-seeds`` of them are rendered up to the largest count.
Rendered sessions are cached (reduced to their analyses) in the temp dir, keyed by the source
of simulate/detect/lift/board/pipeline. ``--data synthetic``: the exact-model sessions of
tests/core/synthetic.py (44 circles, 4 touches; timed ``solve`` only).

Usage: python benchmarks/solve_time.py [--stations 3 5 ...] [--seeds 16] [--big-seeds 2]
       [--repeats 15] [--data rendered|synthetic] [--baseline-rev REV] [--jobs 2]
``--baseline-rev`` also times the calib_core of that git revision (exported to a temp dir and
run in a subprocess on the same sessions, row by row alternating with this code) in extra
columns.
"""

from __future__ import annotations

import argparse
import collections
import hashlib
import json
import os
import pickle
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
if os.environ.get("GANTRYCAL_CORE"):  # --baseline-rev: that revision's calib_core first
    sys.path.insert(0, os.environ["GANTRYCAL_CORE"])

from calib_core import consistency as _consistency  # noqa: E402
from calib_core.board import CORNER_NAMES  # noqa: E402
from calib_core.consistency import check_consistency  # noqa: E402
from calib_core.diagnostics import solve_diagnostics  # noqa: E402
from calib_core.errors import CalibError  # noqa: E402
from calib_core.options import SolveOptions  # noqa: E402
from calib_core.pipeline import (  # noqa: E402
    analyse_station,
    noise_from_meta,
    solve_analyses,
    touch_observations,
)
from calib_core.session import Session, Station  # noqa: E402
from calib_core.simulate import SimRig, rig_config  # noqa: E402
from calib_core.solve import (  # noqa: E402
    StationObservation,
    _displacement_residuals,
    procrustes_rotation,
    solve,
)
from calib_core.systematics import (  # noqa: E402
    check_move_signs,
    check_protocol,
    estimate_systematics,
)

COUNTS = (3, 5, 10, 14, 25, 50, 100, 200)
SMALL = 14  # stations rendered for the seeds beyond --big-seeds
PLAN_STEP_MM = 40.0


# ------------------------------------------------------------------------------ sessions
def _cache_key() -> str:
    h = hashlib.sha256()
    for f in ("simulate.py", "detect.py", "lift.py", "board.py", "pipeline.py", "session.py"):
        h.update((ROOT / "calib_core" / f).read_bytes())
    return h.hexdigest()[:12]


def render(task):
    """(seed, n_stations, cache dir) → (session without captures, [StationAnalysis] × n)."""
    seed, n, cache = task
    path = Path(cache) / f"real-{seed}-{n}.pkl" if cache else None
    if path is not None and path.exists():
        return pickle.loads(path.read_bytes())
    cfg = rig_config("real", seed=seed)
    rig = SimRig(cfg, seed)
    session = Session(board=rig.board, meta={"source": "simulated", "seed": int(seed)})
    for k in CORNER_NAMES:  # as simulate_session: touches A–D first, then the captures
        session.touches.append(session.make_touch(rig.touch(corner=k), corner=k))
    p0 = np.asarray(cfg.p0_tcp, dtype=float)
    s = PLAN_STEP_MM
    planned = [p0, p0 + [s, 0.0, 0.0], p0 + [0.0, s, 0.0]]
    rng = np.random.default_rng(1000 + seed)
    analyses = []
    while len(analyses) < n:
        if len(analyses) < 3:
            tcp = planned[len(analyses)]
        else:
            m = rng.uniform([-s, -s, 0.0], [s, s, s])
            if np.linalg.norm(m) < 15.0:
                continue
            tcp = p0 + m
        cap = rig.capture(tcp)
        name = ("P0", "PX", "PY")[len(analyses)] if len(analyses) < 3 else f"S{len(analyses)}"
        a = analyse_station(Station(name, cap.tcp_reported, cap.cloud, cap.image), rig.board)
        if a.usable or len(analyses) < 3:  # the paper's three are kept as captured
            analyses.append(a)
    out = (session, analyses)
    if path is not None:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_bytes(pickle.dumps(out))
        tmp.replace(path)
    return out


def synthetic(n: int, seed: int):
    """Exact-model stations and touches of tests/core/synthetic.py (the earlier benchmark)."""
    from tests.core.synthetic import P0, PAPER_TCPS, observe, random_rig

    rng = np.random.default_rng(seed)
    board, R, T, b = random_rig(rng)
    extra = []
    while len(extra) < n - 3:
        m = rng.uniform(-60, 60, 3) * [1, 1, 0.5]
        if np.linalg.norm(m) >= 15:
            extra.append(P0 + m)
    return observe(rng, board, R, T, b, PAPER_TCPS + extra, cam_sigma=0.01, rob_sigma=0.01,
                   touch_sigma=0.02)


# ------------------------------------------------------------------------------ timing
def _cpu_ms(fn, repeats):
    t = []
    for _ in range(repeats):
        _consistency._SHAPES.clear()  # no pose memoised by an earlier run of the same session
        c0 = time.process_time()
        fn()
        t.append(time.process_time() - c0)
    return statistics.median(t) * 1e3


#: the parts of step 2 as solve_analyses calls them (defaults: no corrections), in its order
PARTS = ("consistency", "check_protocol", "check_move_signs", "systematics", "solve",
         "diagnostics")


def _parts(session, analyses):
    """{part: () → None} of one session's step 2 (the arguments solve_analyses gives them)."""
    board = session.board
    obs = [a.observation() for a in analyses]
    touches = touch_observations(board, session.touches)
    noise = noise_from_meta(session.meta)
    result = solve(obs, touches, method="lsq", noise=noise)
    rig = [a.rigidity for a in analyses]
    return {
        "consistency": lambda: check_consistency(board, touches, obs, noise=noise),
        "check_protocol": lambda: check_protocol(obs),
        "check_move_signs": lambda: check_move_signs(obs),
        "systematics": lambda: estimate_systematics(obs, board, robot_sigma_mm=noise.robot_mm),
        "solve": lambda: solve(obs, touches, method="lsq", noise=noise),
        "diagnostics": lambda: solve_diagnostics(result, obs, board, rigidity=rig),
    }


#: the move-sign check's refusal path: stations → the same with recorded moves gone wrong
REFUSALS = {
    "last move reversed": lambda obs: _recorded(obs, [len(obs) - 1], -1.0),
    "two moves reversed": lambda obs: _recorded(obs, [len(obs) // 2, len(obs) - 1], -1.0),
    "last move recorded 2× long": lambda obs: _recorded(obs, [len(obs) - 1], 2.0),
}


def _recorded(obs, idx, factor):
    """The stations with the recorded moves (from station 0) of ``idx`` times ``factor``."""
    out = list(obs)
    for i in idx:
        s = out[i]
        out[i] = StationObservation(s.name, out[0].tcp + factor * (s.tcp - out[0].tcp),
                                    s.centres_cam)
    return out


def _fit_rms_mm(obs):
    """Rms of the displacement fit the check starts from (it refits only from 0.5 mm)."""
    C = np.array([s.centres_cam for s in obs])
    vis = np.all(np.isfinite(C), axis=2)
    tcps = np.array([s.tcp for s in obs])
    r = _displacement_residuals(C, tcps, procrustes_rotation(obs), vis)
    return float(np.sqrt(np.mean(r[vis] ** 2)))


def _said(obs):
    """What check_move_signs says: the station it names, "–", or the refusal's code."""
    try:
        check_move_signs(obs)
    except CalibError as e:
        return e.fields.get("station") or e.message_code
    return "–"


def times(args, sessions, counts):
    """{n: {"solve": ms, "step2": ms, "parts": {part: ms}, "sessions": k}} (medians over
    sessions)."""
    rows = {}
    options = SolveOptions()
    for n in counts:
        solve_ms, step_ms, part_ms = [], [], {p: [] for p in PARTS}
        refusal_ms, said, fit = ({k: [] for k in REFUSALS} for _ in range(3))
        if args.data == "synthetic":
            for seed in range(args.seeds):
                st, tc = synthetic(n, seed)
                solve_ms.append(_cpu_ms(lambda st=st, tc=tc: solve(st, tc), args.repeats))
        else:
            for session, analyses in sessions:
                if len(analyses) < n:
                    continue
                part = analyses[:n]
                fns = _parts(session, part)
                solve_ms.append(_cpu_ms(fns["solve"], args.repeats))
                step_ms.append(_cpu_ms(
                    lambda s=session, p=part: solve_analyses(s, p, options), args.repeats))
                for p in PARTS:
                    part_ms[p].append(solve_ms[-1] if p == "solve"
                                      else _cpu_ms(fns[p], args.repeats))
                obs = [a.observation() for a in part]
                for k, make in REFUSALS.items():
                    bad = make(obs)
                    refusal_ms[k].append(_cpu_ms(lambda b=bad: _said(b), args.repeats))
                    said[k].append(_said(bad))
                    fit[k].append(_fit_rms_mm(bad))
        if solve_ms:
            rows[n] = {"solve": statistics.median(solve_ms),
                       "step2": statistics.median(step_ms) if step_ms else None,
                       "parts": {p: statistics.median(v) for p, v in part_ms.items() if v},
                       "refusal": {k: {"ms": statistics.median(v), "said": said[k],
                                       "fit_mm": statistics.median(fit[k])}
                                   for k, v in refusal_ms.items() if v},
                       "sessions": len(solve_ms)}
    return rows


def baseline(args, counts):
    """The same timing with the calib_core of git revision ``args.baseline_rev``."""
    with tempfile.TemporaryDirectory() as d:
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline_rev,
                              "calib_core"], capture_output=True, check=True).stdout
        tf = Path(d) / "core.tar"
        tf.write_bytes(tar)
        with tarfile.open(tf) as t:
            t.extractall(d, filter="data")
        argv = [sys.executable, __file__, "--json", "--repeats", str(args.repeats),
                "--seeds", str(args.seeds), "--big-seeds", str(args.big_seeds), "--data",
                args.data, "--cache", str(args.cache), "--stations", *map(str, counts)]
        out = subprocess.run(argv, env={**os.environ, "GANTRYCAL_CORE": d},
                             capture_output=True, text=True, check=True).stdout
    return {int(k): v for k, v in json.loads(out).items()}


def _ratio(rows, n, key):
    v, v5 = rows[n][key], rows.get(5, {}).get(key)
    return f"{v / v5:.1f}×" if v is not None and v5 else "–"


def _ms(v):
    return "–" if v is None else f"{v:.1f}" if v >= 1 else f"{v:.2f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stations", type=int, nargs="+", default=list(COUNTS))
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--big-seeds", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--data", choices=["rendered", "synthetic"], default="rendered")
    ap.add_argument("--jobs", type=int, default=1, help="render processes")
    ap.add_argument("--cache", default=None, help="cache folder (default: in the temp dir)")
    ap.add_argument("--baseline-rev", default=None)
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    sessions = []
    if args.data == "rendered":
        if args.cache is None:
            args.cache = Path(tempfile.gettempdir()) / "gantrycal-solve-time" / _cache_key()
        Path(args.cache).mkdir(parents=True, exist_ok=True)
        big = max(max(args.stations), SMALL)
        tasks = [(s, big if s < args.big_seeds else SMALL, str(args.cache))
                 for s in range(args.seeds)]
        t0 = time.time()
        if args.jobs > 1:
            with ProcessPoolExecutor(args.jobs) as ex:
                sessions = list(ex.map(render, tasks))
        else:
            sessions = [render(t) for t in tasks]
        print(f"# rendered/loaded {len(tasks)} sessions in {time.time() - t0:.0f} s",
              file=sys.stderr)
    load0 = os.getloadavg()[0]
    if args.json or not args.baseline_rev:
        rows, base = times(args, sessions, args.stations), None
    else:  # row by row, alternating with the baseline, so both see about the same load
        rows, base = {}, {}
        for n in args.stations:
            rows.update(times(args, sessions, [n]))
            base.update(baseline(args, [n]))
    load1 = os.getloadavg()[0]
    if args.json:
        print(json.dumps(rows))
        return
    cmd = "python benchmarks/solve_time.py" + "".join(
        f" {a}" for a in (argv if argv is not None else sys.argv[1:]))
    print(f"## Solve time vs stations: `{cmd}`\n")
    what = ("rendered `real` sessions" if args.data == "rendered"
            else "synthetic exact-model sessions (44 circles, 4 touches)")
    print(f"median CPU ms ({args.repeats} runs per session, median over sessions) on {what}; "
          f"load average {load0:.1f} → {load1:.1f} on {os.cpu_count()} cores\n")
    hdr = "| stations | sessions | solve CPU ms | ÷ 5 stations | step 2 CPU ms | ÷ 5 stations |"
    if base:
        hdr += f" {args.baseline_rev} solve | {args.baseline_rev} step 2 |"
    print(hdr)
    print("|" + "---|" * (hdr.count("|") - 1))
    for n, r in rows.items():
        line = (f"| {n} | {r['sessions']} | {_ms(r['solve'])} | {_ratio(rows, n, 'solve')} | "
                f"{_ms(r['step2'])} | {_ratio(rows, n, 'step2')} |")
        if base:
            b = base.get(n, {})
            line += f" {_ms(b.get('solve'))} | {_ms(b.get('step2'))} |"
        print(line)
    if any(r.get("parts") for r in rows.values()):
        _parts_table(rows, "this code")
        if base:
            _parts_table(base, args.baseline_rev)
    if any(r.get("refusal") for r in rows.values()):
        _refusal_table(rows, base, args.baseline_rev)


def _parts_table(rows, who):
    """Step 2 and its parts (median CPU ms) per station count, and 50 ÷ 5 stations."""
    print(f"\n### Step 2 by part, {who} (median CPU ms)\n")
    hdr = "| stations | " + " | ".join(PARTS) + " | sum of parts | step 2 |"
    print(hdr)
    print("|" + "---|" * (hdr.count("|") - 1))

    def values(r):
        p = r.get("parts") or {}
        total = sum(p.values()) if len(p) == len(PARTS) else None
        return [p.get(k) for k in PARTS] + [total, r.get("step2")]

    for n, r in rows.items():
        print(f"| {n} | " + " | ".join(_ms(v) for v in values(r)) + " |")
    if 5 in rows and 50 in rows:  # from the unrounded medians
        ratio = [f"{x / y:.1f}×" if x is not None and y else "–"
                 for x, y in zip(values(rows[50]), values(rows[5]), strict=True)]
        print("| 50 ÷ 5 | " + " | ".join(ratio) + " |")


def _refusal_table(rows, base, rev):
    """check_move_signs on its refusal path (median CPU ms), with what it said per session."""
    print("\n### check_move_signs on its refusal path (median CPU ms)\n")
    print("fit rms: median over the sessions of the displacement fit's rms; below 0.5 mm the "
          "check stops before refitting (no refusal path)\n")
    hdr = "| stations | recorded moves | fit rms mm | this code | " + \
        (f"{rev} | " if base else "") + "named (sessions) |"
    print(hdr)
    print("|" + "---|" * (hdr.count("|") - 1))
    for n, r in rows.items():
        for k, v in (r.get("refusal") or {}).items():
            line = f"| {n} | {k} | {v['fit_mm']:.2f} | {_ms(v['ms'])} | "
            if base:
                b = (base.get(n, {}).get("refusal") or {}).get(k)
                line += f"{_ms(b['ms']) if b else '–'} | "
                if b and b["said"] != v["said"]:
                    line += f"**{rev}: {_tally(b['said'])}**; "
            print(line + _tally(v["said"]) + " |")


def _tally(said):
    """``S4 ×16`` / ``– ×2, S9 ×1``: what the check said, counted over the sessions."""
    return ", ".join(f"{k} ×{n}" for k, n in collections.Counter(said).items())

if __name__ == "__main__":
    main()
