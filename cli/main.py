"""The ``gantrycal`` command: one parser tree, one error handler (``cli/errors.py``).

``serve`` (cli/serve.py), ``db`` (cli/db.py), ``registry`` (cli/registry.py) need the backend;
``solve``, ``simulate``, ``inspect``, ``export``, ``report``, ``board`` use calib_core only and
never import the web stack (a test checks it). Each command module adds its parser with
``add_parser(sub)`` and sets ``run``; :func:`main` parses and hands ``args`` to
:func:`cli.errors.run` in the run's language (``--lang`` on any command, else
``$GANTRYCAL_LANG``, else en: cli/say.py).
"""

from __future__ import annotations

import argparse
import os
import sys

from calib_core import __version__

from . import board, db, export, inspect, registry, serve, simulate, solve
from .errors import run
from .say import LANG_ENV, lang_arg, resolve_lang, use_lang


class Parser(argparse.ArgumentParser):
    """An argparse parser whose every (sub)command takes ``--lang`` (subparsers are made of
    the parent's class), so ``gantrycal --lang zh-CN solve X`` and ``gantrycal solve X --lang
    zh`` both work; unset, it leaves ``args.lang`` to the environment."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.add_argument(
            "--lang", type=lang_arg, default=argparse.SUPPRESS, metavar="LANG",
            help=f"language of the messages and of report/export text: en or zh-CN "
            f"(default ${LANG_ENV}, else en)")


def build_parser() -> argparse.ArgumentParser:
    """The whole command tree (defaults from the GANTRYCAL_* environment, read now)."""
    p = Parser(
        prog="gantrycal", description="Hand-eye calibration for gantry robots with a 3D camera")
    p.add_argument("--version", action="version", version=f"gantrycal {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    serve.add_parser(sub)
    db.add_parser(sub)
    registry.add_parser(sub)
    solve.add_parser(sub)
    simulate.add_parser(sub)
    inspect.add_parser(sub)
    export.add_parsers(sub)
    board.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``gantrycal ARGV``; returns the exit code (cli/errors.py; argparse's 0/2 for
    ``--help`` and usage errors)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    with use_lang(resolve_lang(None)):  # argparse's --lang refusal in the environment's
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as e:  # --help, --version (0) or a usage error (2), by argparse
            return int(e.code or 0)
    args.lang = resolve_lang(getattr(args, "lang", None))
    args.prog = " ".join(["gantrycal", args.command, *([args.cmd] if "cmd" in args else [])])
    with use_lang(args.lang):
        try:
            code = run(args)
            sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        except BrokenPipeError:  # `gantrycal registry list --json | head -2`: the reader left
            return _reader_left()
        return code


#: the exit code of a command whose output's reader left (as SIGPIPE's 128 + 13 in a shell)
EXIT_READER_LEFT = 141


def _reader_left() -> int:
    """Quiet end when stdout's pipe is closed: the rest of the output goes nowhere (Python's
    own recipe), with no traceback at exit."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return EXIT_READER_LEFT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
