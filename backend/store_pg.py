"""The store on PostgreSQL: one registry for the cells of a plant (psycopg 3 + a pool).

The same guarantees as :class:`backend.store.SqliteStore`: an answered write is committed (one
transaction per write, committed before the answer); a session write locks the session's row
(``SELECT … FOR UPDATE``) and checks ``revision`` (``UPDATE … WHERE revision = …``), so two
servers writing the same session never lose an update; capture files stay content-hashed under
this cell's ``data_dir`` (written and fsynced before the row that names them) and are collected
only when no row anywhere names them and no request of this process is about to.

Accepting or activating a calibration takes a transaction-scoped advisory lock of its
(robot, camera) pair, so at most one is active per pair (a unique index says so too), and
sends ``NOTIFY gantrycal_calibrations``: every server on the database LISTENs and drops its
cached ``/transform`` answers (while its listening connection is down it caches nothing).

A connection that cannot be had or breaks mid-transaction raises
:class:`backend.store.StoreUnavailable` (the API answers 503 with Retry-After): the transaction
rolled back, so no half-written session or calibration remains. The schema comes from
``backend/migrations/postgresql``; the store refuses a schema older than the code (run
``gantrycal db upgrade``) or newer.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any

import psycopg
from psycopg.conninfo import conninfo_to_dict
from psycopg_pool import ConnectionPool, PoolTimeout

from . import migrations, store_sql
from .store import (
    _BLOB_REFERENCES,
    PHASES,
    BlobFiles,
    CalibrationLookups,
    CalibrationRec,
    NameTaken,
    RevisionConflict,
    SessionRec,
    Store,
    StoreUnavailable,
    _body,
    audit_row,
)

log = logging.getLogger("gantrycal.backend.store_pg")

CHANNEL = "gantrycal_calibrations"
# libpq options of every connection: fail fast, notice a dead peer within ~10 s
_CONNECT = {"connect_timeout": 5, "keepalives": 1, "keepalives_idle": 5,
            "keepalives_interval": 2, "keepalives_count": 2,
            "application_name": "gantrycal"}
_LOST = (psycopg.OperationalError, psycopg.InterfaceError, PoolTimeout)
# the pool retries a lost connection with a doubling delay (1, 2, 4 s) for this long, then gives
# up until the next request asks again (a fresh first attempt): the delay after an outage stays
# a few seconds however long the outage was
RECONNECT_S = 8.0
#: the shared statements (backend/store_sql.py) as psycopg runs them
SQL = store_sql.Statements(store_sql.POSTGRESQL)


def safe_url(url: str) -> str:
    """The URL without its password (for messages and /health)."""
    try:
        d = conninfo_to_dict(url)
    except psycopg.ProgrammingError:
        return "postgresql://(unparseable URL)"
    user = f"{d['user']}@" if d.get("user") else ""
    host = d.get("host") or "localhost"
    port = f":{d['port']}" if d.get("port") else ""
    return f"postgresql://{user}{host}{port}/{d.get('dbname', '')}"


def _reason(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return (text[0] if text else type(e).__name__)[:300]


@contextmanager
def connection(url: str) -> Iterator[psycopg.Connection]:
    """One autocommit connection to ``url`` with the store's libpq options (fail fast,
    keepalives), for one-off work outside a store (``gantrycal db upgrade|status``).

    Raises
    ------
    StoreUnavailable
        The connection cannot be had or breaks inside the block (``where`` is the URL without
        its password, ``reason`` the driver's first line), as :class:`PostgresStore` raises.
    """
    try:
        with psycopg.connect(url, autocommit=True, **_CONNECT) as conn:
            yield conn
    except (psycopg.OperationalError, psycopg.InterfaceError) as e:
        raise StoreUnavailable(f"cannot connect: {_reason(e)}", where=safe_url(url)) from None


class PostgresStore(CalibrationLookups, BlobFiles, Store):
    """PostgreSQL rows + content-hashed blob files under ``data_dir`` (this cell's)."""

    kind = "postgresql"
    sql = SQL

    def __init__(self, url: str, data_dir: Path, *, cell_id: str | None = None,
                 upgrade: bool = False, pool_size: int = 8, wait_s: float = 3.0) -> None:
        self.url, self.where = url, safe_url(url)
        self.data_dir = Path(data_dir)
        self.blob_dir = self.data_dir / "blobs"
        self.cell_id = cell_id
        self._lock = threading.RLock()
        self._init_blobs(create=False)  # a desk's `gantrycal registry` writes no captures
        try:
            with psycopg.connect(url, autocommit=True, **_CONNECT) as conn:
                if upgrade:
                    migrations.upgrade(conn, "postgresql", where=self.where)
                self.schema_version = migrations.check(
                    conn, "postgresql", where=self.where, allow_behind=False)
        except _LOST as e:
            raise StoreUnavailable(f"cannot connect: {_reason(e)}", where=self.where) from None
        self._pool = ConnectionPool(
            url, kwargs=_CONNECT, min_size=1, max_size=pool_size, timeout=wait_s,
            check=ConnectionPool.check_connection, name="gantrycal", open=False,
            reconnect_timeout=RECONNECT_S)
        try:
            self._pool.open(wait=True, timeout=10)
        except PoolTimeout:  # gone between the check above and now
            self._pool.close()
            raise StoreUnavailable(f"cannot connect: {self._why_no_connection()}",
                                   where=self.where) from None
        self._watchers: list = []
        self._listening = False
        self._stop = threading.Event()
        self._listener = threading.Thread(target=self._listen, name="gantrycal-pg-listen",
                                          daemon=True)
        self._listener.start()

    # connections ------------------------------------------------------------------------
    @contextmanager
    def _tx(self):
        """One transaction on a pooled connection; committed on exit, rolled back on error.
        A lost connection is :class:`StoreUnavailable` (``outcome_unknown`` if it broke
        during COMMIT)."""
        committing = False
        try:
            with self._pool.connection() as conn:
                yield conn
                committing = True
                conn.commit()
        except PoolTimeout:
            raise StoreUnavailable(self._why_no_connection(), where=self.where) from None
        except _LOST as e:
            raise StoreUnavailable(_reason(e), where=self.where,
                                   outcome_unknown=committing) from None

    def _why_no_connection(self) -> str:
        """The pool had no connection in time: ask the server directly why."""
        try:
            with psycopg.connect(self.url, **{**_CONNECT, "connect_timeout": 2}):
                pass
        except _LOST as e:
            return _reason(e)
        return (f"none of this server's {self._pool.max_size} database connections came free "
                f"within {self._pool.timeout:.0f} s (all busy, or reconnecting after an outage)")

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d.update(url=self.where, schema_version=self.schema_version,
                 shared_cache=self._listening)
        try:
            with self._pool.connection(timeout=1.0) as conn:
                conn.execute("SELECT 1")
            d["reachable"] = True
        except _LOST as e:
            d["reachable"], d["reason"] = False, _reason(e)
        return d

    # change notifications ---------------------------------------------------------------
    @property
    def caching_safe(self) -> bool:
        return self._listening

    def watch_calibrations(self, fn) -> None:
        self._watchers.append(fn)

    def _fire(self) -> None:
        for fn in list(self._watchers):
            try:
                fn()
            except Exception:
                log.exception("calibration watcher failed")

    def _listen(self) -> None:
        while not self._stop.is_set():
            try:
                with psycopg.connect(self.url, autocommit=True, **_CONNECT) as conn:
                    conn.execute(f"LISTEN {CHANNEL}")
                    self._listening = True
                    self._fire()  # whatever changed while nobody listened
                    while not self._stop.is_set():
                        for _ in conn.notifies(timeout=0.25):
                            self._fire()
                        conn.execute("SELECT 1")  # a dead connection raises here
            except Exception as e:
                if not self._stop.is_set():
                    (log.warning if self._listening else log.debug)(
                        "listening for calibration changes failed (%s); /transform answers "
                        "are not cached until it is back", _reason(e))
            if self._listening:
                self._listening = False
                self._fire()
            self._stop.wait(1.0)

    def close(self) -> None:
        self._stop.set()
        self._listener.join(timeout=3)
        self._pool.close()

    # blobs ------------------------------------------------------------------------------
    def _reference_texts(self):
        with self._tx() as conn:
            for query in _BLOB_REFERENCES:
                for (text,) in conn.execute(query):
                    yield text

    # sessions ---------------------------------------------------------------------------
    def create_session(self, rec: SessionRec) -> SessionRec:
        with self._tx() as conn:
            conn.execute(SQL.insert_session, (rec.id, rec.created_at, rec.updated_at,
                                              rec.revision, rec.state, _body(rec),
                                              self.cell_id))
            self._write_children(conn, rec)
        self._committed()
        return rec

    def load_session(self, session_id: str) -> SessionRec | None:
        # one statement: one snapshot of the session and its children
        with self._tx() as conn:
            row = conn.execute(
                "SELECT s.id, s.created_at, s.updated_at, s.revision, s.state, s.body, "
                "(SELECT COALESCE(json_agg(json_build_array(phase, body)), '[]') FROM touches "
                " WHERE session_id = s.id), "
                "(SELECT COALESCE(json_agg(json_build_array(phase, body)), '[]') FROM stations "
                " WHERE session_id = s.id) "
                "FROM sessions s WHERE s.id = %s", (session_id,)).fetchone()
        if row is None:
            return None
        return store_sql.session_from_rows(row[:6], row[6], row[7])

    def list_sessions(self) -> list[dict[str, Any]]:
        with self._tx() as conn:
            rows = conn.execute(SQL.list_sessions).fetchall()
        return [store_sql.session_summary(r) for r in rows]

    def save_session(self, rec, expected_revision, calibration=None):
        new_rev = expected_revision + 1
        cal_id = None
        with self._tx() as conn:
            # the row lock makes a second server's write of this session wait for ours, then
            # see the new revision and refuse
            row = conn.execute(SQL.session_revision + " FOR UPDATE", (rec.id,)).fetchone()
            if row is None or row[0] != expected_revision:
                raise RevisionConflict(rec.id, expected_revision, row[0] if row else None)
            now = time.time()
            if calibration is not None:
                cal_id = self._insert_calibration(conn, calibration, now)
                rec.calibration_id = cal_id
            cur = conn.execute(SQL.update_session, (now, new_rev, rec.state, _body(rec),
                                                    rec.id, expected_revision))
            if cur.rowcount != 1:  # cannot happen under the row lock; never write blindly
                raise RevisionConflict(rec.id, expected_revision, None)
            self._write_children(conn, rec)
        self._committed()
        rec.revision, rec.updated_at = new_rev, now
        return rec, cal_id

    def _write_children(self, conn, rec: SessionRec) -> None:
        conn.execute(SQL.delete_touches, (rec.id,))
        conn.execute(SQL.delete_stations, (rec.id,))
        touches = [(rec.id, phase, t.corner, json.dumps(asdict(t)))
                   for phase in PHASES for t in rec.touches_of(phase).values()]
        stations = [(rec.id, phase, s.name, json.dumps(asdict(s)))
                    for phase in PHASES for s in rec.stations_of(phase).values()]
        with conn.cursor() as cur:
            if touches:
                cur.executemany(SQL.insert_touch, touches)
            if stations:
                cur.executemany(SQL.insert_station, stations)

    def delete_session(self, session_id: str) -> bool:
        with self._tx() as conn:
            cur = conn.execute(SQL.delete_session, (session_id,))
            return cur.rowcount == 1

    # calibrations -----------------------------------------------------------------------
    @staticmethod
    def _lock_pair(conn, robot_id: str, camera_id: str) -> None:
        """Serialise accepts/activations of one (robot, camera) across all servers."""
        conn.execute("SELECT pg_advisory_xact_lock(hashtextextended(%s, 0))",
                     (f"{robot_id}\x1f{camera_id}",))

    def _notify(self, conn, what: str, cal_id: int, robot_id: str, camera_id: str) -> None:
        conn.execute("SELECT pg_notify(%s, %s)", (CHANNEL, json.dumps(
            {"what": what, "calibration_id": cal_id, "robot_id": robot_id,
             "camera_id": camera_id, "cell_id": self.cell_id})))

    def _insert_calibration(self, conn, c: dict, now: float) -> int:
        self._lock_pair(conn, c["robot_id"], c["camera_id"])
        if c.get("name") is not None and conn.execute(SQL.name_taken, (c["name"],)).fetchone():
            raise NameTaken(c["name"])
        conn.execute(SQL.deactivate_pair, (c["robot_id"], c["camera_id"]))
        try:
            with conn.transaction():  # a savepoint: a name taken meanwhile is NameTaken
                cal_id = conn.execute(SQL.insert_calibration + " RETURNING id",
                                      store_sql.calibration_args(c, now, self.cell_id)
                                      ).fetchone()[0]
        except psycopg.errors.UniqueViolation:
            raise NameTaken(c["name"]) from None
        self._audit(conn, now, "accepted", c.get("accepted_by"), cal_id, c.get("session_id"),
                    c["robot_id"], c["camera_id"], {"name": c.get("name")})
        self._notify(conn, "accepted", cal_id, c["robot_id"], c["camera_id"])
        return int(cal_id)

    def _audit(self, conn, at, action, actor, cal_id, session_id, robot_id, camera_id, detail):
        conn.execute(SQL.insert_audit, store_sql.audit_args(
            at, self.cell_id, action, actor, cal_id, session_id, robot_id, camera_id, detail))

    def _select_cals(self, where: str, args: tuple) -> list[CalibrationRec]:
        with self._tx() as conn:
            rows = conn.execute(SQL.select_cals(where), args).fetchall()
        return [store_sql.calibration_from_row(r) for r in rows]

    def activate_calibration(self, calibration_id: int, actor: str | None = None):
        with self._tx() as conn:
            row = conn.execute(SQL.calibration_pair, (int(calibration_id),)).fetchone()
            if row is None:
                return None
            self._lock_pair(conn, row[0], row[1])
            conn.execute(SQL.deactivate_pair, (row[0], row[1]))
            conn.execute(SQL.activate, (int(calibration_id),))
            self._audit(conn, time.time(), "activated", actor, int(calibration_id), row[2],
                        row[0], row[1], {})
            self._notify(conn, "activated", int(calibration_id), row[0], row[1])
        return self.get_calibration(calibration_id)

    def list_audit(self, robot_id=None, camera_id=None, limit: int = 200) -> list[dict]:
        where, args = SQL.pair_where(robot_id, camera_id)
        with self._tx() as conn:
            rows = conn.execute(SQL.select_audit(where), (*args, int(limit))).fetchall()
        return [audit_row(r) for r in rows]

    # key/values (per cell) --------------------------------------------------------------
    def get_kv(self, key: str, default=None):
        with self._tx() as conn:
            row = conn.execute("SELECT value FROM kv WHERE cell_id=%s AND key=%s",
                               (self.cell_id or "", key)).fetchone()
        return json.loads(row[0]) if row else default

    def set_kv(self, key: str, value) -> None:
        with self._tx() as conn:
            conn.execute(
                "INSERT INTO kv(cell_id, key, value) VALUES (%s,%s,%s) "
                "ON CONFLICT (cell_id, key) DO UPDATE SET value=excluded.value",
                (self.cell_id or "", key, json.dumps(value)))
