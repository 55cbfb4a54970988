"""``gantrycal board --out board.pdf|board.svg``: the printable board at 1:1 scale."""

from __future__ import annotations

import sys
from pathlib import Path

from calib_core.errors import InvalidInputError

from .say import say


def add_parser(sub) -> None:
    from calib_core.board import Board

    d = Board()
    p = sub.add_parser(
        "board", help="write the printable board (SVG or PDF)",
        description="Write the printable calibration board at 1:1 scale (SVG or PDF).")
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
    p.set_defaults(run=run)


def run(args) -> int:
    """``gantrycal board --format pdf|svg --paper A4|A3 [--cols ...] --out FILE``."""
    from calib_core.board import Board
    from calib_core.board_print import board_sheet

    fmt = args.format
    if fmt is None:
        suffix = Path(args.out).suffix.lower().lstrip(".")
        if suffix not in ("pdf", "svg"):
            raise InvalidInputError(message_code="cli_board_format_unknown",
                                    params={"path": repr(args.out)},
                                    hint_code="cli_hint_board_format", field="format")
        fmt = suffix
    board = Board(cols=args.cols, rows=args.rows, spacing_mm=args.spacing,
                  diameter_mm=args.diameter, polarity=args.polarity)
    sheet = board_sheet(board, paper=args.paper, orientation=args.orientation)
    if args.out == "-":
        if fmt != "svg":
            raise InvalidInputError(message_code="cli_board_pdf_stdout",
                                    hint_code="cli_hint_board_pdf_out", field="out")
        sys.stdout.write(sheet.to_svg())
    else:
        p = Path(args.out)
        p.parent.mkdir(parents=True, exist_ok=True)
        if fmt == "svg":
            p.write_text(sheet.to_svg(), encoding="utf-8")
        else:
            p.write_bytes(sheet.to_pdf())
        print(say("cli_board_wrote", path=str(p), paper=sheet.paper,
                  orientation=say(f"cli_orientation_{sheet.orientation}")), file=sys.stderr)
    for w in sheet.warnings:  # the core's sentence (printed on the sheet too)
        print(say("cli_warning_line", text=w), file=sys.stderr)
    return 0
