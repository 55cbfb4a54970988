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
from .say import pad, say, say_item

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


def _noise_group(n: dict, group: str) -> str:
    source = n["source"][group]
    word = say(f"cli_noise_{source}") if source in ("estimated", "prior") else source
    return say("cli_solve_noise_group", group=say(f"cli_noise_{group}"),
               sigma=f"{n[f'{group}_mm']:.4f}", source=word)


def _diagnostic(dg) -> str:
    """A solve diagnostic in the run's language (its catalog code; else its English)."""
    return say_item({"code": dg.extra.get("message_code") or dg.code,
                     "params": dg.extra.get("params") or {}, "message": dg.message})


def print_table(outcome, path: str) -> None:
    """The readable result of a solve (cam2tool in mm, 1σ, residuals, verification), in the
    run's language."""
    d = outcome.to_dict()
    r = outcome.result
    print(say("cli_solve_title", version=__version__, path=path))
    print(say("cli_solve_setup", method=r.method, lift=outcome.lift,
              stations=list(r.stations_used)))
    print("\n" + say("cli_solve_cam2tool"))
    for row in r.cam2tool:
        print("  " + "  ".join(f"{x:+12.6f}" for x in row))
    q = d["quaternion_wxyz"]
    e = d["euler_deg"]
    corr = r.options.get("corrections")
    if corr:
        print(say("cli_solve_corrections", ppm=f"{corr['sensor_scale_ppm']:+.0f}",
                  matrix=str(np.round(corr["axis_matrix"], 6).tolist())))
    print(say("cli_solve_quaternion", q=_fmt_vec(q, 6)))
    print(say("cli_solve_euler", convention=e["convention"], angles=_fmt_vec(e["angles"], 4)))
    if np.all(np.isfinite(r.rotation_sigma_deg)):
        print(say("cli_solve_sigma_rotation", sigma=_fmt_vec(r.rotation_sigma_deg, 4)))
        print(say("cli_solve_sigma_translation", sigma=_fmt_vec(r.translation_sigma_mm, 4)))
    if r.noise:
        print(say("cli_solve_noise", groups=[_noise_group(r.noise, g)
                                             for g in ("camera", "robot", "touch")]))
    print("\n" + say("cli_solve_touches"))
    for t in r.touch_residuals:
        print("  " + say("cli_solve_touch_line", label=pad(t.label, 8, ">"),
                         residual=_fmt_vec(t.residual_mm, 3), norm=f"{t.norm_mm:.3f}",
                         weight=f"{t.weight:.2f}"))
    print("\n" + say("cli_solve_stations"))
    for s in outcome.stations:
        print("  " + say("cli_solve_station_line", name=pad(s.name, 4, ">"),
                         tcp=_fmt_vec(s.tcp, 2), found=str(s.circles_found),
                         expected=str(len(s.centres_cam)), valid=f"{s.valid_fraction:.0%}"))
        for w in s.warning_items or s.warnings:
            print(f"        ! {say_item(w)}")
    print("\n" + say("cli_solve_diagnostics"))
    for dg in r.diagnostics:
        mark = {"info": " ", "warning": "!", "error": "X"}[dg.severity]
        print(f"  {mark} {_diagnostic(dg)}")
    for tc in outcome.touch_check_findings():
        print(f"  ! {say_item(tc)}")
    v = outcome.verification
    if v is not None:
        print("\n" + say("cli_solve_verification", n=str(len(v.points)), mean=f"{v.mean_mm:.3f}",
                         rms=f"{v.rms_mm:.3f}", max=f"{v.max_mm:.3f}",
                         tolerance=f"{v.tolerance_mm:.3f}",
                         verdict=say("cli_pass" if v.passed else "cli_fail")))
        for p in v.worst(3):
            print("  " + say("cli_solve_worst", station=p.station, label=p.label,
                             error=_fmt_vec(p.error_mm, 3), norm=f"{p.norm_mm:.3f}"))
    else:
        print("\n" + say("cli_solve_no_verification"))
    print("\n" + say("cli_solve_time", total=f"{outcome.timings_ms['total']:.0f}",
                     solve=f"{outcome.timings_ms['solve']:.1f}"))


def _fix_applied(applied: dict, label: dict) -> str:
    """The line saying a fix was applied (the changes are the core's English)."""
    return say("cli_fix_applied", mistake=str(applied["code"]), label=say_item(label),
               changes="; ".join(applied["changes"]))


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
    applied, labels = [], []  # labels: the fixes' sentences, for the run's language
    while True:
        try:
            outcome = calibrate(session, options=options, tolerance_mm=args.tolerance)
            break
        except InconsistentDataError as e:
            fix = e.fields.get("fix")
            if not (args.apply_fix and fix) or len(applied) >= MAX_FIXES:
                raise
            changes = apply_fix(session, fix)
            labels.append(fix["label"])
            applied.append({"code": e.fields.get("mistake"), "action": fix["action"],
                            "label": fix["label"]["message"], "changes": changes})
            if not args.json:
                print(_fix_applied(applied[-1], fix["label"]), file=sys.stderr)
    if args.json:
        d = outcome.to_dict()
        d["warnings"] = d["warnings"] + [w for s in outcome.stations for w in s.warnings]
        d["fixes_applied"] = applied
        print(json.dumps(jsonable(d), allow_nan=False))
    else:
        print_table(outcome, args.path)
        for a, label in zip(applied, labels, strict=True):
            print(_fix_applied(a, label))
    if outcome.verification is not None and not outcome.verification.passed:
        return EXIT_VERIFICATION_FAILED
    return 0
