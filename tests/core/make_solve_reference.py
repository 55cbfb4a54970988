"""Write tests/core/solve_reference.json: inputs and ``solve`` results of the code at hand.

The reference that tests/core/test_solve_reference.py holds the solver to (1e-9): it was
written by the solver *before* the speed work of issue 10 (commit message says which), so a
faster solver must give the same numbers. Regenerate only for a change that is meant to alter
results, and say so in the commit: ``python tests/core/make_solve_reference.py``.

Cases: rendered ``real`` sessions of benchmarks/solve_time.py (seeds 0–3; 3, 5 and 14
stations; default noise, the prior used as given, a given camera σ, a 1 mm gross touch error)
and two exact-model synthetic sessions (3 and 25 stations, noisy).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from calib_core.pipeline import touch_observations  # noqa: E402
from calib_core.solve import NoiseModel, StationObservation, TouchObservation, solve  # noqa: E402

OUT = Path(__file__).with_name("solve_reference.json")


def result_dict(r) -> dict:
    """The numbers of a SolveResult the reference pins (mm, deg)."""
    n = r.noise
    return {
        "cam2tool": r.cam2tool.tolist(),
        "rotation_sigma_deg": r.rotation_sigma_deg.tolist(),
        "translation_sigma_mm": r.translation_sigma_mm.tolist(),
        "camera_rms_mm": r.camera_rms_mm,
        "touch_residuals_mm": [t.residual_mm.tolist() for t in r.touch_residuals],
        "touch_weights": [t.weight for t in r.touch_residuals],
        "noise_mm": [n["camera_mm"], n["robot_mm"], n["touch_mm"]],
        "noise_source": [n["source"][g] for g in ("camera", "robot", "touch")],
        "redundancy": [n["redundancy"][g] for g in ("camera", "robot", "touch")],
        "diagnostics": [[d.code, d.value] for d in r.diagnostics],
    }


def case_inputs(stations, touches) -> dict:
    return {
        "tcps": [s.tcp.tolist() for s in stations],  # centres rounded to 1 nm: smaller file
        "centres": [[[None if not np.isfinite(v) else round(float(v), 6) for v in p]
                     for p in s.centres_cam] for s in stations],
        "touches": [[t.index, t.base.tolist(), t.label] for t in touches],
    }


def inputs_to_obs(case: dict):
    stations = [StationObservation(f"S{i}", t, np.array(c, dtype=float))
                for i, (t, c) in enumerate(zip(case["tcps"], case["centres"], strict=True))]
    touches = [TouchObservation(k, np.array(b), lab) for k, b, lab in case["touches"]]
    return stations, touches


def noise_of(spec: dict | None):
    return None if spec is None else NoiseModel(**spec)


def main() -> None:
    import solve_time  # benchmarks/solve_time.py: rendered sessions, cached

    cache = Path(solve_time.tempfile.gettempdir()) / "gantrycal-solve-time" / \
        solve_time._cache_key()
    cache.mkdir(parents=True, exist_ok=True)
    cases = []
    specs = [(0, 3, None, False), (1, 3, None, False), (2, 3, None, False), (3, 3, None, False),
             (0, 14, None, False), (1, 3, {"estimate": False}, False),
             (2, 3, None, True), (3, 5, {"camera_mm": 0.005}, False),
             (1, 14, {"robot_mm": 0.002, "touch_mm": 0.1}, False)]
    for seed, n, noise, gross in specs:
        session, analyses = solve_time.render((seed, 14, str(cache)))
        st = [a.observation() for a in analyses[:n]]
        tc = touch_observations(session.board, session.touches)
        if gross:
            tc = [TouchObservation(t.index, t.base + (t.label == "D") * np.array([0, 1.0, 0]),
                                   t.label) for t in tc]
        cases.append({"name": f"real seed {seed}, {n} stations, noise {noise}, gross {gross}",
                      "noise": noise, **case_inputs(st, tc)})
    for seed, n in ((0, 3), (1, 25)):
        st, tc = solve_time.synthetic(n, seed)
        cases.append({"name": f"synthetic seed {seed}, {n} stations", "noise": None,
                      **case_inputs(st, tc)})
    for case in cases:
        st, tc = inputs_to_obs(case)
        case["result"] = result_dict(solve(st, tc, method="lsq", noise=noise_of(case["noise"])))
    OUT.write_text(json.dumps(cases) + "\n")
    print(f"wrote {len(cases)} cases to {OUT}")


if __name__ == "__main__":
    main()
