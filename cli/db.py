"""``gantrycal db upgrade|status``: the store's schema migrations (backend/migrations).

Also the store flags shared with ``gantrycal registry``: ``--store URL`` (PostgreSQL, default
``$GANTRYCAL_STORE``) else the SQLite of ``--data-dir``. ``status`` exits 0 when the schema is
current, 1 when it is behind or newer than this code.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import EXIT_NEGATIVE, CommandError
from .say import say


def add_store_arguments(p) -> None:
    """``--store``, ``--data-dir``, ``--cell-id`` (defaults from the GANTRYCAL_* environment,
    applied by :func:`check_store_url`: an explicit ``--data-dir`` is not overridden by
    ``$GANTRYCAL_STORE``)."""
    p.add_argument("--store", default=None,
                   help="postgresql://user:pass@host/db (default $GANTRYCAL_STORE unless "
                   "--data-dir is given; else the SQLite of --data-dir)")
    p.add_argument("--data-dir", type=Path, default=None,
                   help="the cell's data dir (default $GANTRYCAL_DATA_DIR, else ./data)")
    p.add_argument("--cell-id", default=os.environ.get("GANTRYCAL_CELL_ID") or "desk",
                   help="written into the audit of an activation (default 'desk')")


def check_store_url(args) -> None:
    """Fill in the environment's defaults, then refuse a ``--store`` that is not a PostgreSQL
    URL (:class:`CommandError`)."""
    from backend.store import is_database_url

    if args.store is None and args.data_dir is None:
        args.store = os.environ.get("GANTRYCAL_STORE") or None
    if args.data_dir is None:
        args.data_dir = Path(os.environ.get("GANTRYCAL_DATA_DIR", "data"))
    if args.store and not is_database_url(args.store):
        raise store_url_refusal(args.store)


def store_url_refusal(url: str) -> CommandError:
    """The refusal of a ``--store`` that is not a PostgreSQL URL (also ``serve``'s)."""
    return CommandError(message_code="cli_store_url", params={"scheme": repr(url.split("://")[0])})


def add_parser(sub) -> None:
    p = sub.add_parser("db", help="schema migrations (gantrycal db upgrade|status)",
                       description="Schema migrations of the store.")
    dbsub = p.add_subparsers(dest="cmd", required=True)
    add_store_arguments(dbsub.add_parser("upgrade", help="apply the missing migrations"))
    add_store_arguments(dbsub.add_parser("status", help="show the schema version and the "
                                         "code's"))
    p.set_defaults(run=run)


def run(args) -> int:
    from backend import migrations
    from backend.store import is_database_url

    check_store_url(args)
    dialect = "postgresql" if is_database_url(args.store) else "sqlite"
    if args.cmd == "upgrade":
        before = _db_version(args, dialect)
        _upgrade(args, dialect)
        after = _db_version(args, dialect)
        print(say("cli_db_upgraded", where=_where(args), before=str(before), after=str(after),
                  n=str(after - before), know=str(migrations.code_version(dialect))))
        return 0
    have = _db_version(args, dialect)
    know = migrations.code_version(dialect)
    code = ("cli_db_current" if have == know else "cli_db_behind" if have < know
            else "cli_db_newer")
    print(say(code, where=_where(args), have=str(have), know=str(know),
              command="gantrycal db upgrade"))
    return 0 if have == know else EXIT_NEGATIVE


def _where(args) -> str:
    from backend.store import is_database_url

    if is_database_url(args.store):
        from backend.store_pg import safe_url

        return safe_url(args.store)
    return str(args.data_dir / "gantrycal.sqlite3")


def _upgrade(args, dialect: str) -> None:
    from backend import migrations

    if dialect == "sqlite":
        from backend.store import SqliteStore

        SqliteStore(args.data_dir).close()  # opening migrates
        return
    from backend.store_pg import connection, safe_url

    with connection(args.store) as conn:
        migrations.upgrade(conn, dialect, where=safe_url(args.store))


def _db_version(args, dialect: str) -> int:
    """The schema version without migrating anything."""
    from backend import migrations

    if dialect == "postgresql":
        from backend.store_pg import connection

        with connection(args.store) as conn:
            return migrations.db_version(conn, dialect)
    import sqlite3

    path = args.data_dir / "gantrycal.sqlite3"
    if not path.exists():
        return 0
    conn = sqlite3.connect(path)
    try:
        return migrations.db_version(conn, dialect)
    finally:
        conn.close()
