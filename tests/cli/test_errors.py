"""cli/errors.py: the one error handler (exit codes, stderr lines, ``--json`` bodies)."""

from __future__ import annotations

import json

import pytest

from calib_core.errors import InvalidInputError
from cli.errors import CommandError, report, run
from cli.main import main


def test_a_core_error_prints_message_hint_problems_and_fix(capsys):
    e = InvalidInputError("bad touch", hint="touch again",
                          problems=[{"path": "touches[2].base", "message": "not 3 numbers"}],
                          fix={"action": "rename_corners", "label": {"message": "rename A↔B"}})
    assert report(e) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == ["error: bad touch", "hint: touch again",
                   "  touches[2].base: not 3 numbers",
                   "fix: rename A↔B — run again with --apply-fix to apply it"]
    assert report(e, as_json=True) == 2
    body = json.loads(capsys.readouterr().out)["error"]
    assert body["code"] == "invalid_input" and body["params"] == {}
    assert body["problems"][0]["path"] == "touches[2].base" and body["hint"] == "touch again"


def test_os_errors_name_the_file(capsys):
    assert report(FileNotFoundError(2, "No such file or directory", "x.pcd")) == 2
    assert "error: [Errno 2] No such file or directory: 'x.pcd'" in capsys.readouterr().err
    assert report(OSError("device not ready"), subject="cam.tif", refused_exit=1) == 1
    assert capsys.readouterr().err.strip() == "error: cam.tif: device not ready"


def test_command_errors_keep_their_exit_code_and_code(capsys):
    e = CommandError(message_code="cli_no_calibration",
                     params={"ref": "'x'", "command": "gantrycal registry list"},
                     code="not_found", exit_code=1)
    assert report(e, prog="gantrycal registry show") == 1
    assert capsys.readouterr().err.strip() == ("gantrycal registry show: no calibration 'x' "
                                               "(see `gantrycal registry list`)")
    assert report(e, prog="p", as_json=True) == 1
    body = json.loads(capsys.readouterr().out)["error"]
    assert body["code"] == "not_found" and body["message_code"] == "cli_no_calibration"
    assert body["params"]["ref"] == "'x'" and body["message"].startswith("no calibration 'x'")


def test_store_errors(capsys):
    from backend.migrations import SchemaError
    from backend.store import StoreUnavailable

    assert report(StoreUnavailable("timeout", where="postgresql://db"), prog="gantrycal db") == 2
    assert capsys.readouterr().err.strip() == \
        "gantrycal db: cannot reach postgresql://db: timeout"
    e = SchemaError("schema 3 is newer", code="schema_too_new", db_version=3, code_version=2)
    assert report(e, prog="p", as_json=True) == 2
    body = json.loads(capsys.readouterr().out)["error"]
    assert body["code"] == "schema_too_new" and body["db_version"] == 3


def test_a_bug_is_not_swallowed():
    class Args:
        prog = "gantrycal solve"

        @staticmethod
        def run(_):
            raise KeyError("bug")

    with pytest.raises(KeyError):
        run(Args())
    with pytest.raises(ZeroDivisionError):
        report(ZeroDivisionError())


def test_json_refusals_of_inspect_and_registry(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "absent.npy"), "--json"]) == 1  # inspect's code
    assert "file not found" in json.loads(capsys.readouterr().out)["error"]["message"]
    assert main(["registry", "list", "--store", "sqlite:///x", "--json"]) == 2
    body = json.loads(capsys.readouterr().out)["error"]
    assert body["code"] == "command_refused" and "--store takes" in body["message"]
