"""Error budget at ``realism="real"``: which noise source drives each method's error.

Each seed's paper-plan session (3 stations, 4 corner touches) is rendered with the robot and
touch noise switched off and the camera-side noise in one of these variants (all at camera
noise ×``--camera-noise``, the factor ``benchmarks/accuracy.py --noise`` applies to every
figure):

- ``true``: the true camera-frame centres (no camera error at all);
- ``systematic``: a render with image noise, depth noise and the depth error field at 0: what
  is left is the rig's systematic part (lens distortion only the renderer knows, vignetting,
  gradient, blur, tilt, holes, the specular spot, 4×4 point-sampled edges);
- ``image``: systematic + image noise (→ centre detection scatter);
- ``depth``: systematic + depth noise ∝ z² + the smooth depth error field;
- ``camera``: all of it (what ``accuracy.py`` renders).

Robot and touch noise are then added to the observations (reported TCP = actual + N(0, σ_r),
reported touch = true + N(0, σ_t), same draws for every method of a seed), which is the
simulator's own model (``SimRig.capture`` / ``SimRig.touch``). Rows: one source alone, then all
together; columns: the median rotation (deg) and translation (mm) error of the default
(``lsq`` + ``plane``, solver defaults), ``paper`` + ``bilinear``, their ratio, and the oracle
(``lsq`` on the true centres told the true robot and touch σ: the floor of that noise mix).
A second table scans the touch σ (the other figures at ×``--camera-noise``) for the noise mix
at which ``paper``+``bilinear`` is 1.5× worse than the default.

Usage: python benchmarks/error_budget.py [--seeds 40] [--camera-noise 3] [--draws 5] [--jobs 2]
Nothing of the truth reaches the default or the paper rows (same solver calls as a session).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import pickle
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib_core.detect import detect_grid  # noqa: E402
from calib_core.errors import CalibError  # noqa: E402
from calib_core.lift import lift_centres  # noqa: E402
from calib_core.pipeline import touch_observations  # noqa: E402
from calib_core.simulate import REAL_FIXED, rig_config, simulate_session  # noqa: E402
from calib_core.solve import (  # noqa: E402
    NoiseModel,
    StationObservation,
    TouchObservation,
    solve,
)
from calib_core.transforms import nearest_rotation, rotation_angle_deg  # noqa: E402

VARIANTS = {
    "systematic": {"image_noise": 0.0, "depth_noise_mm": 0.0, "depth_field_mm": 0.0},
    "image": {"depth_noise_mm": 0.0, "depth_field_mm": 0.0},
    "depth": {"image_noise": 0.0},
    "camera": {},
}
ROBOT_MM = REAL_FIXED["robot_repeatability_mm"]
TOUCH_MM = REAL_FIXED["touch_noise_mm"]


def render(task):
    """(seed, camera noise factor, variant, cache dir) → observations, no robot/touch noise."""
    seed, k, variant, cache = task
    path = Path(cache) / f"budget-{variant}-n{k:g}-{seed}.pkl" if cache else None
    if path is not None and path.exists():
        return pickle.loads(path.read_bytes())
    out = _render(seed, k, variant)
    if path is not None:
        path.write_bytes(pickle.dumps(out))
    return out


def _render(seed, k, variant):
    cfg = rig_config("real", seed=seed, noise=k, robot_repeatability_mm=0.0,
                     touch_noise_mm=0.0, **VARIANTS[variant])
    session, truth = simulate_session(seed, config=cfg, verification=False)
    cen = {"plane": [], "bilinear": []}
    for st in session.stations:
        det = detect_grid(st.image, session.board)
        if not det.found:
            return None
        for m in cen:
            cen[m].append(lift_centres(st.cloud, det.centres_px, method=m).points)
    touches = touch_observations(session.board, session.touches)
    return {
        "tcps": np.array([s.tcp for s in session.stations]),
        "true": np.array([t["true_centres_cam"] for t in truth["stations"]]),
        "plane": np.array(cen["plane"]),
        "bilinear": np.array(cen["bilinear"]),
        "touch_index": [t.index for t in touches],
        "touch_label": [t.label for t in touches],
        "touch_base": np.array([t.base for t in touches]),
        "cam2tool": np.array(truth["cam2tool"]),
    }


def errors(obs, centres, robot_mm, touch_mm, seed, method, noise=None, draw=0):
    """(rotation deg, translation mm) of one solve with robot/touch noise added (seeded)."""
    rng = np.random.default_rng([seed, draw, 0xB0D6E7])
    d_tcp = rng.standard_normal(obs["tcps"].shape) * robot_mm
    d_touch = rng.standard_normal(obs["touch_base"].shape) * touch_mm
    st = [StationObservation(f"S{i}", t, c)
          for i, (t, c) in enumerate(zip(obs["tcps"] + d_tcp, centres, strict=True))]
    to = [TouchObservation(int(k), b, str(lab)) for k, b, lab in
          zip(obs["touch_index"], obs["touch_base"] + d_touch, obs["touch_label"], strict=True)]
    try:
        r = solve(st, to, method=method, noise=noise)
    except CalibError:
        return (np.nan, np.nan)
    X = obs["cam2tool"]
    return (rotation_angle_deg(nearest_rotation(r.R), X[:3, :3]),
            float(np.linalg.norm(r.T - X[:3, 3])))


def row(sessions, variant, robot_mm, touch_mm, draws=1):
    """Medians over seeds × draws: default rot, T; paper+bilinear rot, T; oracle rot, T."""
    out = []
    for (seed, by_var), draw in itertools.product(sessions.items(), range(draws)):
        obs = by_var.get(variant if variant != "true" else "camera")
        if obs is None:
            continue
        plane = obs["true"] if variant == "true" else obs["plane"]
        bil = obs["true"] if variant == "true" else obs["bilinear"]
        d = errors(obs, plane, robot_mm, touch_mm, seed, "lsq", draw=draw)
        p = errors(obs, bil, robot_mm, touch_mm, seed, "paper", draw=draw)
        # the floor: true centres, told the true σ (1 µm where a source is off: σ ≥ the floor)
        o = errors(obs, obs["true"], robot_mm, touch_mm, seed, "lsq",
                   NoiseModel(max(robot_mm, 1e-3), max(touch_mm, 1e-3), estimate=False),
                   draw=draw)
        out.append(d + p + o)
    a = np.array(out)
    return np.nanmedian(a, axis=0), len(a)


def fmt(med):
    d_r, d_t, p_r, p_t, o_r, o_t = med
    return (f"{d_r:.4f} | {d_t:.4f} | {p_r:.4f} | {p_t:.4f} | "
            f"{p_r / d_r:.2f} / {p_t / d_t:.2f} | {o_r:.4f} / {o_t:.4f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--camera-noise", type=float, default=3.0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--draws", type=int, default=5,
                    help="robot/touch noise draws per rendered session")
    ap.add_argument("--cache", default=None, help="cache folder (default: in the temp dir)")
    ap.add_argument("--cache-key", default=None, help="re-table the cached sessions of an "
                    "earlier code version (default: this code's key)")
    ap.add_argument("--cached-only", action="store_true",
                    help="use only the sessions already in the cache (the table says how many)")
    args = ap.parse_args(argv)
    k = args.camera_noise
    t0 = time.time()
    h = hashlib.sha256()
    for f in ("simulate.py", "detect.py", "lift.py", "board.py"):
        h.update((ROOT / "calib_core" / f).read_bytes())
    cache = Path(args.cache or Path(tempfile.gettempdir()) / "gantrycal-budget") / (
        args.cache_key or h.hexdigest()[:12])
    cache.mkdir(parents=True, exist_ok=True)
    tasks = [(s, k, v, str(cache)) for s in range(args.seeds) for v in VARIANTS]
    if args.cached_only:  # whole seeds only: every row over the same sessions
        tasks = [t for t in tasks if all(
            (cache / f"budget-{v}-n{k:g}-{t[0]}.pkl").exists() for v in VARIANTS)]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            obs = list(ex.map(render, tasks, chunksize=2))
    else:
        obs = [render(t) for t in tasks]
    sessions: dict[int, dict] = {}
    for (s, _, v, _), o in zip(tasks, obs, strict=True):
        if o is not None:
            sessions.setdefault(s, {})[v] = o
    print(f"# rendered {len(tasks)} sessions in {time.time() - t0:.0f} s", file=sys.stderr)
    rob, tou = ROBOT_MM * k, TOUCH_MM * k
    print(f"## Error budget: `python benchmarks/error_budget.py --seeds {args.seeds} "
          f"--camera-noise {k:g} --draws {args.draws}`\n")
    print(f"paper plan, `real` rig, noise ×{k:g} (robot σ {rob:g} mm, touch σ {tou:g} mm, "
          f"camera-side figures ×{k:g}); medians over {len(sessions)} seeds × "
          f"{args.draws} robot/touch noise draws\n")
    print("| source(s) | default rot (deg) | default T (mm) | paper+bilinear rot (deg) | "
          "paper+bilinear T (mm) | paper ÷ default (rot / T) | oracle rot / T |")
    print("|---|---|---|---|---|---|---|")
    lines = [
        ("touch only", "true", 0.0, tou),
        ("robot only", "true", rob, 0.0),
        ("camera systematic only (lens, light, holes, specular)", "systematic", 0.0, 0.0),
        ("camera systematic + image noise", "image", 0.0, 0.0),
        ("camera systematic + depth noise/field", "depth", 0.0, 0.0),
        ("camera, all", "camera", 0.0, 0.0),
        ("robot + touch (true centres)", "true", rob, tou),
        ("all (as accuracy.py)", "camera", rob, tou),
    ]
    for name, var, r, t in lines:
        med, n = row(sessions, var, r, t, args.draws)
        print(f"| {name} | {fmt(med)} |")
    print(f"\n### The same, touch σ scanned (robot σ {rob:g} mm, camera ×{k:g})\n")
    print("| touch σ (mm) | default rot | default T | paper rot | paper T | paper ÷ default "
          "| oracle rot / T |")
    print("|---|---|---|---|---|---|---|")
    for t in (0.0, 0.01, 0.02, 0.03, 0.045, 0.06, tou):
        med, _ = row(sessions, "camera", rob, t, args.draws)
        print(f"| {t:g} | {fmt(med)} |")
    print(f"\n(total wall time {time.time() - t0:.0f} s)", file=sys.stderr)


if __name__ == "__main__":
    main()
