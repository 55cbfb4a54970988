"""Detector bias (issue 10, part 2): detected circle centres vs the true image of the centres.

Usage: python benchmarks/detector_bias.py [--seeds 6] [--stations 3] [--only 'realism real']

Each condition renders noise-free captures (no image noise, no depth noise, no robot noise: a
clean sensor, so what is left is bias), detects the grid and compares the centres with the true
image of the circle centre (the projection of the 3D centre through the renderer's lens, what
``detect_grid`` is meant to return; not the centroid of the imaged ellipse). Columns:

- ``mean |e|`` / ``max |e|`` px: per-circle error magnitude, mean and max over all circles;
- ``bias`` px: the length of the mean error vector over the grid of one capture (a common
  shift: what moves the lifted board), mean and max over the captures;
- ``radial ppm``: least-squares k in ``e = k · (p − principal point)`` (outward > 0);
- ``sensor ppm``: the apparent sensor scale (calib_core.systematics, plane lift, board
  similarity fit) on a sensor whose true scale error is ``true ppm``.

Boards are tilted in a random direction by the condition's tilt; seeds vary the direction, the
sub-pixel phase (the start TCP) and the sign of the gradient.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib_core.detect import detect_grid  # noqa: E402
from calib_core.lift import lift_centres  # noqa: E402
from calib_core.simulate import RigConfig, SimRig, centred_board2base, rig_config  # noqa: E402
from calib_core.solve import StationObservation  # noqa: E402
from calib_core.systematics import estimate_systematics  # noqa: E402

CLEAN = dict(
    image_noise=0.0,
    depth_noise_mm=0.0,
    xy_noise_mm=0.0,
    robot_repeatability_mm=0.0,
    touch_noise_mm=0.0,
    blur_px=0.7,
)
VIG = dict(vignetting=0.25, illumination_gradient=0.05)

#: condition → (RigConfig fields, board tilt in degrees)
CONDITIONS: dict[str, tuple[dict, float]] = {
    "flat light, tilt 5°": ({}, 5.0),
    "vignetting 25 % + gradient 5 %, tilt 5°": (VIG, 5.0),
    "vignetting + gradient, tilt 20°": (VIG, 20.0),
    "vignetting + gradient, tilt 35°": (VIG, 35.0),
    "vignetting + gradient, tilt 35°, 4×4 point-sampled": ({**VIG, "supersample": 4}, 35.0),
    "vignetting + gradient, tilt 35°, 8×8 point-sampled": ({**VIG, "supersample": 8}, 35.0),
    "vignetting + gradient, tilt 10°, distortion k1 −0.1": ({**VIG, "k1": -0.1}, 10.0),
    "vignetting + gradient, tilt 10°, sensor +300 ppm": (
        {**VIG, "sensor_scale_ppm": 300.0},
        10.0,
    ),
    "vignetting + gradient, tilt 35°, sensor +300 ppm": ({**VIG, "sensor_scale_ppm": 300.0}, 35.0),
    # the whole --realism real rig (image and depth noise, distortion, holes, specular spot,
    # its own 2–10° tilts): not a clean sensor, so |e| holds noise, not only bias
    "realism real (noisy), sensor 0 ppm": ({"realism": "real"}, 0.0),
    # the same rigs without image and depth noise: distortion, light, holes and the specular
    # spot (light added to print and paper: the circles under it were 0.10–0.16 px off)
    "realism real, no image/depth noise (specular spot)": (
        {"realism": "real", "image_noise": 0.0, "depth_noise_mm": 0.0}, 0.0),
    "realism real (noisy), sensor +300 ppm": ({"realism": "real", "sensor_scale_ppm": 300.0}, 0.0),
}


def condition_config(fields: dict, tilt_deg: float, seed: int) -> RigConfig:
    """A clean rig with ``fields``, the board tilted ``tilt_deg`` in a seed-chosen direction."""
    if fields.get("realism") == "real":
        return rig_config("real", seed=seed, **{k: v for k, v in fields.items() if k != "realism"})
    rng = np.random.default_rng([seed, 10])
    kw = {**CLEAN, **fields}
    if "illumination_gradient" in kw:
        kw["illumination_gradient"] *= float(rng.choice([-1.0, 1.0]))
    kw["p0_tcp"] = np.array([300.0, 200.0, 100.0]) + rng.uniform(-0.5, 0.5, 3)
    cfg = RigConfig(**kw)
    phi = rng.uniform(0.0, 2.0 * np.pi)
    cam_origin = cfg.axis_matrix() @ cfg.p0_tcp + cfg.cam2tool[:3, 3]
    kw["board2base"] = centred_board2base(
        cfg.board, cfg.cam2tool, cam_origin, (tilt_deg * np.cos(phi), tilt_deg * np.sin(phi))
    )
    return RigConfig(**kw)


def measure(fields: dict, tilt_deg: float, seeds, n_stations: int = 3) -> dict:
    """Pooled errors (px) and per-seed scales of one condition."""
    errs, rel, scales = [], [], []
    for seed in seeds:
        cfg = condition_config(fields, tilt_deg, seed)
        rig = SimRig(cfg, seed)
        pp = np.array(cfg.principal_point)
        obs = []
        for k in range(n_stations):
            tcp = cfg.p0_tcp + [(-10.0, 0.0, 0.0), (10.0, 0.0, 0.0), (0.0, 10.0, 0.0)][k % 3]
            cap = rig.capture(tcp)
            det = detect_grid(cap.image, cfg.board)
            if not det.found:
                raise RuntimeError(f"grid not found (seed {seed}, station {k}): {det.reason}")
            errs.append(det.centres_px - cap.true_centres_px)
            rel.append(cap.true_centres_px - pp)
            pts = lift_centres(cap.cloud, det.centres_px, method="plane").points
            obs.append(StationObservation(f"S{k}", tcp, pts))
        scales.append(estimate_systematics(obs, cfg.board).sensor_scale_ppm)
    shifts = np.array([np.hypot(*x.mean(axis=0)) for x in errs])
    e = np.concatenate(errs)
    r = np.concatenate(rel)
    mag = np.hypot(*e.T)
    return {
        "mean_px": float(mag.mean()),
        "max_px": float(mag.max()),
        "bias_px": float(shifts.mean()),
        "bias_max_px": float(shifts.max()),
        "radial_ppm": float(np.sum(e * r) / np.sum(r * r) * 1e6),
        "sensor_ppm": float(np.mean(scales)),
        "sensor_ppm_sd": float(np.std(scales, ddof=1)) if len(scales) > 1 else float("nan"),
        "true_ppm": float(fields.get("sensor_scale_ppm", 0.0)),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--stations", type=int, default=3)
    ap.add_argument("--only", default="", help="run the conditions whose name contains this")
    args = ap.parse_args(argv)
    seeds = range(args.seeds)
    t0 = time.perf_counter()
    print(f"seeds {args.seeds} × {args.stations} captures per condition, clean sensor, blur 0.7 px")
    print()
    print("| condition | mean \\|e\\| px | max \\|e\\| px | bias px mean / max | radial ppm "
          "| true ppm | sensor ppm (sd over seeds) |")
    print("|---|---|---|---|---|---|---|")
    for name, (fields, tilt) in CONDITIONS.items():
        if args.only not in name:
            continue
        m = measure(fields, tilt, seeds, args.stations)
        print(f"| {name} | {m['mean_px']:.4f} | {m['max_px']:.4f} | "
              f"{m['bias_px']:.4f} / {m['bias_max_px']:.4f} | "
              f"{m['radial_ppm']:+.1f} | {m['true_ppm']:+.0f} | "
              f"{m['sensor_ppm']:+.1f} ({m['sensor_ppm_sd']:.1f}) |")
        sys.stdout.flush()
    print()
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
