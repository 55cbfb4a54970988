"""Persistence behind one interface: sessions, calibration history, small key/values, blobs.

:class:`Store` is the interface; :class:`SqliteStore` the embedded default (SQLite in WAL mode
with ``synchronous=FULL`` under ``data_dir``). Images and clouds are content-hashed files written
atomically (temp file + fsync + rename + directory fsync) *before* the row that names them is
committed, so a ``kill -9`` at any moment leaves either the old or the new session, never a row
pointing at a half-written file. :class:`backend.store_pg.PostgresStore` implements the same
methods on a server database shared by many cells (``open_store`` picks the implementation from
a URL); both schemas come from the versioned files in ``backend/migrations``.

Blobs are shared by content (two sessions that upload the same cloud name one file), so a blob
is removed only by :meth:`Store.collect_blobs`, never with the session that named it: it
deletes the files that no row of any table names any more (sessions, stations, calibrations,
key/values), except those written since their row was last committed (in flight). One server
process per data dir (the in-flight record lives in that process).

Registry records (calibrations, the audit of accepts and activations) carry the ``cell_id`` of
the server that wrote them.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sqlite3
import threading
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from calib_core.errors import InternalError, InvalidValueError

from . import migrations, store_sql

PHASES = ("calibration", "verification")


class RevisionConflict(Exception):
    """The session changed since ``expected_revision`` was read."""

    def __init__(self, session_id: str, expected: int, actual: int | None) -> None:
        super().__init__(f"session {session_id} is at revision {actual}, not {expected}")
        self.session_id, self.expected, self.actual = session_id, expected, actual


class NameTaken(Exception):
    """Another calibration already has this name (a concurrent accept took it)."""

    def __init__(self, name: str) -> None:
        super().__init__(f"a calibration named {name!r} already exists")
        self.name = name


class BlobMissing(FileNotFoundError):
    """A record names a capture file this cell's data dir does not have: on a shared database
    the captures stay on the cell that took them."""

    def __init__(self, name: str, blob_dir: Path, cell_id: str | None) -> None:
        super().__init__(f"capture file {name} is not in {blob_dir}")
        self.name, self.blob_dir, self.cell_id = name, blob_dir, cell_id


class StoreUnavailable(Exception):
    """The database cannot be reached (or the connection broke mid-transaction, which then
    rolled back). ``reason`` says why; the request can be retried after ``retry_after_s``."""

    def __init__(self, reason: str, *, where: str = "", retry_after_s: int = 2,
                 outcome_unknown: bool = False) -> None:
        super().__init__(reason)
        self.reason, self.where, self.retry_after_s = reason, where, retry_after_s
        #: the connection broke while COMMIT was under way: the write may have gone through
        self.outcome_unknown = outcome_unknown


@dataclass
class TouchRec:
    corner: str
    base: list[float]
    source: str  # "typed" | "robot" | "sim" | "bundle"
    recorded_at: float
    stale: bool = False
    warnings: list[str] = field(default_factory=list)
    warning_items: list[dict] = field(default_factory=list)  # the warnings as sentences


@dataclass
class StationRec:
    name: str
    tcp: list[float]
    tcp_source: str  # "typed" | "robot" | "sim" | "bundle" | "folder"
    image_blob: str | None
    cloud_blob: str
    height: int
    width: int
    summary: dict[str, Any]
    recorded_at: float
    stale: bool = False
    seq: int = 0


@dataclass
class SessionRec:
    id: str
    created_at: float
    updated_at: float
    revision: int
    state: str
    setup: dict[str, Any]
    touches: dict[str, TouchRec] = field(default_factory=dict)
    stations: dict[str, StationRec] = field(default_factory=dict)
    verification_touches: dict[str, TouchRec] = field(default_factory=dict)
    verification_stations: dict[str, StationRec] = field(default_factory=dict)
    result: dict[str, Any] | None = None
    result_info: dict[str, Any] = field(default_factory=dict)
    result_stale: bool = False
    verification: dict[str, Any] | None = None
    verification_stale: bool = False
    verification_started: bool = False
    stale: list[dict[str, str]] = field(default_factory=list)
    calibration_id: int | None = None
    #: phase ("calibration", "verification") → the touches checked against the board geometry
    #: (calib_core.diagnostics.check_touches as JSON, one entry per corner), from two corners on
    touch_checks: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    #: the one-click fixes applied to this session, oldest first (backend.fixes.apply: code,
    #: action, changes, applied_at (s since the epoch), revision, label, done)
    fixes_applied: list[dict[str, Any]] = field(default_factory=list)
    #: a bundle import in progress (backend/bundles.py): set at its creation, cleared by its
    #: last write; a session still importing when the server starts was cut off by a kill
    #: and is dropped (a bundle that does not go through leaves nothing)
    importing: bool = False

    def touches_of(self, phase: str) -> dict[str, TouchRec]:
        return self.touches if phase == "calibration" else self.verification_touches

    def stations_of(self, phase: str) -> dict[str, StationRec]:
        return self.stations if phase == "calibration" else self.verification_stations


@dataclass
class CalibrationRec:
    id: int
    session_id: str | None
    robot_id: str
    camera_id: str
    name: str | None
    accepted_at: float
    accepted_by: str | None
    method: str
    lift: str
    cam2tool: list[list[float]]
    result: dict[str, Any]
    verification: dict[str, Any] | None
    active: bool
    cell_id: str | None = None  # the cell (server) that accepted it

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Store:
    """Interface of every store. Methods are thread-safe; each write is one transaction."""

    kind = "none"
    #: the cell (server) this store writes as; shown in the registry's records and audit
    cell_id: str | None = None
    #: the store was opened instead of the configured one (the reason, for /health)
    fallback_reason: str | None = None

    def describe(self) -> dict[str, Any]:
        """What /health says about the store."""
        return {"kind": self.kind, "cell_id": self.cell_id,
                "fallback": self.fallback_reason is not None, "reason": self.fallback_reason}

    @property
    def caching_safe(self) -> bool:
        """True while every change of the active calibrations reaches
        :meth:`watch_calibrations` listeners (so answers may be cached until they fire)."""
        return True

    def watch_calibrations(self, fn) -> None:
        """Call ``fn()`` after the active calibrations may have changed outside this store
        object (another server on the same database). One process alone: never."""

    def changed_elsewhere(self) -> bool:
        """True if another connection committed since the last call (cheap; polled by the
        /transform cache of a store without change notifications)."""
        return False

    # blobs ------------------------------------------------------------------------------
    def put_blob(self, data: bytes, suffix: str = ".npy") -> str:
        raise NotImplementedError

    def blob_path(self, name: str) -> Path:
        raise NotImplementedError

    def read_blob(self, name: str) -> bytes:
        return self.blob_path(name).read_bytes()

    def collect_blobs(self) -> tuple[int, int]:
        """Delete blob files no longer referenced anywhere; returns (files, bytes) removed."""
        raise NotImplementedError

    # sessions ---------------------------------------------------------------------------
    def create_session(self, rec: SessionRec) -> SessionRec:
        raise NotImplementedError

    def load_session(self, session_id: str) -> SessionRec | None:
        raise NotImplementedError

    def list_sessions(self) -> list[dict[str, Any]]:
        raise NotImplementedError

    def save_session(
        self, rec: SessionRec, expected_revision: int, calibration: dict | None = None
    ) -> tuple[SessionRec, int | None]:
        """Write ``rec`` as revision ``expected_revision + 1`` (and optionally add + activate a
        calibration in the same transaction). Raises :class:`RevisionConflict`."""
        raise NotImplementedError

    def delete_session(self, session_id: str) -> bool:
        raise NotImplementedError

    # calibrations -----------------------------------------------------------------------
    def list_calibrations(self, robot_id=None, camera_id=None) -> list[CalibrationRec]:
        raise NotImplementedError

    def get_calibration(self, calibration_id: int) -> CalibrationRec | None:
        raise NotImplementedError

    def find_calibration_by_name(self, name: str) -> CalibrationRec | None:
        raise NotImplementedError

    def active_calibrations(self, robot_id=None, camera_id=None) -> list[CalibrationRec]:
        raise NotImplementedError

    def activate_calibration(self, calibration_id: int, actor: str | None = None
                             ) -> CalibrationRec | None:
        raise NotImplementedError

    def list_audit(self, robot_id=None, camera_id=None, limit: int = 200) -> list[dict]:
        """Accepts and activations, newest first: at, cell_id, action, actor, calibration."""
        raise NotImplementedError

    # key/values -------------------------------------------------------------------------
    def get_kv(self, key: str, default=None):
        raise NotImplementedError

    def set_kv(self, key: str, value) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass


def is_database_url(s: str | Path | None) -> bool:
    return str(s or "").startswith(("postgres://", "postgresql://"))


def open_store(url_or_dir: str | Path, *, data_dir: str | Path | None = None,
               cell_id: str | None = None, fallback_sqlite: bool = False,
               upgrade: bool = False) -> Store:
    """``postgresql://...``: :class:`backend.store_pg.PostgresStore` (blobs under ``data_dir``);
    anything else is a data dir (SQLite, migrated on open). ``fallback_sqlite``: when the
    database cannot be reached, open ``data_dir``'s SQLite instead and say so in
    :meth:`Store.describe`. A server schema older than the code is refused unless ``upgrade``
    (``gantrycal db upgrade``); a newer one always."""
    s = str(url_or_dir)
    if not is_database_url(s):
        return SqliteStore(Path(s), cell_id=cell_id)
    from .store_pg import PostgresStore

    if data_dir is None:
        raise InvalidValueError(message_code="err_store_pg_data_dir",
                                hint_code="hint_store_data_dir", field="data_dir")
    try:
        return PostgresStore(s, Path(data_dir), cell_id=cell_id, upgrade=upgrade)
    except StoreUnavailable as e:
        if not fallback_sqlite:
            raise
        st = SqliteStore(Path(data_dir), cell_id=cell_id)
        st.fallback_reason = f"{e.where or 'the database'} unreachable at start-up: {e.reason}"
        return st

#: the shared statements (backend/store_sql.py) as sqlite3 runs them
SQL = store_sql.Statements(store_sql.SQLITE)

# a blob name as put_blob makes it: sha256 hex + suffix
_BLOB_NAME = re.compile(r"[0-9a-f]{64}\.[A-Za-z0-9]{1,8}")
# a blob written this long ago whose row never got committed (failed request) is collectable
_IN_FLIGHT_S = 3600.0
# every text column that may name a blob: whatever names one keeps it
_BLOB_REFERENCES = (
    "SELECT body FROM sessions", "SELECT body FROM stations", "SELECT body FROM touches",
    "SELECT result FROM calibrations", "SELECT verification FROM calibrations",
    "SELECT value FROM kv",
)

_SESSION_BODY_FIELDS = (
    "setup", "result", "result_info", "result_stale", "verification", "verification_stale",
    "verification_started", "stale", "calibration_id", "touch_checks", "fixes_applied",
    "importing",
)


class CalibrationLookups:
    """The calibration reads every SQL store answers alike: one ``_select_cals(where, args)``
    per store (its connection and locking), the statements of its dialect in ``sql``."""

    sql: store_sql.Statements

    def _select_cals(self, where: str, args: tuple) -> list[CalibrationRec]:
        raise NotImplementedError

    def list_calibrations(self, robot_id=None, camera_id=None):
        return self._select_cals(*self.sql.pair_where(robot_id, camera_id))

    def get_calibration(self, calibration_id: int):
        cals = self._select_cals(self.sql.by("id"), (int(calibration_id),))
        return cals[0] if cals else None

    def find_calibration_by_name(self, name: str):
        cals = self._select_cals(self.sql.by("name"), (name,))
        return cals[0] if cals else None

    def active_calibrations(self, robot_id=None, camera_id=None):
        return self._select_cals(*self.sql.pair_where(robot_id, camera_id, active=True))


class BlobFiles:
    """Content-hashed blob files under ``blob_dir`` (shared by both stores). The subclass sets
    ``_lock`` and ``blob_dir``, calls :meth:`_init_blobs`, yields every text column that may
    name a blob from :meth:`_reference_texts` and calls :meth:`_committed` after each commit."""

    def _init_blobs(self, create: bool = True) -> None:
        if create:  # else made by the first put_blob
            self.blob_dir.mkdir(parents=True, exist_ok=True)
        # blob name → time.monotonic() of each put_blob whose row is not committed yet; the
        # thread that wrote a blob commits its row (one request, one thread) and releases it
        self._in_flight: dict[str, list[float]] = {}
        self._mine = threading.local()

    def _reference_texts(self):
        raise NotImplementedError

    def read_blob(self, name: str) -> bytes:
        try:
            return self.blob_path(name).read_bytes()
        except FileNotFoundError:
            raise BlobMissing(name, self.blob_dir, self.cell_id) from None

    # blobs ------------------------------------------------------------------------------
    def _pin(self, name: str) -> None:
        """``name`` is this thread's until its row commits (before any exists() check:
        collect_blobs skips it from now on)."""
        with self._lock:
            t = time.monotonic()
            self._in_flight.setdefault(name, []).append(t)
            if not hasattr(self._mine, "pins"):
                self._mine.pins = []
            self._mine.pins.append((name, t))

    def put_blob(self, data: bytes, suffix: str = ".npy") -> str:
        digest = hashlib.sha256(data).hexdigest()
        name = digest + suffix
        path = self.blob_path(name)
        self._pin(name)
        if path.exists() and path.stat().st_size == len(data):
            return name
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.parent / f".tmp-{uuid.uuid4().hex}"
        try:
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        _fsync_dir(path.parent)
        return name

    def blob_path(self, name: str) -> Path:
        if not name or "/" in name or "\\" in name or name.startswith("."):
            raise InvalidValueError(message_code="err_blob_name", params={"name": repr(name)})
        return self.blob_dir / name[:2] / name

    @property
    def staging_root(self) -> Path:
        """Where workers prepare blob files for this store (backend/staging.py): on the blobs'
        file system, so that :meth:`adopt_blob` is a rename."""
        return self.blob_dir.parent / "staging"

    def adopt_blob(self, staged: Path) -> str:
        """A blob file a worker wrote and fsynced (``staging.stage_blob``: named by its sha256 +
        suffix) moved into the store, as :meth:`put_blob` would have stored its bytes (the
        server's threads never copy the bytes); returns its name."""
        name = staged.name
        if not _BLOB_NAME.fullmatch(name):
            # internal: the names come from our own worker's stage_blob
            raise InternalError(f"staged file {name!r} is not named as a blob")
        path = self.blob_path(name)
        self._pin(name)
        if path.exists() and path.stat().st_size == staged.stat().st_size:
            return name
        path.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staged, path)
        _fsync_dir(path.parent)
        return name

    def _committed(self) -> None:
        """This thread's row is committed: the blobs it wrote are named there now."""
        with self._lock:
            for name, t in getattr(self._mine, "pins", ()):
                times = self._in_flight.get(name, [])
                if t in times:
                    times.remove(t)
                if not times:
                    self._in_flight.pop(name, None)
            self._mine.pins = []

    def collect_blobs(self) -> tuple[int, int]:
        # under the store lock: no row can be written and no blob claimed by put_blob between
        # reading the references and unlinking (each unlink is atomic; a reader holding the
        # file open keeps its data)
        removed, freed = 0, 0
        with self._lock:
            referenced: set[str] = set()
            for text in self._reference_texts():
                if text:
                    referenced.update(_BLOB_NAME.findall(text))
            now = time.monotonic()
            for name, times in list(self._in_flight.items()):
                times[:] = [t for t in times if now - t <= _IN_FLIGHT_S]
                if not times:
                    del self._in_flight[name]
            keep = referenced | self._in_flight.keys()
            subs = sorted(self.blob_dir.iterdir()) if self.blob_dir.is_dir() else []
            for sub in subs:
                if not sub.is_dir() or len(sub.name) != 2:
                    continue
                changed = False
                for path in sub.iterdir():
                    if not _BLOB_NAME.fullmatch(path.name) or path.name in keep:
                        continue  # not a blob (temp files are put_blob's), or still named
                    try:
                        size = path.stat().st_size
                        path.unlink()
                    except FileNotFoundError:
                        continue
                    removed, freed, changed = removed + 1, freed + size, True
                if changed:
                    _fsync_dir(sub)
        return removed, freed


