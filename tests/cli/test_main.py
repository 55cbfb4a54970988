"""cli/main.py: the one parser tree (every command answers --help), core choices reused,
and the direction of imports (calib_core never imports cli or backend; the offline commands
never load the web stack)."""

from __future__ import annotations

import argparse
import ast
import subprocess
import sys
from pathlib import Path
from typing import get_args

import pytest

from calib_core.lift import LiftMethod
from calib_core.options import LIFTS, METHODS
from calib_core.solve import Method
from cli.main import build_parser, main

ROOT = Path(__file__).resolve().parents[2]


def _commands(p: argparse.ArgumentParser, path=()):
    """Every (sub)command path of the tree with its parser."""
    subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, p
    for a in subs:
        for name, child in a.choices.items():
            yield from _commands(child, (*path, name))


COMMANDS = [path for path, _ in _commands(build_parser())]


def test_the_tree_has_every_command():
    top = {path[0] for path in COMMANDS}
    assert top == {"serve", "db", "registry", "solve", "simulate", "inspect", "export",
                   "report", "board"}
    assert {path[1] for path in COMMANDS if path[0] == "registry"} == {
        "list", "show", "activate", "audit", "export"}
    assert {path[1] for path in COMMANDS if path[0] == "db"} == {"upgrade", "status"}


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_every_command_answers_help(path, capsys):
    assert main([*path, "--help"]) == 0
    assert f"usage: gantrycal {' '.join(path)}" in capsys.readouterr().out


def test_usage_errors_and_version(capsys):
    assert main([]) == 2
    assert "required: COMMAND" in capsys.readouterr().err
    assert main(["calibrate"]) == 2
    assert "invalid choice: 'calibrate'" in capsys.readouterr().err
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("gantrycal ")


@pytest.mark.parametrize("command", ["solve", "export", "report"])
def test_method_and_lift_choices_are_the_core_literals(command):
    parser = dict(_commands(build_parser()))[(command,)]
    choices = {a.dest: a.choices for a in parser._actions if a.dest in ("method", "lift")}
    assert choices["method"] is METHODS and set(METHODS) == set(get_args(Method))
    assert choices["lift"] is LIFTS and set(LIFTS) == set(get_args(LiftMethod))


def test_calib_core_never_imports_cli_or_backend():
    found = []
    for f in sorted((ROOT / "calib_core").rglob("*.py")):
        if f.name == "__main__.py":  # `python -m calib_core` = the CLI: the one allowed name
            continue
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                     else [])
            found += [f"{f.relative_to(ROOT)}: {n}" for n in names
                      if n.split(".")[0] in ("cli", "backend")]
    assert found == []


def test_offline_commands_never_load_the_web_stack():
    code = ("import sys; from cli.main import main; rc = main(['solve', 'nope']); "
            "bad = [m for m in ('fastapi', 'starlette', 'uvicorn', 'viser', 'pydantic', "
            "'backend.app', 'backend.store') if m in sys.modules]; print(rc, bad)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                       cwd=ROOT)
    assert r.stdout.split() == ["2", "[]"], r.stdout + r.stderr


def test_a_reader_that_leaves_early_gets_no_traceback():
    """``gantrycal solve … --json | head -c 10``: a quiet exit 141 (SIGPIPE's), no
    BrokenPipeError traceback on stderr."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    sample = next(p for p in sorted((root / "sample_sessions").iterdir()) if p.is_dir())
    proc = subprocess.Popen([sys.executable, "-m", "cli", "solve", str(sample), "--json"],
                            cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # before the command writes (it is still importing): the reader left
    err = proc.stderr.read().decode()
    assert proc.wait(60) == 141 and "Traceback" not in err and "BrokenPipe" not in err, err
