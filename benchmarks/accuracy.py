"""Monte-Carlo accuracy benchmark on the simulated rig: solvers × lift methods × noise levels.

Prints markdown tables (quoted in docs/benchmarks.md):
  1. median / p90 rotation error (deg), translation error (mm) and verification mean/max (mm)
     per noise level, solver and lift, plus the "oracle" row (true camera-frame centres);
  2. the same with one 1 mm gross touch error (corner D, +Y) and the shift of T it causes;
  3. the paper's 3-station plan vs the recommended plan (3×3 grid + Z move);
  4. time per stage.

Usage: python benchmarks/accuracy.py [--seeds 50] [--noise 1 2 3] [--no-plan]
Noise level k multiplies the simulator's depth noise (5 µm), image noise (2 gray levels),
robot repeatability (0.01 mm) and touch noise (0.02 mm).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib_core.detect import detect_grid  # noqa: E402
from calib_core.lift import lift_centres  # noqa: E402
from calib_core.pipeline import touch_observations  # noqa: E402
from calib_core.plan import recommended_plan  # noqa: E402
from calib_core.simulate import RigConfig, simulate_session  # noqa: E402
from calib_core.solve import StationObservation, TouchObservation, solve  # noqa: E402
from calib_core.transforms import nearest_rotation, rotation_angle_deg  # noqa: E402
from calib_core.verify import verify  # noqa: E402

LIFTS = ("nearest", "bilinear", "plane")
METHODS = ("paper", "lsq")
GROSS = np.array([0.0, 1.0, 0.0])


def config_for(noise: float) -> RigConfig:
    return RigConfig(
        depth_noise_mm=0.005 * noise,
        image_noise=2.0 * noise,
        robot_repeatability_mm=0.01 * noise,
        touch_noise_mm=0.02 * noise,
    )


def observations(stations, board, timings):
    """Per lift method: list of StationObservation (detect once, lift three ways)."""
    out = {m: [] for m in LIFTS}
    for st in stations:
        t0 = time.perf_counter()
        det = detect_grid(st.image, board)
        timings["detect"].append(time.perf_counter() - t0)
        if not det.found:
            raise RuntimeError(f"grid not found at {st.name}: {det.reason}")
        for m in LIFTS:
            t0 = time.perf_counter()
            pts = lift_centres(st.cloud, det.centres_px, method=m).points
            timings[f"lift_{m}"].append(time.perf_counter() - t0)
            out[m].append(StationObservation(st.name, st.tcp, pts))
    return out


def oracle_observations(stations, truth_stations):
    return [
        StationObservation(st.name, st.tcp, np.array(tr["true_centres_cam"]))
        for st, tr in zip(stations, truth_stations, strict=True)
    ]


def errors(result, truth):
    X = np.array(truth["cam2tool"])
    return (
        rotation_angle_deg(nearest_rotation(result.R), X[:3, :3]),
        float(np.linalg.norm(result.T - X[:3, 3])),
    )


def with_gross(touches):
    out = []
    for t in touches:
        base = t.base + GROSS if t.label == "D" else t.base
        out.append(TouchObservation(t.index, base, t.label))
    return out


def run(seeds, noises, do_plan):
    rows = defaultdict(list)  # (noise, gross, method, lift) → [(rot, T, vmean, vmax, dT)]
    plan_rows = defaultdict(list)
    timings = defaultdict(list)
    for noise in noises:
        for seed in seeds:
            session, truth = simulate_session(seed, config=config_for(noise))
            board = session.board
            obs = observations(session.stations, board, timings)
            vobs = observations(session.verification_stations, board, timings)
            obs["oracle"] = oracle_observations(session.stations, truth["stations"])
            vobs["oracle"] = oracle_observations(
                session.verification_stations, truth["verification_stations"]
            )
            touches = touch_observations(board, session.touches)
            vtouches = touch_observations(board, session.verification_touches)
            for lift, stations in obs.items():
                for method in METHODS:
                    t0, c0 = time.perf_counter(), time.process_time()
                    r = solve(stations, touches, method=method)
                    timings[f"solve_{method}"].append(time.perf_counter() - t0)
                    timings[f"solve_{method} (CPU time)"].append(time.process_time() - c0)
                    rg = solve(stations, with_gross(touches), method=method)
                    for gross, res in ((False, r), (True, rg)):
                        t0 = time.perf_counter()
                        v = verify(res.cam2tool, vtouches, vobs[lift])
                        timings["verify"].append(time.perf_counter() - t0)
                        rot, terr = errors(res, truth)
                        d_t = float(np.linalg.norm(rg.T - r.T)) if gross else 0.0
                        rows[(noise, gross, method, lift)].append(
                            (rot, terr, v.mean_mm, v.max_mm, d_t)
                        )
        print(f"# noise ×{noise:g} done", file=sys.stderr, flush=True)
    if do_plan:
        cfg = config_for(1.0)
        for seed in seeds:
            for kind in ("paper", "recommended"):
                tcps = None
                if kind == "recommended":
                    tcps = recommended_plan(cfg.p0_tcp, step_mm=40.0).tcps
                session, truth = simulate_session(seed, config=cfg, station_tcps=tcps,
                                                  verification=False)
                obs = observations(session.stations, session.board, timings)
                touches = touch_observations(session.board, session.touches)
                for method, lift in (("paper", "bilinear"), ("lsq", "plane")):
                    if kind == "recommended" and method == "paper":
                        continue
                    r = solve(obs[lift], touches, method=method)
                    rot, terr = errors(r, truth)
                    plan_rows[(kind, method, lift, len(session.stations))].append(
                        (rot, terr, float(np.linalg.norm(r.rotation_sigma_deg))
                         if method == "lsq" else np.nan)
                    )
        print("# plans done", file=sys.stderr, flush=True)
    return rows, plan_rows, timings


def table(rows, noises, gross, n):
    print(f"\n### {'With one 1 mm gross touch error (D, +Y)' if gross else 'Nominal'} "
          f"({n} seeds per noise level; medians, p90 in brackets)\n")
    hdr = (
        "| noise | solver | lift | rotation err (deg) | translation err (mm) "
        "| verif. mean (mm) | verif. max (mm) |"
    )
    if gross:
        hdr += " ΔT vs clean (mm, median / max) |"
    print(hdr)
    print("|" + "---|" * (hdr.count("|") - 1))
    for noise in noises:
        for method in METHODS:
            for lift in (*LIFTS, "oracle"):
                a = np.array(rows[(noise, gross, method, lift)])
                if not len(a):
                    continue
                med, p90 = np.median(a, axis=0), np.percentile(a, 90, axis=0)
                line = (
                    f"| ×{noise:g} | {method} | {lift} | {med[0]:.4f} [{p90[0]:.4f}] | "
                    f"{med[1]:.4f} [{p90[1]:.4f}] | {med[2]:.4f} | {med[3]:.4f} |"
                )
                if gross:
                    line += f" {med[4]:.4f} / {a[:, 4].max():.4f} |"
                print(line)


def summary(rows, noises):
    print("\n### Targets\n")
    for noise in noises:
        lp = np.median(np.array(rows[(noise, False, "lsq", "plane")]), axis=0)
        lo = np.median(np.array(rows[(noise, False, "lsq", "oracle")]), axis=0)
        pb = np.median(np.array(rows[(noise, False, "paper", "bilinear")]), axis=0)
        print(
            f"- noise ×{noise:g}: lsq+plane / oracle = {lp[0] / lo[0]:.3f} (rotation), "
            f"{lp[1] / lo[1]:.3f} (translation); paper+bilinear / lsq+plane = "
            f"{pb[0] / lp[0]:.2f} (rotation), {pb[1] / lp[1]:.2f} (translation)"
        )
        g = np.array(rows[(noise, True, "lsq", "plane")])
        print(f"  gross touch: lsq+plane ΔT median {np.median(g[:, 4]):.4f} mm, "
              f"max {g[:, 4].max():.4f} mm")


def plan_table(plan_rows, n):
    print(f"\n### Station plans (noise ×1, {n} seeds, medians)\n")
    print("| plan | stations | solver | lift | rotation err (deg) | translation err (mm) "
          "| reported 1σ rotation (deg) |")
    print("|---|---|---|---|---|---|---|")
    base = None
    for (kind, method, lift, count), v in sorted(plan_rows.items()):
        a = np.median(np.array(v), axis=0)
        print(f"| {kind} | {count} | {method} | {lift} | {a[0]:.4f} | {a[1]:.4f} | {a[2]:.4f} |")
        if kind == "paper" and method == "lsq":
            base = a
    rec = [np.median(np.array(v), axis=0) for k, v in plan_rows.items() if k[0] == "recommended"]
    if base is not None and rec:
        print(f"\nrecommended vs paper plan (lsq+plane): rotation ×{base[0] / rec[0][0]:.2f} "
              f"lower, translation ×{base[1] / rec[0][1]:.2f} lower")


def timing_table(timings):
    print("\n### Time per stage (this machine, median ms; wall clock unless marked CPU time,"
          " which is not inflated by other processes on the 2 cores)\n")
    print("| stage | median ms | p90 ms | n |")
    print("|---|---|---|---|")
    for k in sorted(timings):
        a = np.array(timings[k]) * 1e3
        print(f"| {k} | {np.median(a):.2f} | {np.percentile(a, 90):.2f} | {len(a)} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--noise", type=float, nargs="+", default=[1.0, 2.0, 3.0])
    ap.add_argument("--no-plan", action="store_true")
    ap.add_argument("--plan-only", action="store_true", help="only the station-plan table")
    args = ap.parse_args(argv)
    seeds = list(range(args.seeds))
    t0 = time.time()
    noises = [] if args.plan_only else args.noise
    rows, plan_rows, timings = run(seeds, noises, not args.no_plan)
    print(f"## Accuracy benchmark: `python benchmarks/accuracy.py --seeds {args.seeds}`")
    if noises:
        table(rows, noises, False, len(seeds))
        table(rows, noises, True, len(seeds))
        summary(rows, noises)
    if plan_rows:
        plan_table(plan_rows, len(seeds))
    timing_table(timings)
    print(f"\n(total wall time {time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
