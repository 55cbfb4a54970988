"""Versioned schema migrations for both stores: ``<dialect>/NNNN_name.sql``, one table that
records what ran.

Each dialect (``sqlite``, ``postgresql``) has the same numbered files; ``schema_migrations``
holds ``(version, name, applied_at)`` per applied file. :func:`upgrade` applies the missing
files in order, each in one transaction with its row (PostgreSQL: under an advisory lock, so
two servers upgrading at once apply each file once). :func:`check` refuses a database whose
schema is newer than this code (:class:`SchemaTooNew`) or, where asked, older
(:class:`SchemaBehind`: run ``gantrycal db upgrade``).
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from importlib import resources

from calib_core.errors import InternalError
from calib_core.messages import english

DIALECTS = ("sqlite", "postgresql")
_FILE = re.compile(r"(\d{4})_([a-z0-9_]+)\.sql")
# pg_advisory_xact_lock key of the upgrade ("gcal" in ASCII)
_PG_LOCK = 0x6763616C

_TABLE = ("CREATE TABLE IF NOT EXISTS schema_migrations (version INTEGER PRIMARY KEY, "
          "name TEXT NOT NULL, applied_at {real} NOT NULL)")


@dataclass(frozen=True)
class Migration:
    version: int
    name: str
    sql: str


class SchemaError(Exception):
    """The database's schema and this code do not fit; ``str()`` says what to do."""

    def __init__(self, message: str | None = None, *, code: str, db_version: int,
                 code_version: int, message_code: str | None = None,
                 params: dict[str, str] | None = None):
        # the English of a catalog sentence; message_code + params for translated UIs
        self.message_code, self.params = message_code, dict(params or {})
        super().__init__(english(message_code, params, message) if message_code else message)
        self.code, self.db_version, self.code_version = code, db_version, code_version


class SchemaTooNew(SchemaError):
    pass


class SchemaBehind(SchemaError):
    pass


def migrations(dialect: str) -> list[Migration]:
    """The migration files of ``dialect``, in version order."""
    if dialect not in DIALECTS:
        # internal: every caller passes the literal "sqlite" or "postgresql" (store.py,
        # store_pg.py, cli/db.py picks one of the two from is_database_url)
        raise InternalError(f"unknown dialect {dialect!r}")
    out = []
    for f in resources.files(__package__).joinpath(dialect).iterdir():
        m = _FILE.fullmatch(f.name)
        if m:
            out.append(Migration(int(m.group(1)), m.group(2), f.read_text("utf-8")))
    out.sort(key=lambda m: m.version)
    if [m.version for m in out] != list(range(1, len(out) + 1)):
        # internal: the migration files ship inside this package; a gap is a packaging bug
        raise InternalError(f"{dialect} migrations are not numbered 1..n: "
                            f"{[m.version for m in out]}")
    return out


def code_version(dialect: str = "sqlite") -> int:
    """The newest schema version this code knows."""
    return len(migrations(dialect))


def _cursor_rows(conn, sql: str):
    return conn.execute(sql).fetchall()


def db_version(conn, dialect: str) -> int:
    """The schema version of the database behind ``conn`` (0: never migrated)."""
    if dialect == "sqlite":
        has = _cursor_rows(conn, "SELECT 1 FROM sqlite_master WHERE type='table' "
                           "AND name='schema_migrations'")
    else:
        has = _cursor_rows(conn, "SELECT 1 FROM information_schema.tables "
                           "WHERE table_schema = current_schema() "
                           "AND table_name = 'schema_migrations'")
    if not has:
        return 0
    row = _cursor_rows(conn, "SELECT COALESCE(MAX(version), 0) FROM schema_migrations")
    return int(row[0][0])


def check(conn, dialect: str, *, where: str, allow_behind: bool = True) -> int:
    """The database's version, or :class:`SchemaTooNew` / :class:`SchemaBehind`."""
    have, know = db_version(conn, dialect), code_version(dialect)
    if have > know:
        raise SchemaTooNew(
            message_code="err_schema_too_new",
            params={"where": where, "have": str(have), "know": str(know)},
            code="schema_too_new", db_version=have, code_version=know)
    if have < know and not allow_behind:
        raise SchemaBehind(
            message_code="err_schema_behind",
            params={"where": where, "have": str(have), "know": str(know)},
            code="schema_behind", db_version=have, code_version=know)
    return have


def upgrade(conn, dialect: str, *, where: str) -> list[Migration]:
    """Apply the missing migrations; returns those applied (refuses a newer schema)."""
    if dialect == "sqlite":
        return _upgrade_sqlite(conn, where)
    return _upgrade_pg(conn, where)


def _upgrade_sqlite(conn, where: str) -> list[Migration]:
    # conn is an autocommit sqlite3 connection (isolation_level=None)
    conn.execute(_TABLE.format(real="REAL"))
    done = []
    for m in migrations("sqlite"):
        conn.execute("BEGIN IMMEDIATE")
        try:
            have = check(conn, "sqlite", where=where)
            if m.version <= have:
                conn.execute("ROLLBACK")
                continue
            for stmt in _statements(m.sql):
                conn.execute(stmt)
            conn.execute("INSERT INTO schema_migrations(version, name, applied_at) "
                         "VALUES (?,?,?)", (m.version, m.name, time.time()))
            conn.execute("COMMIT")
        except BaseException:
            if conn.in_transaction:
                conn.execute("ROLLBACK")
            raise
        done.append(m)
    check(conn, "sqlite", where=where)
    return done


def _upgrade_pg(conn, where: str) -> list[Migration]:
    # conn is a psycopg connection; all files in one transaction (DDL is transactional there)
    with conn.transaction():
        conn.execute("SELECT pg_advisory_xact_lock(%s)", (_PG_LOCK,))
        conn.execute(_TABLE.format(real="DOUBLE PRECISION"))
        have = check(conn, "postgresql", where=where)
        done = []
        for m in migrations("postgresql"):
            if m.version <= have:
                continue
            conn.execute(m.sql)
            conn.execute("INSERT INTO schema_migrations(version, name, applied_at) "
                         "VALUES (%s,%s,%s)", (m.version, m.name, time.time()))
            done.append(m)
    return done


def _statements(sql: str) -> list[str]:
    """Split a migration file into statements (no ';' inside the files' literals)."""
    body = "\n".join(line for line in sql.splitlines() if not line.lstrip().startswith("--"))
    return [s.strip() for s in body.split(";") if s.strip()]
