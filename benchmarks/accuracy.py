"""Monte-Carlo accuracy benchmark on the simulated rig, without handing the solver the truth.

Each seed renders a session (``calib_core.simulate.rig_config(realism, seed=…)``: at ``real``
each seed is its own harsh rig, and its robot/touch σ are not the solver's prior), detects the
grid and lifts the centres as a user's ``gantrycal solve`` would. Rows:

- ``default``: ``lsq`` + ``plane`` with the solver's defaults (prior robot 0.01, touch 0.02 mm;
  variance components estimated from the data);
- ``prior r/t``: the same with a mismatched prior (robot 0.002 / 0.01 / 0.03 mm × touch
  0.01 / 0.03 / 0.1 mm), the worst of these nine reported per plan;
- ``fixed prior``: ``lsq`` + ``plane`` with the default prior used as given (no estimation —
  the solver before issue 10);
- ``lsq+bilinear``, ``paper+bilinear`` (the paper's method, paper plan only);
- ``paper, OpenCV centres``: the paper's method and lift on the centres ``cv2.findCirclesGrid``
  returns (blob centroids of the thresholded image, what the paper's §3 had), not on ours
  (flat-fielded, specular-aware, perspective-corrected) — the paper as published;
- ``oracle``: the same least squares fed the true camera-frame centres and the true robot and
  touch σ — the only row told the whole truth (a floor, not reachable);
- ``true centres, σ estimated`` and ``true σ, detected centres``: the default told one half of
  the oracle's truth each, to split the default's gap to the oracle into what the centres
  (detection, lift, depth errors) and what the estimated σ cost. Diagnostics, not results.

Tables (markdown, quoted in docs/benchmarks.md): per plan and noise level the medians / p90 of
the rotation (deg) and translation (mm) error, the ratio to the oracle, the 2σ coverage of the
reported uncertainty; the worst mismatched prior; the estimated noise against the truth; one
1 mm gross touch error; solve CPU time; the targets.

Usage: python benchmarks/accuracy.py [--realism real] [--seeds 50] [--jobs 2]
       [--noise 1 3] [--cache DIR] [--no-cache]
Rendered sessions are reduced to their observations (detected + lifted centres, TCPs, touches,
truth) and cached in ``--cache`` (default: a folder in the system temp dir, keyed by the source
of simulate/detect/lift), so a re-run only solves. Noise ×k multiplies the simulator's noise
figures; ×3 is run at the paper plan only.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib_core.detect import detect_grid  # noqa: E402
from calib_core.errors import CalibError  # noqa: E402
from calib_core.lift import lift_centres  # noqa: E402
from calib_core.pipeline import touch_observations  # noqa: E402
from calib_core.plan import recommended_plan  # noqa: E402
from calib_core.simulate import rig_config, simulate_session  # noqa: E402
from calib_core.solve import (  # noqa: E402
    NoiseModel,
    StationObservation,
    TouchObservation,
    solve,
)
from calib_core.transforms import nearest_rotation, rotation_angle_deg  # noqa: E402

LIFTS = ("plane", "bilinear")
ROBOT_PRIORS = (0.002, 0.01, 0.03)
TOUCH_PRIORS = (0.01, 0.03, 0.1)
GROSS = np.array([0.0, 1.0, 0.0])
PLAN_STEP_MM = 40.0


# ------------------------------------------------------------------------------ sessions
def _cache_key() -> str:
    h = hashlib.sha256()
    for f in ("simulate.py", "detect.py", "lift.py", "plan.py", "board.py"):
        h.update((ROOT / "calib_core" / f).read_bytes())
    return h.hexdigest()[:12]


def render(task):
    """(realism, noise, plan, seed, cache_dir) → observations dict (cached as .npz)."""
    realism, noise, plan, seed, cache = task
    path = None
    if cache:
        path = Path(cache) / f"{realism}-n{noise:g}-{plan}-{seed}.npz"
        if path.exists():
            with np.load(path) as z:
                return {k: z[k] for k in z.files}
    cfg = rig_config(realism, seed=seed, noise=noise)
    tcps = recommended_plan(cfg.p0_tcp, step_mm=PLAN_STEP_MM).tcps if plan == "recommended" \
        else None
    c0 = time.process_time()
    session, truth = simulate_session(seed, config=cfg, station_tcps=tcps, verification=False)
    board = session.board
    out = {f"centres_{m}": [] for m in LIFTS}
    out["centres_cv_bilinear"] = []
    found = True
    for st in session.stations:
        det = detect_grid(st.image, board)
        if not det.found:
            found = False
            break
        for m in LIFTS:
            out[f"centres_{m}"].append(lift_centres(st.cloud, det.centres_px, method=m).points)
        cv_px = opencv_centres(st.image, board, det.centres_px)
        out["centres_cv_bilinear"].append(lift_centres(st.cloud, cv_px, method="bilinear").points)
    touches = touch_observations(board, session.touches)
    res = {
        "found": np.array(found),
        "tcps": np.array([s.tcp for s in session.stations]),
        "true_centres": np.array([t["true_centres_cam"] for t in truth["stations"]]),
        "touch_index": np.array([t.index for t in touches]),
        "touch_base": np.array([t.base for t in touches]),
        "touch_label": np.array([t.label for t in touches]),
        "cam2tool": np.array(truth["cam2tool"]),
        "true_sigma": np.array([cfg.robot_repeatability_mm, cfg.touch_noise_mm]),
        "render_cpu_s": np.array(time.process_time() - c0),
    }
    for m in (*LIFTS, "cv_bilinear"):
        res[f"centres_{m}"] = np.array(out[f"centres_{m}"]) if found else np.zeros(0)
    if path is not None:
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **res)
        tmp.replace(path)
    return res


def opencv_centres(image, board, ours):
    """``cv2.findCirclesGrid``'s blob centres (N, 2) px in our board order; NaN if not found.

    OpenCV's own order is not trusted (calib_core.detect, step 3): each of its points is
    matched to the nearest of our centres (within 2 px).
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    ok, found = cv2.findCirclesGrid(gray, board.pattern_size,
                                    flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
    out = np.full((board.count, 2), np.nan)
    if not ok or found is None:
        return out
    pts = np.asarray(found, dtype=float).reshape(-1, 2)
    d = np.linalg.norm(ours[:, None, :] - pts[None, :, :], axis=2)
    j = d.argmin(axis=1)
    near = d[np.arange(len(ours)), j] < 2.0
    out[near] = pts[j[near]]
    return out


def stations_of(obs, centres):
    names = [f"S{i}" for i in range(len(obs["tcps"]))]
    return [StationObservation(n, t, c) for n, t, c in zip(names, obs["tcps"], centres,
                                                             strict=True)]


def touches_of(obs, gross=False):
    out = []
    for k, b, lab in zip(obs["touch_index"], obs["touch_base"], obs["touch_label"], strict=True):
        b = b + GROSS if gross and str(lab) == "D" else b
        out.append(TouchObservation(int(k), b, str(lab)))
    return out


# ------------------------------------------------------------------------------ solving
def configs(obs, plan):
    """(row name, lift or 'oracle', method, NoiseModel) of every row for one session."""
    rows = [("default", "plane", "lsq", NoiseModel())]
    for r in ROBOT_PRIORS:
        for t in TOUCH_PRIORS:
            rows.append((f"prior r{r:g}/t{t:g}", "plane", "lsq", NoiseModel(r, t)))
    rows.append(("fixed prior", "plane", "lsq", NoiseModel(estimate=False)))
    rows.append(("lsq+bilinear", "bilinear", "lsq", NoiseModel()))
    if plan == "paper":
        rows.append(("paper+bilinear", "bilinear", "paper", None))
        rows.append(("paper, OpenCV centres", "cv_bilinear", "paper", None))
    rob, tou = (float(x) for x in obs["true_sigma"])
    # the oracle's gap split in two (each told one half of the truth; diagnostics, not results)
    rows.append(("true centres, σ estimated", "oracle", "lsq", NoiseModel()))
    rows.append(("true σ, detected centres", "plane", "lsq", NoiseModel(rob, tou, estimate=False)))
    rows.append(("oracle", "oracle", "lsq", NoiseModel(rob, tou, estimate=False)))
    return rows


def evaluate(obs, plan):
    """Row name → (rot err deg, T err mm, |z_T| (3,), |z_R|-ish, noise dict, cpu s) or None."""
    X = obs["cam2tool"]
    touches = touches_of(obs)
    out = {}
    for name, lift, method, noise in configs(obs, plan):
        centres = obs["true_centres"] if lift == "oracle" else obs[f"centres_{lift}"]
        st = stations_of(obs, centres)
        c0 = time.process_time()
        try:
            r = solve(st, touches, method=method, noise=noise)
        except CalibError as e:
            out[name] = ("refused", getattr(e, "code", "error"))
            continue
        cpu = time.process_time() - c0
        rot = rotation_angle_deg(nearest_rotation(r.R), X[:3, :3])
        dT = r.T - X[:3, 3]
        z = np.abs(dT) / r.translation_sigma_mm
        out[name] = (rot, float(np.linalg.norm(dT)), z, r.noise, cpu)
        if name == "default":
            try:
                g = solve(st, touches_of(obs, gross=True), method=method, noise=noise)
                out["gross"] = float(np.linalg.norm(g.T - r.T)), float(
                    np.linalg.norm(g.T - X[:3, 3]))
            except CalibError:
                out["gross"] = (np.nan, np.nan)
    return out


# ------------------------------------------------------------------------------ tables
def _ok(v):
    return [x for x in v if x is not None and x[0] != "refused"]


def plan_table(results, plan, noise, n):
    rows = defaultdict(list)
    for ev in results:
        for k, v in ev.items():
            rows[k].append(v)
    orc = np.median([x[:2] for x in _ok(rows["oracle"])], axis=0)
    print(f"\n### {plan} plan, noise ×{noise:g} ({n} seeds; medians, p90 in brackets)\n")
    print("| row | rotation err (deg) | translation err (mm) | ÷ oracle (rot / transl.) "
          "| T within 2σ | refused |")
    print("|---|---|---|---|---|---|")
    worst = None
    for name in rows:
        if name == "gross":
            continue
        ok = _ok(rows[name])
        refused = len(rows[name]) - len(ok)
        if not ok:
            print(f"| {name} | – | – | – | – | {refused} |")
            continue
        a = np.array([x[:2] for x in ok])
        med, p90 = np.median(a, axis=0), np.percentile(a, 90, axis=0)
        ratio = med / orc
        z = np.concatenate([x[2] for x in ok])
        cov = np.mean(z < 2) if np.isfinite(z).any() else np.nan  # paper: no σ
        cov_s = "–" if not np.isfinite(cov) else f"{cov:.0%}"
        print(f"| {name} | {med[0]:.4f} [{p90[0]:.4f}] | {med[1]:.4f} [{p90[1]:.4f}] | "
              f"{ratio[0]:.2f} / {ratio[1]:.2f} | {cov_s} | {refused} |")
        if name.startswith("prior"):
            m = max(ratio)
            if worst is None or m > worst[1]:
                worst = (name, m, ratio)
    return rows, orc, worst


def noise_table(rows, obs_list):
    print("\n#### Noise the default row estimated (median over seeds; truth from the simulator)\n")
    print("| component | estimated (median) | truth | estimated in | setting |")
    print("|---|---|---|---|---|")
    ok = [(x, o) for x, o in zip(rows["default"], obs_list, strict=True)
          if x is not None and x[0] != "refused"]
    for comp, idx, setting in (("robot", 0, 0.01), ("touch", 1, 0.02), ("camera", None, None)):
        est = [x[3][f"{comp}_mm"] for x, _ in ok]
        n_est = sum(x[3]["source"][comp] == "estimated" for x, _ in ok)
        truth = "–" if idx is None else f"{np.median([o['true_sigma'][idx] for _, o in ok]):.3f}"
        set_s = "–" if setting is None else f"{setting:g}"
        print(f"| {comp} | {np.median(est):.4f} mm | {truth} | {n_est}/{len(ok)} seeds "
              f"| {set_s} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realism", choices=["ideal", "real"], default="real")
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--noise", type=float, nargs="+", default=[1.0, 3.0])
    ap.add_argument("--jobs", type=int, default=1, help="render processes")
    ap.add_argument("--cache", default=None,
                    help="cache folder (default: in the temp dir); a subfolder per code version")
    ap.add_argument("--no-cache", action="store_true")
    ap.add_argument("--cache-key", default=None, help="re-table the cached sessions of an "
                    "earlier code version (default: this code's key)")
    ap.add_argument("--cached-only", action="store_true",
                    help="use only the sessions already in the cache (the tables say how many)")
    args = ap.parse_args(argv)
    cache = None
    if not args.no_cache:
        # keyed by the source of the simulator, detector and lift: never mix their versions
        cache = Path(args.cache or Path(tempfile.gettempdir()) / "gantrycal-acc") / (
            args.cache_key or _cache_key())
        cache.mkdir(parents=True, exist_ok=True)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    cases = [(plan, noise) for noise in args.noise
             for plan in (("paper", "recommended") if noise == 1.0 else ("paper",))]
    # seed-major order: stopped early (--cached-only later), every case has as many seeds
    tasks = [(args.realism, noise, plan, s, str(cache) if cache else None)
             for s in seeds for plan, noise in cases]
    if args.cached_only and cache:
        tasks = [t for t in tasks
                 if (cache / f"{t[0]}-n{t[1]:g}-{t[2]}-{t[3]}.npz").exists()]
    t0 = time.time()
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            obs = list(ex.map(render, tasks, chunksize=2))
    else:
        obs = [render(t) for t in tasks]
    print(f"# rendered/loaded {len(tasks)} sessions in {time.time() - t0:.0f} s", file=sys.stderr)
    by_case = defaultdict(list)
    for t, o in zip(tasks, obs, strict=True):
        by_case[(t[2], t[1])].append(o)
    cmd = (f"python benchmarks/accuracy.py --realism {args.realism} --seeds {args.seeds} "
           f"--noise {' '.join(f'{x:g}' for x in args.noise)}")
    print(f"## Accuracy benchmark: `{cmd}`")
    summary = []
    cpu = defaultdict(list)
    for (plan, noise), ol in by_case.items():
        ol = [o for o in ol if bool(o["found"])]
        results = [evaluate(o, plan) for o in ol]
        rows, orc, worst = plan_table(results, plan, noise, len(ol))
        if noise == 1.0:
            noise_table(rows, ol)
        g = np.array([x for x in rows["gross"] if np.all(np.isfinite(x))])
        if len(g):
            print(f"\nOne 1 mm gross touch error (D, +Y), default row: ΔT vs clean median "
                  f"{np.median(g[:, 0]):.4f} mm, max {g[:, 0].max():.4f} mm")
        for name in ("default", "oracle"):
            cpu[(plan, name)] += [x[4] for x in _ok(rows[name])]
        d = np.median([x[:2] for x in _ok(rows["default"])], axis=0)
        line = (f"- {plan} plan ×{noise:g}: default ÷ oracle = {d[0] / orc[0]:.2f} (rotation), "
                f"{d[1] / orc[1]:.2f} (translation)")
        if worst:
            line += (f"; worst mismatched prior {worst[0]}: {worst[2][0]:.2f} / "
                     f"{worst[2][1]:.2f}")
        pb = _ok(rows.get("paper+bilinear", []))
        if pb:
            p = np.median([x[:2] for x in pb], axis=0)
            line += (f"; paper+bilinear ÷ default = {p[0] / d[0]:.2f} (rotation), "
                     f"{p[1] / d[1]:.2f} (translation)")
        pc = _ok(rows.get("paper, OpenCV centres", []))
        if pc:
            p = np.median([x[:2] for x in pc], axis=0)
            line += (f"; paper with OpenCV centres ÷ default = {p[0] / d[0]:.2f} (rotation), "
                     f"{p[1] / d[1]:.2f} (translation)")
        summary.append(line)
    print("\n### Targets (defaults within 1.15× of the oracle with every prior; paper+bilinear "
          "≥ 1.5× worse than the default at ×3)\n")
    print("\n".join(summary))
    print("\n### Solve CPU time (time.process_time, median ms)\n")
    print("| plan | row | ms | n |")
    print("|---|---|---|---|")
    for (plan, name), v in cpu.items():
        print(f"| {plan} | {name} | {np.median(v) * 1e3:.1f} | {len(v)} |")
    rc = [float(o["render_cpu_s"]) for o in obs]
    print(f"\n(render CPU of uncached sessions is not counted; total wall time "
          f"{time.time() - t0:.0f} s; mean render CPU per session {np.mean(rc):.1f} s)")


if __name__ == "__main__":
    main()
