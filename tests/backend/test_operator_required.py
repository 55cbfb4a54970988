"""Operator identity is required by default (issue 14 §8): a session names who calibrates and an
accepted calibration who accepted it; a test bench turns it off with --no-require-operator or
GANTRYCAL_REQUIRE_OPERATOR=0."""

from __future__ import annotations

import pytest

from backend.config import Settings
from cli.main import build_parser

from .conftest import API, make_client, new_session, solved_upload_session


def serve_args(*argv):
    return build_parser().parse_args(["serve", *argv])


def test_a_session_without_an_operator_is_refused_by_default(client):
    assert client.get(f"{API}/health").json()["operator_required"] is True
    for body in ({}, {"operator": ""}, {"operator": "   "}):
        r = client.post(f"{API}/sessions", json=body)
        assert r.status_code == 422, r.text
        assert r.json()["field"] == "operator"
        assert r.json()["message_code"] == "err_operator_required"
    assert client.get(f"{API}/sessions").json() == []  # nothing half-made


def test_accepting_needs_who_accepts(tmp_path, sim_files):
    with make_client(tmp_path, source="upload") as c:
        sid = solved_upload_session(c, sim_files)
        assert c.post(f"{API}/sessions/{sid}/verify").json()["state"] == "verified"
        # the session's operator accepts when no one else is named
        r = c.post(f"{API}/sessions/{sid}/accept", json={})
        assert r.status_code == 200, r.text
        assert r.json()["calibration"]["accepted_by"] == "ada"
    # a session made on a test bench without names, accepted where names are required
    with make_client(tmp_path / "b", source="upload", require_operator=False) as c:
        sid = solved_upload_session(c, sim_files, operator=None)
        assert c.post(f"{API}/sessions/{sid}/verify").json()["state"] == "verified"
    with make_client(tmp_path / "b", source="upload") as c:
        r = c.post(f"{API}/sessions/{sid}/accept", json={})
        assert r.status_code == 422 and r.json()["field"] == "accepted_by", r.text
        r = c.post(f"{API}/sessions/{sid}/accept", json={"accepted_by": "bo"})
        assert r.status_code == 200, r.text
        assert r.json()["calibration"]["accepted_by"] == "bo"


def test_a_test_bench_turns_it_off(tmp_path, monkeypatch):
    with make_client(tmp_path, require_operator=False) as c:
        assert c.get(f"{API}/health").json()["operator_required"] is False
        assert new_session(c, operator=None)["setup"]["operator"] is None
    assert serve_args().require_operator is True
    assert serve_args("--no-require-operator").require_operator is False
    monkeypatch.setenv("GANTRYCAL_REQUIRE_OPERATOR", "0")
    assert Settings.from_env().require_operator is False
    assert serve_args().require_operator is False
    assert serve_args("--require-operator").require_operator is True


@pytest.mark.parametrize("value,expected", [("1", True), ("yes", True), ("off", False),
                                            ("false", False)])
def test_the_environment_flag(monkeypatch, value, expected):
    monkeypatch.setenv("GANTRYCAL_REQUIRE_OPERATOR", value)
    assert Settings.from_env().require_operator is expected


def test_a_bundle_import_keeps_its_operator_or_none(tmp_path):
    from calib_core.formats import bundle_to_zip_bytes
    from calib_core.simulate import simulate_session

    session, _ = simulate_session(3)
    assert "operator" not in session.meta
    with make_client(tmp_path, source="upload") as c:
        r = c.post(f"{API}/bundles", content=bundle_to_zip_bytes(session),
                   headers={"content-type": "application/zip"})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        assert r.json()["setup"]["operator"] is None
        assert c.post(f"{API}/sessions/{sid}/verify").json()["state"] == "verified"
        r = c.post(f"{API}/sessions/{sid}/accept", json={})
        assert r.status_code == 422 and r.json()["field"] == "accepted_by"
