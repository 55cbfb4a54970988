"""``gantrycal export | report | board`` argument handlers (wired into calib_core.cli).

Each handler takes the arguments after the command name and returns the exit code: 0 ok,
2 unusable input or options (the message and hint go to stderr, as ``calib_core.cli`` does).
``export`` and ``report`` read a session bundle (folder or .zip) and either solve it with
:func:`calib_core.pipeline.calibrate` and the same solve options as ``solve``, or, with
``--result FILE``, take the result ``gantrycal solve --json`` wrote (never solving again), then
write the export or report.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .board import Board
from .errors import CalibError, InvalidInputError
from .verify import DEFAULT_TOLERANCE_MM

EXIT_OK = 0
EXIT_BAD_INPUT = 2


def _report_error(e: CalibError) -> int:
    from .cli import report_error

    return report_error(e)


def _parse(parser: argparse.ArgumentParser, argv: list[str] | None):
    """parse_args without SystemExit: returns (args, None) or (None, exit code)."""
    if argv and argv[0] == "--":  # a REMAINDER-style dispatcher may pass the separator on
        argv = argv[1:]
    try:
        return parser.parse_args(argv), None
    except SystemExit as e:  # --help (0) or a usage error (2), already printed by argparse
        return None, int(e.code or 0)


def _add_solve_options(p: argparse.ArgumentParser) -> None:
    from .options import add_solve_arguments

    p.add_argument("path", help="session bundle: a folder with session.json, or a .zip")
    add_solve_arguments(p)
    p.add_argument("--tolerance", type=float, default=None,
                   help="verification tolerance, mm (default: the session's, else "
                        f"{DEFAULT_TOLERANCE_MM:g})")
    p.add_argument("--result", default=None, metavar="FILE",
                   help="the JSON `gantrycal solve --json` wrote for this bundle: export it "
                   "as solved (the solve options above are then ignored)")


def _read_result(path: str) -> dict:
    import json

    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise InvalidInputError(f"--result {path!r} is not a readable JSON file ({e})",
                                hint="write it with `gantrycal solve BUNDLE --json > FILE`",
                                field="result") from None
    if not isinstance(d, dict):
        raise InvalidInputError(f"--result {path!r} is not a solve result object",
                                hint="write it with `gantrycal solve BUNDLE --json > FILE`",
                                field="result")
    return d


def _solve(args, *, analyses: bool = False):
    """(session, outcome): solved with the arguments' options, or read from ``--result``
    (``analyses``: the stations analysed for a report, without solving)."""
    from .formats import read_bundle
    from .options import SolveOptions, solve_options_from_args
    from .outcome import stored_outcome
    from .pipeline import analyse_stations, calibrate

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


def _write_text(text: str, out: str | None) -> None:
    if out is None or out == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    p = Path(out)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text, encoding="utf-8")
    print(f"wrote {p}", file=sys.stderr)


def export_parser() -> argparse.ArgumentParser:
    from .exports import DEFAULT_CHILD_FRAME, DEFAULT_PARENT_FRAME, EXPORT_FORMATS

    p = argparse.ArgumentParser(
        prog="gantrycal export",
        description="Solve a session bundle and export cam2tool (see docs/exports.md).",
    )
    _add_solve_options(p)
    p.add_argument("--format", required=True, choices=EXPORT_FORMATS)
    p.add_argument("--out", default=None, help="output file (default: stdout)")
    p.add_argument("--parent-frame", default=DEFAULT_PARENT_FRAME, help="ros2: tool frame name")
    p.add_argument("--child-frame", default=DEFAULT_CHILD_FRAME, help="ros2: camera frame name")
    return p


def export_main(argv: list[str] | None = None) -> int:
    """``gantrycal export PATH --format F [--out FILE] [--method M --lift L]``."""
    args, code = _parse(export_parser(), argv)
    if args is None:
        return code
    from .exports import export_outcome

    try:
        session, outcome = _solve(args)
        text = export_outcome(outcome, args.format, session=session,
                              parent_frame=args.parent_frame, child_frame=args.child_frame)
        _write_text(text, args.out)
    except CalibError as e:
        return _report_error(e)
    return EXIT_OK


def report_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="gantrycal report",
        description="Solve a session bundle and write the calibration report (HTML or PDF).",
    )
    _add_solve_options(p)
    p.add_argument("--out", required=True, help="report.html or report.pdf")
    return p


def report_main(argv: list[str] | None = None) -> int:
    """``gantrycal report PATH --out report.html|report.pdf [--method M --lift L]``."""
    args, code = _parse(report_parser(), argv)
    if args is None:
        return code
    from .report import write_report

    try:
        if Path(args.out).suffix.lower() not in (".html", ".htm", ".pdf"):
            raise InvalidInputError(f"--out {args.out!r} must end in .html or .pdf",
                                    hint="e.g. --out report.pdf", field="out")
        session, outcome = _solve(args, analyses=True)
        p = write_report(outcome, session, args.out, source=str(args.path))
    except CalibError as e:
        return _report_error(e)
    print(f"wrote {p}", file=sys.stderr)
    return EXIT_OK


def board_parser() -> argparse.ArgumentParser:
    d = Board()
    p = argparse.ArgumentParser(
        prog="gantrycal board",
        description="Write the printable calibration board at 1:1 scale (SVG or PDF).",
    )
    p.add_argument("--format", choices=["pdf", "svg"], default=None,
                   help="default: from --out's suffix")
    p.add_argument("--paper", choices=["A4", "A3"], default="A4")
    p.add_argument("--orientation", choices=["auto", "portrait", "landscape"], default="auto")
    p.add_argument("--cols", type=int, default=d.cols, help="points per row")
    p.add_argument("--rows", type=int, default=d.rows)
    p.add_argument("--spacing", type=float, default=d.spacing_mm, help="row pitch, mm")
    p.add_argument("--diameter", type=float, default=d.diameter_mm, help="circle diameter, mm")
    p.add_argument("--polarity", choices=["dark_on_light", "light_on_dark"], default=d.polarity)
    p.add_argument("--out", required=True, help="board.pdf or board.svg ('-' = stdout, svg)")
    return p


def board_main(argv: list[str] | None = None) -> int:
    """``gantrycal board --format pdf|svg --paper A4|A3 [--cols ...] --out FILE``."""
    args, code = _parse(board_parser(), argv)
    if args is None:
        return code
    from .board_print import board_sheet

    try:
        fmt = args.format
        if fmt is None:
            suffix = Path(args.out).suffix.lower().lstrip(".")
            if suffix not in ("pdf", "svg"):
                raise InvalidInputError(
                    f"cannot tell the format from --out {args.out!r}",
                    hint="give --format pdf|svg or an --out ending in .pdf or .svg",
                    field="format")
            fmt = suffix
        board = Board(cols=args.cols, rows=args.rows, spacing_mm=args.spacing,
                      diameter_mm=args.diameter, polarity=args.polarity)
        sheet = board_sheet(board, paper=args.paper, orientation=args.orientation)
        if args.out == "-":
            if fmt != "svg":
                raise InvalidInputError("a PDF cannot go to stdout", hint="give --out board.pdf",
                                        field="out")
            sys.stdout.write(sheet.to_svg())
        else:
            p = Path(args.out)
            p.parent.mkdir(parents=True, exist_ok=True)
            if fmt == "svg":
                p.write_text(sheet.to_svg(), encoding="utf-8")
            else:
                p.write_bytes(sheet.to_pdf())
            print(f"wrote {p} ({sheet.paper} {sheet.orientation}, 1:1)", file=sys.stderr)
    except CalibError as e:
        return _report_error(e)
    for w in sheet.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return EXIT_OK
