"""``gantrycal simulate OUT``: write a simulated session bundle with its ground truth."""

from __future__ import annotations

from calib_core.errors import CalibError

from .say import say


def add_parser(sub) -> None:
    from calib_core.plan import PLANS
    from calib_core.simulate import MISTAKES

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
    m.add_argument("--plan", choices=PLANS, default="paper")
    m.add_argument("--step", type=float, default=None, help="station move length, mm")
    m.add_argument("--squareness", type=float, default=0.0, help="gantry Y out of square, deg")
    m.add_argument("--sensor-scale", type=float, default=0.0, help="cloud scale error, ppm")
    m.add_argument("--mistake", choices=list(MISTAKES), default=None,
                   help="simulate an operator's gross protocol mistake")
    m.add_argument("--axis-scale", type=float, nargs=3, default=(0.0, 0.0, 0.0),
                   metavar=("X", "Y", "Z"), help="gantry axis scale errors, ppm")
    m.set_defaults(run=run)


def _parse_gross(values) -> dict:
    """``--gross-touch D:0,1,0`` values → {corner: (dx, dy, dz) mm}."""
    out = {}
    for v in values or []:
        try:
            corner, vec = v.split(":")
            out[corner.upper()] = tuple(float(x) for x in vec.split(","))
        except ValueError:
            raise CalibError(message_code="cli_gross_touch_bad", params={"value": repr(v)},
                             hint_code="cli_hint_gross_touch") from None
    return out


def run(args) -> int:
    from calib_core.formats import write_bundle
    from calib_core.plan import paper_plan, recommended_plan
    from calib_core.simulate import rig_config, simulate_session
    from calib_core.verify import DEFAULT_TOLERANCE_MM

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
    print(say("cli_simulate_wrote", path=str(out), n=str(len(session.stations)),
              m=str(len(session.verification_stations)), seed=str(args.seed)))
    return 0
