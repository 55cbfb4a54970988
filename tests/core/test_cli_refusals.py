"""``gantrycal solve`` for scripts: exit codes 0 / 2 / 3, ``--json`` refusals as one
``{"error": {...}}`` object on stdout (the API's error body), ``--apply-fix``."""

from __future__ import annotations

import json

import pytest

from calib_core.formats import write_bundle
from calib_core.simulate import simulate_session
from cli.main import main


@pytest.fixture(scope="module")
def mirrored(tmp_path_factory):
    session, truth = simulate_session(11, mistake="corners_mirrored")
    return write_bundle(session, tmp_path_factory.mktemp("m") / "s", ground_truth=truth), truth


def test_json_refusal_is_one_object_with_the_api_shape(mirrored, capsys):
    path, _ = mirrored
    assert main(["solve", str(path), "--json"]) == 2
    out = capsys.readouterr().out
    body = json.loads(out)["error"]
    assert {"code", "message", "params", "hint", "problems"} <= set(body)
    assert body["code"] == "inconsistent_data" and body["mistake"] == "corners_mirrored"
    assert body["message_code"] == "corners_mirrored" and body["fix"]["action"] == \
        "rename_corners"
    assert all({"path", "message"} <= set(p) for p in body["problems"])


def test_plain_refusal_prints_the_fix_and_apply_fix_solves(mirrored, capsys):
    path, truth = mirrored
    assert main(["solve", str(path)]) == 2
    err = capsys.readouterr().err
    assert "corner names are mirrored" in err and "--apply-fix" in err
    assert main(["solve", str(path), "--apply-fix"]) == 0
    out = capsys.readouterr().out
    assert "fix applied (corners_mirrored)" in out and "PASS" in out
    assert main(["solve", str(path), "--apply-fix", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["fixes_applied"][0]["code"] == "corners_mirrored"
    assert d["consistency"]["consistent"]


def test_exit_3_when_solved_but_verification_fails(mirrored, capsys):
    path, _ = mirrored
    assert main(["solve", str(path), "--apply-fix", "--tolerance", "0.0001"]) == 3
    assert "FAIL" in capsys.readouterr().out


def test_json_refusal_for_a_missing_bundle(tmp_path, capsys):
    assert main(["solve", str(tmp_path / "nope"), "--json"]) == 2
    body = json.loads(capsys.readouterr().out)["error"]
    assert body["message"] and "params" in body and body["problems"] == []