class SqliteStore(CalibrationLookups, BlobFiles, Store):
    """SQLite (WAL, synchronous=FULL) + content-hashed blob files under ``data_dir``."""

    kind = "sqlite"
    sql = SQL

    def __init__(self, data_dir: Path, cell_id: str | None = None) -> None:
        self.data_dir = Path(data_dir)
        self.blob_dir = self.data_dir / "blobs"
        self.cell_id = cell_id
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.db_path = self.data_dir / "gantrycal.sqlite3"
        self._lock = threading.RLock()
        self._db = sqlite3.connect(
            self.db_path, check_same_thread=False, isolation_level=None, timeout=30
        )
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute("PRAGMA foreign_keys=ON")
        try:  # the same numbered migrations as PostgreSQL; a newer schema is refused
            migrations.upgrade(self._db, "sqlite", where=str(self.db_path))
        except BaseException:
            self._db.close()
            raise
        self._init_blobs()
        # the main connection's data_version moves only when *another* connection commits
        # (`gantrycal registry activate` in another process), not for this store's own writes
        # (robot TCP flushes, captures): those must not empty the /transform cache
        self._data_version = self._db.execute("PRAGMA data_version").fetchone()[0]
        self._version_polled = time.monotonic()

    def changed_elsewhere(self) -> bool:
        # at most every 0.1 s and never waiting (called by /transform on the event loop): with
        # a write in progress the lock is taken, and the question is asked again next time
        now = time.monotonic()
        if now - self._version_polled < 0.1 or not self._lock.acquire(blocking=False):
            return False
        try:
            self._version_polled = now
            v = self._db.execute("PRAGMA data_version").fetchone()[0]
        finally:
            self._lock.release()
        changed, self._data_version = v != self._data_version, v
        return changed

    def _reference_texts(self):
        for query in _BLOB_REFERENCES:
            for (text,) in self._db.execute(query):
                yield text

    # sessions ---------------------------------------------------------------------------
    def create_session(self, rec: SessionRec) -> SessionRec:
        with self._lock, _tx(self._db) as db:
            db.execute(SQL.insert_session, (rec.id, rec.created_at, rec.updated_at,
                                            rec.revision, rec.state, _body(rec), self.cell_id))
            self._write_children(db, rec)
        self._committed()
        return rec

    def load_session(self, session_id: str) -> SessionRec | None:
        with self._lock:
            row = self._db.execute(
                f"SELECT {store_sql.SESSION_COLS} FROM sessions WHERE id=?", (session_id,)
            ).fetchone()
            if row is None:
                return None
            touches = self._db.execute(
                "SELECT phase, body FROM touches WHERE session_id=?", (session_id,)
            ).fetchall()
            stations = self._db.execute(
                "SELECT phase, body FROM stations WHERE session_id=?", (session_id,)
            ).fetchall()
        return store_sql.session_from_rows(row, touches, stations)

    def list_sessions(self) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute(SQL.list_sessions).fetchall()
        return [store_sql.session_summary(r) for r in rows]

    def save_session(self, rec, expected_revision, calibration=None):
        new_rev = expected_revision + 1
        cal_id = None
        with self._lock, _tx(self._db) as db:
            now = time.time()
            if calibration is not None:
                cal_id = self._insert_calibration(db, calibration, now)
                rec.calibration_id = cal_id
            cur = db.execute(SQL.update_session, (now, new_rev, rec.state, _body(rec), rec.id,
                                                  expected_revision))
            if cur.rowcount != 1:
                row = db.execute(SQL.session_revision, (rec.id,)).fetchone()
                raise RevisionConflict(rec.id, expected_revision, row[0] if row else None)
            self._write_children(db, rec)
        self._committed()
        rec.revision, rec.updated_at = new_rev, now
        return rec, cal_id

    def _write_children(self, db, rec: SessionRec) -> None:
        db.execute(SQL.delete_touches, (rec.id,))
        db.execute(SQL.delete_stations, (rec.id,))
        for phase in PHASES:
            db.executemany(SQL.insert_touch, [(rec.id, phase, t.corner, json.dumps(asdict(t)))
                                              for t in rec.touches_of(phase).values()])
            db.executemany(SQL.insert_station, [(rec.id, phase, s.name, json.dumps(asdict(s)))
                                                for s in rec.stations_of(phase).values()])

    def delete_session(self, session_id: str) -> bool:
        with self._lock, _tx(self._db) as db:
            cur = db.execute(SQL.delete_session, (session_id,))
            return cur.rowcount == 1

    # calibrations -----------------------------------------------------------------------
    def _insert_calibration(self, db, c: dict, now: float) -> int:
        db.execute(SQL.deactivate_pair, (c["robot_id"], c["camera_id"]))
        if c.get("name") is not None and db.execute(SQL.name_taken, (c["name"],)).fetchone():
            raise NameTaken(c["name"])
        cur = db.execute(SQL.insert_calibration,
                         store_sql.calibration_args(c, now, self.cell_id))
        cal_id = int(cur.lastrowid)
        self._audit(db, now, "accepted", c.get("accepted_by"), cal_id, c.get("session_id"),
                    c["robot_id"], c["camera_id"], {"name": c.get("name")})
        return cal_id

    def _audit(self, db, at, action, actor, cal_id, session_id, robot_id, camera_id, detail):
        db.execute(SQL.insert_audit, store_sql.audit_args(
            at, self.cell_id, action, actor, cal_id, session_id, robot_id, camera_id, detail))

    def list_audit(self, robot_id=None, camera_id=None, limit: int = 200) -> list[dict]:
        where, args = SQL.pair_where(robot_id, camera_id)
        with self._lock:
            rows = self._db.execute(SQL.select_audit(where), (*args, int(limit))).fetchall()
        return [audit_row(r) for r in rows]

    def _select_cals(self, where: str, args: tuple) -> list[CalibrationRec]:
        with self._lock:
            rows = self._db.execute(SQL.select_cals(where), args).fetchall()
        return [store_sql.calibration_from_row(r) for r in rows]

    def activate_calibration(self, calibration_id: int, actor: str | None = None):
        with self._lock, _tx(self._db) as db:
            row = db.execute(SQL.calibration_pair, (calibration_id,)).fetchone()
            if row is None:
                return None
            # two statements: the one-active index is checked row by row
            db.execute(SQL.deactivate_pair, (row[0], row[1]))
            db.execute(SQL.activate, (calibration_id,))
            self._audit(db, time.time(), "activated", actor, int(calibration_id), row[2],
                        row[0], row[1], {})
        return self.get_calibration(calibration_id)

    # key/values -------------------------------------------------------------------------
    def get_kv(self, key: str, default=None):
        with self._lock:
            row = self._db.execute("SELECT value FROM kv WHERE key=?", (key,)).fetchone()
        return json.loads(row[0]) if row else default

    def set_kv(self, key: str, value) -> None:
        with self._lock, _tx(self._db) as db:
            db.execute(
                "INSERT INTO kv(key, value) VALUES (?, ?) "
                "ON CONFLICT(key) DO UPDATE SET value=excluded.value",
                (key, json.dumps(value)),
            )

    def close(self) -> None:
        with self._lock:
            self._db.close()


class _tx:
    """BEGIN IMMEDIATE … COMMIT (ROLLBACK on error) on an autocommit connection."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self.db = db

    def __enter__(self) -> sqlite3.Connection:
        self.db.execute("BEGIN IMMEDIATE")
        return self.db

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.db.execute("COMMIT")
        else:
            self.db.execute("ROLLBACK")


def audit_row(row) -> dict[str, Any]:
    """One audit row (columns as ``store_sql.AUDIT_COLS``) as a dict."""
    from .store_sql import AUDIT_COLS

    keys = [k.strip() for k in AUDIT_COLS.split(",")]
    d = dict(zip(keys, row, strict=True))
    d["detail"] = json.loads(d["detail"]) if d["detail"] else {}
    return d


def _body(rec: SessionRec) -> str:
    return json.dumps({k: getattr(rec, k) for k in _SESSION_BODY_FIELDS})


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
