"""``gantrycal db upgrade|status``: the store's schema migrations (backend/migrations).

Also the store flags shared with ``gantrycal registry``: ``--store URL`` (PostgreSQL, default
``$GANTRYCAL_STORE``) else the SQLite of ``--data-dir``. ``status`` exits 0 when the schema is
current, 1 when it is behind or newer than this code.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import EXIT_NEGATIVE, CommandError


def add_store_arguments(p) -> None:
    """``--store``, ``--data-dir``, ``--cell-id`` (defaults from the GANTRYCAL_* environment)."""
    p.add_argument("--store", default=os.environ.get("GANTRYCAL_STORE"),
                   help="postgresql://user:pass@host/db (default $GANTRYCAL_STORE; "
                   "else the SQLite of --data-dir)")
    p.add_argument("--data-dir", type=Path,
                   default=Path(os.environ.get("GANTRYCAL_DATA_DIR", "data")),
                   help="the cell's data dir (default ./data)")
    p.add_argument("--cell-id", default=os.environ.get("GANTRYCAL_CELL_ID") or "desk",
                   help="written into the audit of an activation (default 'desk')")


def check_store_url(args) -> None:
    """Refuse a ``--store`` that is not a PostgreSQL URL (:class:`CommandError`)."""
    from backend.store import is_database_url

    if args.store and not is_database_url(args.store):
        raise CommandError(f"--store takes a postgresql://user:pass@host/db URL, not "
                           f"{args.store.split('://')[0]!r}; the SQLite store is --data-dir DIR")


def add_parser(sub) -> None:
    p = sub.add_parser("db", help="schema migrations (gantrycal db upgrade|status)",
                       description="Schema migrations of the store.")
    dbsub = p.add_subparsers(dest="cmd", required=True)
    for name, text in (("upgrade", "apply the missing migrations"),
                       ("status", "show the schema version and the code's")):
        add_store_arguments(dbsub.add_parser(name, help=text))
    p.set_defaults(run=run)


def run(args) -> int:
    from backend import migrations
    from backend.store import is_database_url

    dialect = "postgresql" if is_database_url(args.store) else "sqlite"
    check_store_url(args)
    if args.cmd == "upgrade":
        before = _db_version(args, dialect)
        _upgrade(args, dialect)
        after = _db_version(args, dialect)
        print(f"{_where(args)}: schema {before} → {after} "
              f"({after - before} migration(s) applied; code knows "
              f"{migrations.code_version(dialect)})")
        return 0
    have = _db_version(args, dialect)
    know = migrations.code_version(dialect)
    state = ("current" if have == know else "behind: run `gantrycal db upgrade`"
             if have < know else "NEWER than this gantrycal: upgrade gantrycal")
    print(f"{_where(args)}: schema {have}, code {know} ({state})")
    return 0 if have == know else EXIT_NEGATIVE


def _where(args) -> str:
    from backend.store import is_database_url

    if is_database_url(args.store):
        from backend.store_pg import safe_url

        return safe_url(args.store)
    return str(args.data_dir / "gantrycal.sqlite3")


def _upgrade(args, dialect: str) -> None:
    from backend import migrations
    from backend.store import StoreUnavailable

    if dialect == "sqlite":
        from backend.store import SqliteStore

        SqliteStore(args.data_dir).close()  # opening migrates
        return
    import psycopg

    from backend.store_pg import _CONNECT, _reason, safe_url

    try:
        with psycopg.connect(args.store, autocommit=True, **_CONNECT) as conn:
            migrations.upgrade(conn, dialect, where=safe_url(args.store))
    except (psycopg.OperationalError, psycopg.InterfaceError) as e:
        raise StoreUnavailable(f"cannot connect: {_reason(e)}",
                               where=safe_url(args.store)) from None


def _db_version(args, dialect: str) -> int:
    """The schema version without migrating anything."""
    from backend import migrations
    from backend.store import StoreUnavailable

    if dialect == "postgresql":
        import psycopg

        from backend.store_pg import _CONNECT, _reason, safe_url

        try:
            with psycopg.connect(args.store, autocommit=True, **_CONNECT) as conn:
                return migrations.db_version(conn, dialect)
        except (psycopg.OperationalError, psycopg.InterfaceError) as e:
            raise StoreUnavailable(f"cannot connect: {_reason(e)}",
                                   where=safe_url(args.store)) from None
    import sqlite3

    path = args.data_dir / "gantrycal.sqlite3"
    if not path.exists():
        return 0
    conn = sqlite3.connect(path)
    try:
        return migrations.db_version(conn, dialect)
    finally:
        conn.close()
