"""Regenerate sample_sessions/ from the simulator (deterministic by seed).

python scripts/make_samples.py   → sample_sessions/{nominal,gross_touch,hard}/ (+ ground_truth.json)
Clouds are stored as compressed .npz to keep the folder under 60 MB.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from calib_core.formats import write_bundle  # noqa: E402
from calib_core.simulate import RigConfig, SimRig, simulate_session  # noqa: E402

SAMPLES = {
    "nominal": dict(seed=11, config={}, verification_stations=4),
    # the operator mis-touches D by +1 mm in Y during calibration only (paper §4.2's test)
    "gross_touch": dict(seed=12, config={}, verification_stations=1,
                        calibration_gross={"D": (0.0, 1.0, 0.0)}),
    "hard": dict(seed=13, config={"depth_noise_mm": 0.015, "image_noise": 6.0,
                                  "robot_repeatability_mm": 0.02, "touch_noise_mm": 0.04,
                                  "hole_fraction": 0.08}, verification_stations=0),
}


def main() -> None:
    out_root = ROOT / "sample_sessions"
    for name, spec in SAMPLES.items():
        cfg = RigConfig(**spec["config"])
        vt = None if spec["verification_stations"] == 4 else "none"
        if spec["verification_stations"] == 1:
            # one verification station, at the moved board's centred TCP (the sim picks the pose)
            vt = "centred"
        session, truth = _simulate(spec["seed"], cfg, vt)
        for corner, err in spec.get("calibration_gross", {}).items():
            for t in session.touches:
                if t.corner == corner:
                    t.base = t.base + np.asarray(err, dtype=float)
            truth["calibration_gross_touch_errors"] = {corner: list(err)}
        session.meta.update({"robot_id": "sim-gantry-1", "camera_id": "sim-camera-1",
                             "operator": "simulator", "tolerance_mm": 0.2, "sample": name})
        target = out_root / name
        if target.exists():
            shutil.rmtree(target)
        write_bundle(session, target, ground_truth=truth, cloud_format="npz")
        for f in target.rglob("*.npz"):  # re-save compressed (−28 %: noise barely compresses)
            with np.load(f, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            np.savez_compressed(f, **arrays)
        size = sum(p.stat().st_size for p in target.rglob("*") if p.is_file())
        print(f"{name}: {len(session.stations)} + {len(session.verification_stations)} stations, "
              f"{size / 1e6:.1f} MB")


def _simulate(seed, cfg, vt):
    if vt == "none":
        return simulate_session(seed, config=cfg, verification=False)
    if vt is None:
        return simulate_session(seed, config=cfg)
    # same draw order as simulate_session, then keep only the first verification station
    session, truth = simulate_session(seed, config=cfg)
    session.verification_stations = session.verification_stations[:1]
    truth["verification_stations"] = truth["verification_stations"][:1]
    return session, truth


if __name__ == "__main__":
    _ = SimRig  # re-exported for readers of this script
    main()
