"""Running the store: schema migrations (both dialects), `gantrycal db` / `gantrycal registry`,
a database that goes away (start-up error, 503 + Retry-After, nothing half-written, fallback to
the local SQLite said in /health)."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import psycopg
import pytest

from backend import migrations
from backend.store import RevisionConflict, SessionRec, SqliteStore, open_store
from backend.store_pg import PostgresStore
from cli.main import main

from .conftest import API, make_client
from .pg_cluster import free_port

ROOT = Path(__file__).resolve().parents[2]


def session(sid="s1") -> SessionRec:
    now = time.time()
    return SessionRec(id=sid, created_at=now, updated_at=now, revision=1, state="touching",
                      setup={"board": {}, "robot_id": "r", "camera_id": "c"})


CAL = {"robot_id": "r", "camera_id": "c", "method": "lsq", "lift": "plane",
       "cam2tool": [[1.0, 0, 0, 1], [0, 1.0, 0, 2], [0, 0, 1.0, 3], [0, 0, 0, 1]],
       "result": {}, "verification": {"max_mm": 0.05}}


# ---------------------------------------------------------------- migrations
def test_both_dialects_have_the_same_numbered_migrations():
    sq, pg = migrations.migrations("sqlite"), migrations.migrations("postgresql")
    assert [(m.version, m.name) for m in sq] == [(m.version, m.name) for m in pg]
    assert migrations.code_version("sqlite") == migrations.code_version("postgresql") >= 2


def test_a_data_dir_from_before_migrations_is_upgraded_in_place(tmp_path):
    db = sqlite3.connect(tmp_path / "gantrycal.sqlite3", isolation_level=None)
    db.executescript(migrations.migrations("sqlite")[0].sql)  # the schema of then, no table
    db.execute("INSERT INTO sessions VALUES ('old', 1, 1, 3, 'touching', ?)",
               (json.dumps({"setup": {"robot_id": "r"}}),))
    db.execute("INSERT INTO calibrations(robot_id, camera_id, accepted_at, method, lift, "
               "cam2tool, result, active) VALUES ('r', 'c', 1, 'lsq', 'plane', '[]', '{}', 1)")
    db.close()
    st = SqliteStore(tmp_path, cell_id="cell-1")
    assert st.load_session("old").revision == 3
    (old,) = st.active_calibrations()
    assert old.cell_id is None and old.active
    assert migrations.db_version(st._db, "sqlite") == migrations.code_version()
    st.close()
    SqliteStore(tmp_path).close()  # reopening applies nothing twice


def test_a_newer_schema_is_refused_by_both_stores(tmp_path, pg_url):
    st = SqliteStore(tmp_path)
    st._db.execute("INSERT INTO schema_migrations VALUES (99, 'future', 0)")
    st.close()
    with pytest.raises(migrations.SchemaTooNew, match="version 99, newer"):
        SqliteStore(tmp_path)
    open_store(pg_url, data_dir=tmp_path, upgrade=True).close()
    with psycopg.connect(pg_url, autocommit=True) as conn:
        conn.execute("INSERT INTO schema_migrations VALUES (99, 'future', 0)")
    with pytest.raises(migrations.SchemaTooNew):
        open_store(pg_url, data_dir=tmp_path)
    with pytest.raises(migrations.SchemaTooNew):
        open_store(pg_url, data_dir=tmp_path, upgrade=True)


def test_db_upgrade_command_and_a_server_refusing_an_old_schema(tmp_path, pg_url, capsys):
    with pytest.raises(migrations.SchemaBehind, match="gantrycal db upgrade"):
        open_store(pg_url, data_dir=tmp_path)
    assert main(["db", "status", "--store", pg_url]) == 1
    assert "schema 0, code 2 (behind" in capsys.readouterr().out
    # two upgrades at once (two cells started together): each file applied once
    import threading

    rcs = []
    threads = [threading.Thread(target=lambda: rcs.append(
        main(["db", "upgrade", "--store", pg_url]))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert rcs == [0, 0]
    with psycopg.connect(pg_url) as conn:
        assert conn.execute("SELECT version FROM schema_migrations ORDER BY 1").fetchall() == [
            (1,), (2,)]
    capsys.readouterr()
    assert main(["db", "status", "--store", pg_url]) == 0
    assert "(current)" in capsys.readouterr().out
    assert main(["db", "upgrade", "--data-dir", str(tmp_path / "sq")]) == 0
    assert "schema 0 → 2" in capsys.readouterr().out


# ---------------------------------------------------------------- registry CLI
@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_registry_commands(kind, tmp_path, request, capsys):
    if kind == "postgresql":
        url = request.getfixturevalue("pg_url")
        where = ["--store", url]
        st = open_store(url, data_dir=tmp_path, cell_id="cell-7", upgrade=True)
    else:
        where = ["--data-dir", str(tmp_path)]
        st = SqliteStore(tmp_path, cell_id="cell-7")
    rec = st.create_session(session())
    _, first = st.save_session(rec, 1, {**CAL, "name": "first", "accepted_by": "ada"})
    _, second = st.save_session(rec, 2, CAL)
    st.close()

    capsys.readouterr()
    assert main(["registry", "list", *where]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split()[:3] == [str(second), "*", "r"] and "cell-7" in lines[1]
    assert lines[2].split()[:2] == [str(first), "r"] and "first" in lines[2]
    assert main(["registry", "activate", "first", "--by", "bob", *where]) == 0
    assert f"calibration {first} is now active" in capsys.readouterr().out
    assert main(["registry", "list", "--active", "--json", *where]) == 0
    (active,) = json.loads(capsys.readouterr().out)
    assert active["id"] == first and active["cell_id"] == "cell-7"
    assert main(["registry", "show", str(first), *where]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert [(a["action"], a["actor"], a["cell_id"]) for a in shown["audit"]] == [
        ("activated", "bob", "desk"), ("accepted", "ada", "cell-7")]
    assert main(["registry", "export", "-o", str(tmp_path / "reg.json"), *where]) == 0
    doc = json.loads((tmp_path / "reg.json").read_text())
    assert doc["format"] == "gantrycal-registry" and len(doc["calibrations"]) == 2
    assert len(doc["audit"]) == 3
    assert main(["registry", "show", "nope", *where]) == 1
    assert "no calibration 'nope'" in capsys.readouterr().err
    assert main(["registry", "audit", "--limit", "-1", *where]) == 2  # a usage error
    assert "--limit: must be a whole number of at least 1" in capsys.readouterr().err


def test_rest_activation_records_who_in_the_audit(tmp_path):
    with make_client(tmp_path) as c:
        st = c.app.state.service.store
        rec = st.create_session(session())
        _, first = st.save_session(rec, 1, {**CAL, "name": "first", "accepted_by": "ada"})
        _, second = st.save_session(rec, 2, CAL)
        r = c.post(f"{API}/calibrations/{first}/activate", json={"activated_by": "carol"})
        assert r.status_code == 200 and r.json()["active"]
        assert c.post(f"{API}/calibrations/{second}/activate").status_code == 200  # no body
        assert c.post(f"{API}/calibrations/{first}/activate",
                      json={"by": "x"}).json()["code"] == "invalid_request"
        audit = c.get(f"{API}/calibrations/audit").json()
        assert [(a["action"], a["calibration_id"], a["actor"]) for a in audit[:2]] == [
            ("activated", second, None), ("activated", first, "carol")]


def test_registry_list_aligns_long_names_and_refuses_a_missing_data_dir(tmp_path, capsys,
                                                                         monkeypatch):
    monkeypatch.delenv("GANTRYCAL_STORE", raising=False)
    st = SqliteStore(tmp_path, cell_id="cell-7")
    rec = st.create_session(session())
    st.save_session(rec, 1, {**CAL, "name": "gantry-07-after-the-crash-2026-12"})
    st.close()
    capsys.readouterr()
    assert main(["registry", "list", "--data-dir", str(tmp_path)]) == 0
    head, line = capsys.readouterr().out.splitlines()
    # the column after the long name starts where its heading does
    assert line.index("Z ") - len("2026-12-15 03:00") == head.index("accepted")
    missing = tmp_path / "typo"
    assert main(["registry", "list", "--data-dir", str(missing)]) == 2
    err = capsys.readouterr().err
    assert f"no calibration store at {missing / 'gantrycal.sqlite3'}" in err and "--store" in err
    assert not missing.exists()  # nothing created
    # $GANTRYCAL_STORE is the default, not an override of an explicit --data-dir
    monkeypatch.setenv("GANTRYCAL_STORE", _dead_url())
    assert main(["registry", "list", "--data-dir", str(tmp_path)]) == 0
    assert "gantry-07-after-the-crash" in capsys.readouterr().out
    assert main(["registry", "list"]) == 2
    assert "cannot reach postgresql://" in capsys.readouterr().err


# ---------------------------------------------------------------- the database goes away
def _dead_url() -> str:
    return f"postgresql://gantrycal:hunter2@127.0.0.1:{free_port()}/gantrycal"


def test_serve_with_an_unreachable_database_is_a_clear_startup_error(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "cli", "serve", "--port", "0", "--no-viewer",
         "--data-dir", str(tmp_path), "--store", _dead_url()],
        cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "cannot open the calibration store postgresql://gantrycal@127.0.0.1" in r.stderr
    assert "--fallback-sqlite" in r.stderr and "hunter2" not in r.stderr


@pytest.mark.parametrize("cmd", ["status", "upgrade"])
def test_db_commands_on_an_unreachable_database_say_where_and_why(cmd, capsys):
    """``gantrycal db`` connects through store_pg.connection (the store's libpq options):
    refused with the URL without its password and the driver's reason, exit 2."""
    from backend.store import StoreUnavailable
    from backend.store_pg import connection

    url = _dead_url()
    with pytest.raises(StoreUnavailable) as e, connection(url):
        pass
    assert e.value.where.startswith("postgresql://gantrycal@127.0.0.1:")
    assert e.value.reason.startswith("cannot connect: ") and "hunter2" not in e.value.reason
    assert main(["db", cmd, "--store", url]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"gantrycal db {cmd}: cannot reach {e.value.where}: cannot connect")
    assert "hunter2" not in err
    assert main(["db", cmd, "--store", url, "--lang", "zh-CN"]) == 2
    assert f"无法连接 {e.value.where}：cannot connect" in capsys.readouterr().err


def test_a_store_that_is_not_a_postgresql_url_is_refused(tmp_path, capsys):
    assert main(["serve", "--store", "mysql://db/x", "--data-dir", str(tmp_path)]) == 2
    assert "--store takes a postgresql://" in capsys.readouterr().err
    assert main(["registry", "list", "--store", "sqlite:///x"]) == 2
    assert "--store takes a postgresql://" in capsys.readouterr().err
    assert main(["db", "upgrade", "--store", "x.db"]) == 2


def test_fallback_to_the_local_sqlite_is_said_in_health(tmp_path):
    with make_client(tmp_path, store=_dead_url(), store_fallback=True, cell_id="c9") as c:
        health = c.get(f"{API}/health").json()
        h = health["store"]
        assert h["kind"] == "sqlite" and h["fallback"] is True and h["cell_id"] == "c9"
        assert health["status"] == "degraded"  # a plant's monitor sees the isolated cell
        assert "unreachable at start-up" in h["reason"] and "hunter2" not in h["reason"]
        # it works, locally
        assert c.post(f"{API}/sessions", json={"operator": "ada"}).status_code == 201


def _terminate(pg_url: str, *, allow: bool) -> None:
    """Cut every connection to the test database (and refuse new ones unless ``allow``)."""
    db = pg_url.rsplit("/", 1)[1]
    admin = pg_url.rsplit("/", 1)[0] + "/postgres"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(f"ALTER DATABASE {db} ALLOW_CONNECTIONS {'true' if allow else 'false'}")
        if not allow:
            conn.execute("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                         "WHERE datname = %s AND pid <> pg_backend_pid()", (db,))


def test_a_lost_database_is_503_with_retry_after_and_nothing_half_written(
        tmp_path, pg_url, monkeypatch, sim_files):
    from calib_core.formats import bundle_to_zip_bytes

    open_store(pg_url, data_dir=tmp_path / "data", upgrade=True).close()
    with make_client(tmp_path, source="upload", store=pg_url, cell_id="A") as c:
        r = c.post(f"{API}/bundles", content=bundle_to_zip_bytes(sim_files.session),
                   headers={"content-type": "application/zip"})
        assert r.status_code == 201, r.text
        sid, rev = r.json()["id"], r.json()["revision"]

        # the connection breaks in the middle of the accept's transaction
        real = PostgresStore._write_children

        def cut(self, conn, rec):
            conn.execute("SELECT pg_terminate_backend(pg_backend_pid())")

        monkeypatch.setattr(PostgresStore, "_write_children", cut)
        r = c.post(f"{API}/sessions/{sid}/accept",
                   json={"name": "n1", "accepted_by": "ada"})
        assert r.status_code == 503, r.text
        assert r.headers["retry-after"] == "2"
        e = r.json()
        assert e["code"] == "store_unavailable" and e["message_code"] == "err_store_unavailable"
        assert "nothing from this request was saved" in e["message"] and e["reason"]
        monkeypatch.setattr(PostgresStore, "_write_children", real)
        # nothing of it is in the database: no calibration, the session as it was
        assert c.get(f"{API}/calibrations").json() == []
        s = c.get(f"{API}/sessions/{sid}").json()
        assert s["revision"] == rev and s["state"] == "verified"

        # the database goes away altogether: 503 (not 500), health says so; back: works
        _terminate(pg_url, allow=False)
        try:
            r = c.get(f"{API}/sessions")
            assert r.status_code == 503 and "Retry-After" in r.headers, r.text
            assert "not currently accepting connections" in r.json()["reason"]
            health = c.get(f"{API}/health").json()
            h = health["store"]
            assert h["kind"] == "postgresql" and h["reachable"] is False
            assert health["status"] == "degraded"
        finally:
            _terminate(pg_url, allow=True)
        deadline = time.monotonic() + 15
        body = {"name": "n1", "accepted_by": "ada"}
        while (r := c.post(f"{API}/sessions/{sid}/accept", json=body)
               ).status_code == 503 and time.monotonic() < deadline:
            time.sleep(float(r.headers["retry-after"]))  # as a client told to retry does
        assert r.status_code == 200, r.text
        assert c.get(f"{API}/health").json()["store"]["reachable"] is True
        (line,) = c.get(f"{API}/calibrations/audit").json()
        assert line["action"] == "accepted" and line["cell_id"] == "A"
        assert line["calibration_id"] == r.json()["calibration"]["id"]


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_an_activation_from_the_desk_reaches_a_running_servers_transform(kind, tmp_path,
                                                                           request):
    url = request.getfixturevalue("pg_url") if kind == "postgresql" else None
    data = tmp_path / "data"
    st = (open_store(url, data_dir=data, upgrade=True) if url else SqliteStore(data))
    rec = st.create_session(session())
    _, first = st.save_session(rec, 1, CAL)
    _, second = st.save_session(rec, 2, {**CAL, "cam2tool": [
        [1.0, 0, 0, 5], [0, 1.0, 0, 6], [0, 0, 1.0, 7], [0, 0, 0, 1]]})
    st.close()
    where = ["--store", url] if url else ["--data-dir", str(data)]
    body = {"points": [[0.0, 0.0, 0.0]], "tcp": [0.0, 0.0, 0.0]}
    with make_client(tmp_path, store=url) as c:
        r = c.post(f"{API}/transform", json=body).json()
        assert r["calibration_id"] == second and r["points_base"] == [[5.0, 6.0, 7.0]]
        assert main(["registry", "activate", str(first), *where]) == 0
        t0 = time.monotonic()
        while True:  # every /transform sent a second after the activation answers with it
            sent = time.monotonic()
            if (r := c.post(f"{API}/transform", json=body).json())["calibration_id"] == first:
                break
            assert sent - t0 < 1.0, "the server still answers from its cache"
            time.sleep(0.02)
        assert r["points_base"] == [[1.0, 2.0, 3.0]]


def test_a_connection_lost_during_commit_says_the_outcome_is_unknown(tmp_path, pg_url,
                                                                     monkeypatch):
    from backend.store import StoreUnavailable

    st = open_store(pg_url, data_dir=tmp_path, upgrade=True)
    try:
        st.create_session(session())
        real_commit = psycopg.Connection.commit

        def commit_then_lose_the_answer(self):
            real_commit(self)  # the server committed; the client never hears so
            raise psycopg.OperationalError("server closed the connection unexpectedly")

        rec = st.load_session("s1")
        rec.state = "capturing"
        monkeypatch.setattr(psycopg.Connection, "commit", commit_then_lose_the_answer)
        with pytest.raises(StoreUnavailable) as e:
            st.save_session(rec, 1)
        assert e.value.outcome_unknown and "closed the connection" in e.value.reason
        monkeypatch.setattr(psycopg.Connection, "commit", real_commit)
        assert st.load_session("s1").revision == 2  # it did go through: a retry is stale
        with pytest.raises(RevisionConflict):
            st.save_session(st.load_session("s1"), 1)
    finally:
        st.close()
