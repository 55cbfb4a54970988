"""``gantrycal solve BUNDLE``: solve a session bundle, print the table (or ``--json``).

Also the solve options as arguments (:func:`add_solve_arguments`), shared with ``export`` and
``report``: the method and lift choices are the core's (:data:`calib_core.options.METHODS`,
:data:`~calib_core.options.LIFTS`), never retyped here.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from calib_core import __version__
from calib_core.options import LIFTS, METHODS, SolveOptions

from .errors import EXIT_VERIFICATION_FAILED

MAX_FIXES = 3  # --apply-fix: one mistake at a time, a few at most


def add_solve_arguments(p) -> None:
    """The solve options (:class:`~calib_core.options.SolveOptions`) as arguments."""
    p.add_argument("--method", choices=METHODS, default=METHODS[0])
    p.add_argument("--lift", choices=LIFTS, default=LIFTS[0])
    p.add_argument("--correct-sensor-scale", action="store_true",
                   help="divide the clouds by the sensor scale measured against the board")
    p.add_argument("--fit-board", action="store_true",
                   help="replace lifted centres by the rigid board model fitted per station")
    p.add_argument("--correct-axes", action="store_true",
                   help="map TCPs and touches through the estimated gantry axis matrix (XY)")


def solve_options_from_args(args) -> SolveOptions:
    """:class:`SolveOptions` of arguments added by :func:`add_solve_arguments`."""
    return SolveOptions(method=args.method, lift=args.lift,
                        correct_sensor_scale=args.correct_sensor_scale,
                        correct_axes=args.correct_axes, fit_board=args.fit_board)


def add_parser(sub) -> None:
    s = sub.add_parser("solve", help="solve a session bundle (folder or .zip)")
    s.add_argument("path")
    add_solve_arguments(s)
    s.add_argument("--tolerance", type=float, default=None, help="verification tolerance, mm")
    s.add_argument("--json", action="store_true", help="one JSON object on stdout")
    s.add_argument("--robot-repeatability", type=float, default=None, metavar="MM",
                   help="robot repeatability, 1σ per axis mm (prior; default: the session's "
                   "robot_repeatability_mm or 0.01). Estimated from the data where it can be")
    s.add_argument("--touch-sigma", type=float, default=None, metavar="MM",
                   help="touch accuracy, 1σ per axis mm (prior; default: the session's "
                   "touch_sigma_mm or 0.02). Estimated from the data where it can be")
    s.add_argument("--apply-fix", action="store_true",
                   help="when a gross mistake is named with an unambiguous fix (corner names, "
                   "swapped or sign-flipped TCPs, cloud units, mirrored camera), apply it and "
                   "solve (else exit 2 with the fix printed)")
    s.set_defaults(run=run)


def _fmt_vec(v, digits=4) -> str:
    return "[" + ", ".join(f"{x:+.{digits}f}" for x in v) + "]"


def print_table(outcome, path: str) -> None:
    """The readable result of a solve (cam2tool in mm, 1σ, residuals, verification)."""
    d = outcome.to_dict()
    r = outcome.result
    print(f"gantrycal {__version__} — {path}")
    print(f"method {r.method}, lift {outcome.lift}, stations {', '.join(r.stations_used)}")
    print("\ncam2tool (tool = cam2tool · cam, mm):")
    for row in r.cam2tool:
        print("  " + "  ".join(f"{x:+12.6f}" for x in row))
    q = d["quaternion_wxyz"]
    e = d["euler_deg"]
    corr = r.options.get("corrections")
    if corr:
        print(f"corrections applied: sensor scale {corr['sensor_scale_ppm']:+.0f} ppm, "
              f"gantry axis matrix {np.round(corr['axis_matrix'], 6).tolist()}")
    print(f"quaternion (w, x, y, z): {_fmt_vec(q, 6)}")
    print(f"Euler {e['convention']}: {_fmt_vec(e['angles'], 4)} deg")
    if np.all(np.isfinite(r.rotation_sigma_deg)):
        print(f"1σ rotation (deg, about tool x/y/z): {_fmt_vec(r.rotation_sigma_deg, 4)}")
        print(f"1σ translation (mm): {_fmt_vec(r.translation_sigma_mm, 4)}")
    if r.noise:
        n = r.noise
        print("noise (1σ per axis, mm): " + ", ".join(
            f"{g} {n[f'{g}_mm']:.4f} ({n['source'][g]})" for g in ("camera", "robot", "touch")))
    print("\ntouches (residual = touch − solver's estimate, base mm):")
    for t in r.touch_residuals:
        print(
            f"  {t.label:>8}  {_fmt_vec(t.residual_mm, 3)}  |{t.norm_mm:.3f}|"
            f"  weight {t.weight:.2f}"
        )
    print("\nstations:")
    for s in outcome.stations:
        print(
            f"  {s.name:>4}  tcp {_fmt_vec(s.tcp, 2)}"
            f"  circles {s.circles_found}/{len(s.centres_cam)}"
            f"  valid {s.valid_fraction:.0%}"
        )
        for w in s.warnings:
            print(f"        ! {w}")
    print("\ndiagnostics:")
    for dg in r.diagnostics:
        mark = {"info": " ", "warning": "!", "error": "X"}[dg.severity]
        print(f"  {mark} {dg.message}")
    for tc in outcome.touch_checks:
        if not tc["ok"]:
            print(f"  ! {tc['message']}")
    v = outcome.verification
    if v is not None:
        print(
            f"\nverification (eq. 21, {len(v.points)} points): mean {v.mean_mm:.3f} mm, "
            f"RMS {v.rms_mm:.3f} mm, max {v.max_mm:.3f} mm, tolerance {v.tolerance_mm:.3f} mm → "
            f"{'PASS' if v.passed else 'FAIL'}"
        )
        for p in v.worst(3):
            print(f"  worst: {p.station} {p.label} {_fmt_vec(p.error_mm, 3)} |{p.norm_mm:.3f}|")
    else:
        print("\nverification: none in this session")
    print(f"\ntime: {outcome.timings_ms['total']:.0f} ms "
          f"(solve {outcome.timings_ms['solve']:.1f} ms)")


def run(args) -> int:
    from calib_core.consistency import InconsistentDataError, apply_fix
    from calib_core.formats import read_bundle
    from calib_core.jsonable import jsonable
    from calib_core.pipeline import calibrate

    session = read_bundle(args.path)
    for key, value in (("robot_repeatability_mm", args.robot_repeatability),
                       ("touch_sigma_mm", args.touch_sigma)):
        if value is not None:  # the flag overrides the bundle's setting
            session.meta[key] = value
    options = solve_options_from_args(args)
    applied = []
    while True:
        try:
            outcome = calibrate(session, options=options, tolerance_mm=args.tolerance)
            break
        except InconsistentDataError as e:
            fix = e.fields.get("fix")
            if not (args.apply_fix and fix) or len(applied) >= MAX_FIXES:
                raise
            changes = apply_fix(session, fix)
            applied.append({"code": e.fields.get("mistake"), "action": fix["action"],
                            "label": fix["label"]["message"], "changes": changes})
            if not args.json:
                print(f"fix applied ({e.fields.get('mistake')}): {fix['label']['message']}: "
                      f"{'; '.join(changes)}", file=sys.stderr)
    if args.json:
        d = outcome.to_dict()
        d["warnings"] = d["warnings"] + [w for s in outcome.stations for w in s.warnings]
        d["fixes_applied"] = applied
        print(json.dumps(jsonable(d), allow_nan=False))
    else:
        print_table(outcome, args.path)
        for a in applied:
            print(f"fix applied ({a['code']}): {a['label']}: {'; '.join(a['changes'])}")
    if outcome.verification is not None and not outcome.verification.passed:
        return EXIT_VERIFICATION_FAILED
    return 0
