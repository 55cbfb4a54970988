"""``gantrycal export`` and ``gantrycal report``: a solved session out as a file.

Both read a session bundle (folder or .zip) and either solve it with
:func:`calib_core.pipeline.calibrate` and the same solve options as ``solve``, or, with
``--result FILE``, take the result ``gantrycal solve --json`` wrote (never solving again).
The formats themselves are :mod:`calib_core.exports` and :mod:`calib_core.report`. The files
are dated by the session (:func:`calib_core.formats.bundle_date.bundle_date`: its
``meta.created``, else its files' newest time), never by the clock: the same bundle exports
and reports to the same bytes every run.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from calib_core.errors import InvalidInputError
from calib_core.verify import DEFAULT_TOLERANCE_MM

from .say import say
from .solve import add_solve_arguments, solve_options_from_args


def _add_bundle_arguments(p) -> None:
    p.add_argument("path", help="session bundle: a folder with session.json, or a .zip")
    add_solve_arguments(p)
    p.add_argument("--tolerance", type=float, default=None,
                   help="verification tolerance, mm (default: the session's, else "
                        f"{DEFAULT_TOLERANCE_MM:g})")
    p.add_argument("--result", default=None, metavar="FILE",
                   help="the JSON `gantrycal solve --json` wrote for this bundle: export it "
                   "as solved (the solve options above are then ignored)")


def add_parsers(sub) -> None:
    from calib_core.exports import DEFAULT_CHILD_FRAME, DEFAULT_PARENT_FRAME, EXPORT_FORMATS

    p = sub.add_parser(
        "export", help="export a solved session (json, yaml-opencv, csv, ros2, ...)",
        description="Solve a session bundle and export cam2tool (see docs/exports.md).")
    _add_bundle_arguments(p)
    p.add_argument("--format", required=True, choices=EXPORT_FORMATS)
    p.add_argument("--out", default=None, help="output file (default: stdout)")
    p.add_argument("--parent-frame", default=DEFAULT_PARENT_FRAME, help="ros2: tool frame name")
    p.add_argument("--child-frame", default=DEFAULT_CHILD_FRAME, help="ros2: camera frame name")
    # --lang (every command, cli/main.py): also the comment lines of matrix, ros2, conventions
    p.set_defaults(run=run_export)

    p = sub.add_parser(
        "report", help="write the calibration report (HTML or PDF)",
        description="Solve a session bundle and write the calibration report (HTML or PDF).")
    _add_bundle_arguments(p)
    p.add_argument("--out", required=True, help="report.html or report.pdf")
    # --lang (every command, cli/main.py): also the report's text
    p.set_defaults(run=run_report)


def _read_result(path: str) -> dict:
    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise InvalidInputError(message_code="cli_result_unreadable",
                                params={"path": repr(path), "detail": str(e)},
                                hint_code="cli_hint_result", hint_params=_RESULT_COMMAND,
                                field="result") from None
    if not isinstance(d, dict):
        raise InvalidInputError(message_code="cli_result_not_object",
                                params={"path": repr(path)},
                                hint_code="cli_hint_result", hint_params=_RESULT_COMMAND,
                                field="result")
    return d


_RESULT_COMMAND = {"command": "gantrycal solve BUNDLE --json > FILE"}


def _solve(args, *, analyses: bool = False):
    """(session, outcome): solved with the arguments' options, or read from ``--result``
    (``analyses``: the stations analysed for a report, without solving)."""
    from calib_core.formats import read_bundle
    from calib_core.options import SolveOptions
    from calib_core.outcome import stored_outcome
    from calib_core.pipeline import analyse_stations, calibrate

    session = read_bundle(args.path)
    if args.result is None:
        outcome = calibrate(session, options=solve_options_from_args(args),
                            tolerance_mm=args.tolerance)
        return session, outcome
    d = _read_result(args.result)
    outcome = stored_outcome(d, d.get("verification"))
    if analyses:
        opts = SolveOptions.from_dict((outcome.result.options or {}).get("solve_options"),
                                      lift=outcome.lift or None)
        outcome.stations = analyse_stations(session.stations, session.board, opts)
        outcome.verification_stations = analyse_stations(session.verification_stations,
                                                          session.board, opts)
    return session, outcome


def write_text(text: str, out: str | None) -> None:
    """``text`` to the file ``out`` (folders made; "wrote FILE" on stderr), or to stdout."""
    if out is None or out == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    p = Path(out)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text, encoding="utf-8")
    print(say("cli_wrote", path=str(p)), file=sys.stderr)


def run_export(args) -> int:
    """``gantrycal export PATH --format F [--out FILE] [--method M --lift L | --result R]``."""
    from calib_core.exports import export_outcome
    from calib_core.formats.bundle_date import bundle_date

    session, outcome = _solve(args)
    date = bundle_date(args.path, session.meta)
    text = export_outcome(outcome, args.format, session=session,
                          parent_frame=args.parent_frame, child_frame=args.child_frame,
                          lang=args.lang, created=date)
    write_text(text, args.out)
    return 0


def run_report(args) -> int:
    """``gantrycal report PATH --out report.html|report.pdf [--method M --lift L | --result R]``."""
    from calib_core.formats.bundle_date import bundle_date
    from calib_core.report import write_report

    if Path(args.out).suffix.lower() not in (".html", ".htm", ".pdf"):
        raise InvalidInputError(message_code="err_report_suffix",
                                params={"name": repr(args.out)}, hint_code="hint_report_suffix",
                                field="out")
    session, outcome = _solve(args, analyses=True)
    date = bundle_date(args.path, session.meta)
    p = write_report(outcome, session, args.out, source=str(args.path), lang=args.lang,
                     created=date)
    print(say("cli_wrote", path=str(p)), file=sys.stderr)
    return 0
