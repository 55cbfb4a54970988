"""Write tests/core/step2_reference.json: what step 2 before the solve says on fixed inputs.

The reference that tests/core/test_step2_reference.py holds the protocol checks, the systematic
errors, the consistency analysis and the whole of :func:`calib_core.pipeline.solve_analyses` to:
written by the code *before* the step-2 speed work of issue 10 point 5 (commit message says
which), so a faster step 2 must give the same findings and numbers. Regenerate only for a change
that is meant to alter results, and say so in the commit:
``python tests/core/make_step2_reference.py``.

Base cases: rendered ``real`` sessions of benchmarks/solve_time.py (seeds 0–3; 3, 5, 14 and 14
stations, the last with a mismatched prior) and one exact-model synthetic session of 50
stations. Each base case is also run as variants with a gross mistake made in it
(:func:`variants`): clouds in metres, stations that saw another station's move, a recorded move
with the wrong sign, two TCPs swapped.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from calib_core.board import Board  # noqa: E402
from calib_core.consistency import analyse  # noqa: E402
from calib_core.detect import Detection  # noqa: E402
from calib_core.diagnostics import board_rigidity  # noqa: E402
from calib_core.errors import CalibError  # noqa: E402
from calib_core.options import SolveOptions  # noqa: E402
from calib_core.pipeline import StationAnalysis, solve_analyses  # noqa: E402
from calib_core.session import Session, Touch  # noqa: E402
from calib_core.solve import NoiseModel, StationObservation, TouchObservation  # noqa: E402
from calib_core.systematics import (  # noqa: E402
    check_move_signs,
    check_protocol,
    estimate_systematics,
)

OUT = Path(__file__).with_name("step2_reference.json")
#: step 2 with default options on every variant, with both corrections on the clean one
OPTIONS = {"default": {}, "corrected": {"correct_sensor_scale": True, "correct_axes": True}}


def jsonable(x):
    """Numbers, arrays and dataclass-free containers as JSON (NaN/inf as strings)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        v = float(x)
        return v if math.isfinite(v) else repr(v)
    return x


def _error(e: CalibError) -> dict:
    return jsonable({"error": type(e).__name__, **e.to_dict()})


def _run(fn):
    try:
        return jsonable(fn())
    except CalibError as e:
        return _error(e)


def inputs_to_case(case: dict):
    board = Board(**case["board"])
    stations = [StationObservation(f"S{i}", np.array(t, float), np.array(c, dtype=float))
                for i, (t, c) in enumerate(zip(case["tcps"], case["centres"], strict=True))]
    touches = [TouchObservation(k, np.array(b, float), lab) for k, b, lab in case["touches"]]
    noise = NoiseModel(**case["noise"]) if case["noise"] else NoiseModel()
    return board, stations, touches, noise


def variants(stations: list[StationObservation]) -> dict[str, list[StationObservation]]:
    """The base stations and copies with one gross mistake each (names say which)."""
    n = len(stations)

    def with_(i, *, tcp=None, centres=None, out=None):
        out = list(stations) if out is None else out
        s = out[i]
        out[i] = StationObservation(s.name, s.tcp if tcp is None else tcp,
                                    s.centres_cam if centres is None else centres)
        return out

    v = {"clean": list(stations)}
    v["cloud_in_metres"] = [StationObservation(s.name, s.tcp, s.centres_cam * 1e-3)
                            for s in stations]
    same = list(stations)  # later stations saw the PX move although the robot says otherwise
    for j in range(2, n, 3):
        same = with_(j, centres=stations[1].centres_cam, out=same)
    v["saw_px_move"] = same
    j = min(2, n - 1)
    v["move_sign_flipped"] = with_(j, tcp=2 * stations[0].tcp - stations[j].tcp)
    v["tcps_swapped"] = with_(2, tcp=stations[1].tcp, out=with_(1, tcp=stations[2].tcp))
    return v


