"""Core commands of ``gantrycal``: solve, simulate, inspect, board, export, report.

``backend.cli`` adds ``serve`` and delegates everything else here, so the core CLI works
without the web stack (``python -m calib_core ...``). Exit codes (for scripts): 0 ok (solved
and, where the session has verification, PASS); 2 refused (unusable or inconsistent input, also
a gross mistake with a fix that ``--apply-fix`` was not given for); 3 solved but the verification
FAILed. With ``--json`` a refusal is one JSON object on stdout, ``{"error": {"code", "message",
"params", "hint", "problems", ...}}``: the API's error body (backend/errors.py) under "error".
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from . import __version__
from .errors import CalibError
from .jsonable import jsonable
from .options import add_solve_arguments
from .verify import DEFAULT_TOLERANCE_MM

EXIT_BAD_INPUT = 2
EXIT_VERIFICATION_FAILED = 3
MAX_FIXES = 3  # --apply-fix: one mistake at a time, a few at most


def _fmt_vec(v, digits=4) -> str:
    return "[" + ", ".join(f"{x:+.{digits}f}" for x in v) + "]"


def _print_table(outcome, path: str) -> None:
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


def cmd_solve(args) -> int:
    from .consistency import InconsistentDataError, apply_fix
    from .formats import read_bundle
    from .options import solve_options_from_args
    from .pipeline import calibrate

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
        _print_table(outcome, args.path)
        for a in applied:
            print(f"fix applied ({a['code']}): {a['label']}: {'; '.join(a['changes'])}")
    if outcome.verification is not None and not outcome.verification.passed:
        return EXIT_VERIFICATION_FAILED
    return 0


def _parse_gross(values) -> dict:
    out = {}
    for v in values or []:
        try:
            corner, vec = v.split(":")
            out[corner.upper()] = tuple(float(x) for x in vec.split(","))
        except ValueError:
            raise CalibError(
                f"--gross-touch {v!r} is not CORNER:dx,dy,dz", hint="e.g. --gross-touch D:0,1,0"
            ) from None
    return out


def cmd_simulate(args) -> int:
    from .formats import write_bundle
    from .plan import paper_plan, recommended_plan
    from .simulate import rig_config, simulate_session

    extra = {"hole_fraction": args.holes} if args.holes is not None else {}
    cfg = rig_config(
        args.realism,
        seed=args.seed,
        noise=args.noise,
        **extra,
        gross_touch_errors=_parse_gross(args.gross_touch),
        squareness_deg=args.squareness,
        sensor_scale_ppm=args.sensor_scale,
        axis_scale_ppm=tuple(args.axis_scale),
    )
    tcps = None
    if args.plan == "recommended":
        tcps = recommended_plan(cfg.p0_tcp, step_mm=args.step).tcps
    elif args.step:
        tcps = paper_plan(cfg.p0_tcp, step_mm=args.step).tcps
    session, truth = simulate_session(args.seed, config=cfg, station_tcps=tcps,
                                      mistake=args.mistake)
    session.meta.update({"robot_id": "sim-gantry", "camera_id": "sim-camera",
                         "operator": "simulator", "tolerance_mm": DEFAULT_TOLERANCE_MM})
    out = write_bundle(session, args.out, ground_truth=truth)
    print(f"wrote {out} ({len(session.stations)} stations, "
          f"{len(session.verification_stations)} verification stations, seed {args.seed})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .simulate import MISTAKES

    p = argparse.ArgumentParser(
        prog="gantrycal", description="Hand-eye calibration for gantry robots with a 3D camera"
    )
    p.add_argument("--version", action="version", version=f"gantrycal {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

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
    s.set_defaults(func=cmd_solve)

    m = sub.add_parser("simulate", help="write a simulated session bundle with ground truth")
    m.add_argument("out", help="output folder, or a path ending in .zip")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--noise", type=float, default=1.0, help="noise multiplier (1 = default)")
    m.add_argument("--holes", type=float, default=None,
                   help="fraction of board pixels in holes (default 0; 0.01 at --realism real)")
    m.add_argument("--realism", choices=["ideal", "real"], default="ideal",
                   help="ideal: clean rig; real: vignetting, gradient, distortion, blur, depth "
                   "noise ∝ z², holes on dark circles, specular spot, tilts, robot/touch σ "
                   "unlike the solver's prior (none of it in the session meta)")
    m.add_argument("--gross-touch", action="append", metavar="CORNER:dx,dy,dz")
    m.add_argument("--plan", choices=["paper", "recommended"], default="paper")
    m.add_argument("--step", type=float, default=None, help="station move length, mm")
    m.add_argument("--squareness", type=float, default=0.0, help="gantry Y out of square, deg")
    m.add_argument("--sensor-scale", type=float, default=0.0, help="cloud scale error, ppm")
    m.add_argument("--mistake", choices=list(MISTAKES), default=None,
                   help="simulate an operator's gross protocol mistake")
    m.add_argument("--axis-scale", type=float, nargs=3, default=(0.0, 0.0, 0.0),
                   metavar=("X", "Y", "Z"), help="gantry axis scale errors, ppm")
    m.set_defaults(func=cmd_simulate)

    i = sub.add_parser("inspect", help="describe a cloud or image file")
    i.add_argument("rest", nargs=argparse.REMAINDER)
    i.set_defaults(func=lambda a: _delegate("calib_core.formats.inspect", "inspect_main", a.rest))

    for name, fn, helptext in (
        ("export", "export_main", "export a solved session (json, yaml-opencv, csv, ros2, ...)"),
        ("report", "report_main", "write the calibration report (HTML or PDF)"),
        ("board", "board_main", "write the printable board (SVG or PDF)"),
    ):
        e = sub.add_parser(name, help=helptext, add_help=False)
        e.add_argument("rest", nargs=argparse.REMAINDER)
        e.set_defaults(func=lambda a, fn=fn: _delegate("calib_core.commands_export", fn, a.rest))
    return p


def error_body(e: CalibError) -> dict:
    """The API's error body of a core error (always with params, hint and problems)."""
    d = {"code": e.code, "message": e.message, "params": {}, "hint": e.hint, "problems": [],
         **e.fields}
    d["params"] = d.get("params") or {}
    d["problems"] = d.get("problems") or []
    return jsonable(d)


