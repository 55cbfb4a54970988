"""Systematic errors (issue 7): what they do to the calibration, what the estimates and the
corrections recover. Simulated rig, lsq + plane, markdown tables for docs/benchmarks.md.

Usage: python benchmarks/systematics.py [--seeds 20]

Cases: none; sensor scale +300 ppm; gantry Y 0.05° out of square; axis scale (0, +300, 0) ppm.
Per case and plan, each seed is the *same* session (same noise draws) as the "none" case, so
"ratio" = error with the systematic error (and correction) / error of that seed without the
systematic error and without correction.
"test-point error" = |predicted − true| base position of the verification corners (board moved,
4 stations, one 60 mm farther away), predicted with the solved calibration (and corrections):
the true calibration error the paper's verification (eq. 21) cannot fully see.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib_core.pipeline import analyse_station, calibrate  # noqa: E402
from calib_core.plan import recommended_plan  # noqa: E402
from calib_core.simulate import RigConfig, simulate_session  # noqa: E402
from calib_core.transforms import rotation_angle_deg  # noqa: E402

CASES = {
    "none": {},
    "sensor +300 ppm": {"sensor_scale_ppm": 300.0},
    "Y 0.05° out of square": {"squareness_deg": 0.05},
    "Y axis +300 ppm": {"axis_scale_ppm": (0.0, 300.0, 0.0)},
}
CORRECTIONS = {
    "off": {},
    "sensor scale": {"correct_sensor_scale": True},
    "sensor + axes": {"correct_sensor_scale": True, "correct_axes": True},
}


def test_point_error(outcome, session, truth) -> float:
    """Median |predicted − true| (mm) of the verification corners over the verification stations."""
    corr = outcome.result.options.get("corrections") or {}
    A = np.array(corr.get("axis_matrix", np.eye(3)))
    s = 1.0 + corr.get("sensor_scale_ppm", 0.0) * 1e-6
    R, T = outcome.result.R, outcome.result.T
    true = truth["verification_corners_base"]
    errs = []
    for a in outcome.verification_stations:
        if not a.usable:
            continue
        for t in session.verification_touches:
            k = session.board.index(*t.circle)
            c = a.centres_cam[k]
            if not np.all(np.isfinite(c)):
                continue
            pred = R @ (c / s) + T + A @ a.tcp
            errs.append(np.linalg.norm(pred - np.array(true[t.corner])))
    return float(np.median(errs))


def run(seeds, plans=("paper", "recommended")):
    rows = defaultdict(list)  # (plan, case, correction) → [(rot, T, test, sigmas...)]
    for plan in plans:
        for case, opts in CASES.items():
            for seed in seeds:
                cfg = RigConfig(**opts)
                tcps = recommended_plan(cfg.p0_tcp).tcps if plan == "recommended" else None
                session, truth = simulate_session(seed, config=cfg, station_tcps=tcps)
                X = np.array(truth["cam2tool"])
                analyses = [analyse_station(st, session.board) for st in session.stations]
                for cname, copts in CORRECTIONS.items():
                    if plan == "paper" and cname != "off":
                        continue
                    try:
                        out = calibrate(session, analyses=analyses, **copts)
                    except Exception as e:  # report, do not hide
                        print(f"# {plan}/{case}/{cname}/seed {seed}: {e}", file=sys.stderr)
                        continue
                    sy = out.systematics
                    rows[(plan, case, cname)].append((
                        rotation_angle_deg(out.result.R, X[:3, :3]),
                        float(np.linalg.norm(out.result.T - X[:3, 3])),
                        test_point_error(out, session, truth),
                        out.verification.mean_mm if out.verification else np.nan,
                        sy.sensor_scale_ppm, sy.sensor_scale_ppm_sigma,
                        sy.gantry_squareness_deg.get("XY", np.nan),
                        sy.gantry_squareness_deg_sigma.get("XY", np.nan),
                        sy.axis_scale_ppm.get("Y", np.nan),
                        sy.axis_scale_ppm_sigma.get("Y", np.nan),
                    ))
            print(f"# {plan}/{case} done", file=sys.stderr, flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--plans", nargs="+", default=["paper", "recommended"],
                    choices=["paper", "recommended"])
    args = ap.parse_args(argv)
    t0 = time.time()
    rows = run(list(range(args.seeds)), tuple(args.plans))
    print(f"## Systematic errors: `python benchmarks/systematics.py --seeds {args.seeds} "
          f"--plans {' '.join(args.plans)}`\n")
    print("Medians over seeds; ratio = median of per-seed (error / error of the same seed "
          "without the systematic error).\n")
    print("| plan | systematic error | correction | rotation err (deg) | T err (mm) "
          "| test-point err (mm) | ratio rot / T / test | eq. 21 verif. mean (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for (plan, case, cname), v in rows.items():
        a = np.array(v)
        base = np.array(rows[(plan, "none", "off")])
        n = min(len(a), len(base))
        ratio = np.median(a[:n, :3] / base[:n, :3], axis=0)
        med = np.median(a, axis=0)
        print(f"| {plan} | {case} | {cname} | {med[0]:.4f} | {med[1]:.4f} | {med[2]:.4f} | "
              f"{ratio[0]:.2f} / {ratio[1]:.2f} / {ratio[2]:.2f} | {med[3]:.4f} |")
    print("\n### Estimates and their reported 1σ (correction off)\n")
    print("| plan | systematic error | sensor scale ppm (σ) | squareness XY deg (σ) "
          "| axis scale Y ppm (σ) |")
    print("|---|---|---|---|---|")
    for (plan, case, cname), v in rows.items():
        if cname != "off":
            continue
        m = np.median(np.array(v), axis=0)
        print(f"| {plan} | {case} | {m[4]:+.0f} ({m[5]:.0f}) | {m[6]:+.4f} ({m[7]:.4f}) | "
              f"{m[8]:+.0f} ({m[9]:.0f}) |")
    print(f"\n(total wall time {time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