def _analyses(board: Board, stations: list[StationObservation]) -> list[StationAnalysis]:
    """Step-1 results as solve_analyses gets them (detection stands in: found, no pixels)."""
    out = []
    for s in stations:
        det = Detection(True, np.zeros((board.count, 2)))
        out.append(StationAnalysis(s.name, s.tcp, det, s.centres_cam, "plane", 1.0, [],
                                   board_rigidity(s.centres_cam, board)))
    return out


def _session(board, touches, noise_spec) -> Session:
    meta = {}
    if noise_spec:
        meta = {"robot_repeatability_mm": noise_spec.get("robot_mm"),
                "touch_sigma_mm": noise_spec.get("touch_mm")}
    s = Session(board=board, meta=meta)
    s.touches = [Touch(t.base, board.row_col(t.index), t.label) for t in touches]
    return s


def _step2(session, analyses, options):
    result, systematics = solve_analyses(session, analyses, SolveOptions(**options))
    return {
        "cam2tool": result.cam2tool,
        "options": result.options,
        "diagnostics": [[d.code, d.severity, d.value, d.extra.get("message_code"),
                         d.extra.get("params")] for d in result.diagnostics],
        "systematics": systematics.to_dict(),
    }


def outputs(case: dict) -> dict:
    """Every variant's protocol, sign, systematics, consistency and step-2 outputs."""
    board, stations, touches, noise = inputs_to_case(case)
    session = _session(board, touches, case["noise"])
    out = {}
    for name, st in variants(stations).items():
        an = _analyses(board, st)
        out[name] = {
            "check_protocol": _run(lambda st=st: check_protocol(st)),
            "check_move_signs": _run(lambda st=st: check_move_signs(st)),
            "systematics": _run(lambda st=st: estimate_systematics(
                st, board, robot_sigma_mm=noise.robot_mm).to_dict()),
            "consistency": _run(lambda st=st: analyse(board, touches, st,
                                                      noise=noise).to_dict()),
            **{f"step2_{k}": _run(lambda an=an, o=o: _step2(session, an, o))
               for k, o in OPTIONS.items() if k == "default" or name == "clean"},
        }
    return out


def case_inputs(board, stations, touches, noise) -> dict:
    return {
        "board": dataclasses.asdict(board),
        "noise": noise,
        "tcps": [s.tcp.tolist() for s in stations],  # centres rounded to 1 nm: smaller file
        "centres": [[[None if not np.isfinite(v) else round(float(v), 6) for v in p]
                     for p in s.centres_cam] for s in stations],
        "touches": [[t.index, t.base.tolist(), t.label] for t in touches],
    }


def main() -> None:
    import solve_time  # benchmarks/solve_time.py: rendered sessions, cached

    from calib_core.pipeline import touch_observations

    cache = Path(solve_time.tempfile.gettempdir()) / "gantrycal-solve-time" / \
        solve_time._cache_key()
    cache.mkdir(parents=True, exist_ok=True)
    cases = []
    for seed, n, noise in ((0, 3, None), (1, 5, None), (2, 14, None),
                           (3, 14, {"robot_mm": 0.002, "touch_mm": 0.1})):
        session, analyses = solve_time.render((seed, 14, str(cache)))
        st = [a.observation() for a in analyses[:n]]
        tc = touch_observations(session.board, session.touches)
        cases.append({"name": f"real seed {seed}, {n} stations, noise {noise}",
                      **case_inputs(session.board, st, tc, noise)})
    st, tc = solve_time.synthetic(50, 4)
    cases.append({"name": "synthetic seed 4, 50 stations",
                  **case_inputs(Board(), st, tc, None)})
    for case in cases:
        case["outputs"] = outputs(case)
    OUT.write_text(json.dumps(cases) + "\n")
    print(f"wrote {len(cases)} cases to {OUT} ({OUT.stat().st_size // 1024} kB)")


if __name__ == "__main__":
    main()