def report_error(e: CalibError, *, as_json: bool = False) -> int:
    """Print a core error: ``error:`` / ``hint:`` lines (bundle problems, the offered fix) on
    stderr, or with ``as_json`` one ``{"error": {...}}`` object on stdout."""
    if as_json:
        print(json.dumps({"error": error_body(e)}))
        return EXIT_BAD_INPUT
    print(f"error: {e.message}", file=sys.stderr)
    if e.hint:
        print(f"hint: {e.hint}", file=sys.stderr)
    for prob in e.fields.get("problems", []) or []:
        print(f"  {prob.get('path', '')}: {prob.get('message', '')}", file=sys.stderr)
    fix = e.fields.get("fix")
    if fix:
        print(f"fix: {fix['label']['message']} — run again with --apply-fix to apply it",
              file=sys.stderr)
    return EXIT_BAD_INPUT


def _delegate(module: str, fn: str, rest: list[str]) -> int:
    import importlib

    mod = importlib.import_module(module)
    return int(getattr(mod, fn)(rest) or 0)


_DELEGATED = {
    "inspect": ("calib_core.formats.inspect", "inspect_main"),
    "export": ("calib_core.commands_export", "export_main"),
    "report": ("calib_core.commands_export", "report_main"),
    "board": ("calib_core.commands_export", "board_main"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in _DELEGATED:  # their own argparse, options may come first
        module, fn = _DELEGATED[argv[0]]
        try:
            return _delegate(module, fn, argv[1:])
        except CalibError as e:
            return report_error(e, as_json="--json" in argv)
    args = build_parser().parse_args(argv)
    as_json = bool(getattr(args, "json", False))
    try:
        return int(args.func(args) or 0)
    except CalibError as e:
        return report_error(e, as_json=as_json)
    except FileNotFoundError as e:
        if as_json:
            return report_error(CalibError(str(e), hint="check the path"), as_json=True)
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
