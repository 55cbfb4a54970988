"""``gantrycal db …`` and ``gantrycal registry …``: the store from a desk, without a server.

``gantrycal db upgrade|status [--store URL | --data-dir DIR]`` applies / shows the schema
migrations (backend/migrations). ``gantrycal registry list|show|activate|audit|export`` reads and
changes the calibration registry: the same store the servers use (``--store`` /
``$GANTRYCAL_STORE``, else the SQLite of ``--data-dir``). An activation on PostgreSQL reaches
every server's ``/transform`` through NOTIFY; on SQLite the server of that data dir sees the
commit at its next ``/transform`` (``PRAGMA data_version``). Exit codes: 0 done, 1 not found,
2 bad use / store unreachable / schema mismatch.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from . import migrations
from .store import StoreUnavailable, is_database_url, open_store


def _store_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--store", default=os.environ.get("GANTRYCAL_STORE"),
                   help="postgresql://user:pass@host/db (default $GANTRYCAL_STORE; "
                   "else the SQLite of --data-dir)")
    p.add_argument("--data-dir", type=Path,
                   default=Path(os.environ.get("GANTRYCAL_DATA_DIR", "data")),
                   help="the cell's data dir (default ./data)")
    p.add_argument("--cell-id", default=os.environ.get("GANTRYCAL_CELL_ID") or "desk",
                   help="written into the audit of an activation (default 'desk')")


def _open(args, upgrade: bool = False):
    _check_url(args)
    target = args.store if args.store else args.data_dir
    return open_store(target, data_dir=args.data_dir, cell_id=args.cell_id, upgrade=upgrade)


def _check_url(args) -> None:
    if args.store and not is_database_url(args.store):
        raise ValueError(f"--store takes a postgresql://user:pass@host/db URL, not "
                         f"{args.store.split('://')[0]!r}; the SQLite store is --data-dir DIR")


def _fail(prog: str, e: Exception) -> int:
    if isinstance(e, StoreUnavailable):
        print(f"{prog}: cannot reach {e.where or 'the database'}: {e.reason}", file=sys.stderr)
    else:
        print(f"{prog}: {e}", file=sys.stderr)
    return 2


def db_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="gantrycal db",
                                description="Schema migrations of the store.")
    sub = p.add_subparsers(dest="cmd", required=True)
    for name, text in (("upgrade", "apply the missing migrations"),
                       ("status", "show the schema version and the code's")):
        _store_args(sub.add_parser(name, help=text))
    args = p.parse_args(argv)
    prog = f"gantrycal db {args.cmd}"
    dialect = "postgresql" if is_database_url(args.store) else "sqlite"
    try:
        _check_url(args)
        if args.cmd == "upgrade":
            before = _db_version(args, dialect)
            _upgrade(args, dialect)
            after = _db_version(args, dialect)
            print(f"{_where(args)}: schema {before} → {after} "
                  f"({after - before} migration(s) applied; code knows "
                  f"{migrations.code_version(dialect)})")
        else:
            have = _db_version(args, dialect)
            know = migrations.code_version(dialect)
            state = ("current" if have == know else "behind: run `gantrycal db upgrade`"
                     if have < know else "NEWER than this gantrycal: upgrade gantrycal")
            print(f"{_where(args)}: schema {have}, code {know} ({state})")
            return 0 if have == know else 1
    except (StoreUnavailable, migrations.SchemaError, ValueError) as e:
        return _fail(prog, e)
    return 0


def _where(args) -> str:
    if is_database_url(args.store):
        from .store_pg import safe_url

        return safe_url(args.store)
    return str(args.data_dir / "gantrycal.sqlite3")


def _upgrade(args, dialect: str) -> None:
    if dialect == "sqlite":
        from .store import SqliteStore

        SqliteStore(args.data_dir).close()  # opening migrates
        return
    import psycopg

    from .store_pg import _CONNECT, _reason, safe_url

    try:
        with psycopg.connect(args.store, autocommit=True, **_CONNECT) as conn:
            migrations.upgrade(conn, dialect, where=safe_url(args.store))
    except (psycopg.OperationalError, psycopg.InterfaceError) as e:
        raise StoreUnavailable(f"cannot connect: {_reason(e)}",
                               where=safe_url(args.store)) from None


def _db_version(args, dialect: str) -> int:
    """The schema version without migrating anything."""
    if dialect == "postgresql":
        import psycopg

        from .store_pg import _CONNECT, _reason, safe_url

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


def _cal_line(c) -> str:
    v = c.verification or {}
    mx = v.get("max_mm")
    when = time.strftime("%Y-%m-%d %H:%M", time.gmtime(c.accepted_at))
    return (f"{c.id:>5} {'*' if c.active else ' '} {c.robot_id:<12} {c.camera_id:<12} "
            f"{(c.name or '-'):<16} {when}Z  {(c.accepted_by or '-'):<10} "
            f"{(c.cell_id or '-'):<10} {c.method:<5} "
            f"{'-' if mx is None else f'{mx:.3f}':>7}")


_HEAD = (f"{'id':>5} A {'robot':<12} {'camera':<12} {'name':<16} {'accepted (UTC)':<18} "
         f"{'by':<10} {'cell':<10} {'meth':<5} {'max_mm':>7}")


def registry_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="gantrycal registry",
        description="The calibration registry: which calibration is active on which "
        "robot/camera, who accepted it, when, on which cell, with what verification.")
    sub = p.add_subparsers(dest="cmd", required=True)
    q = sub.add_parser("list", help="calibrations, newest first (* = active)")
    q.add_argument("--robot")
    q.add_argument("--camera")
    q.add_argument("--active", action="store_true", help="only the active ones")
    q.add_argument("--json", action="store_true")
    q = sub.add_parser("show", help="one calibration (id or name) with its audit")
    q.add_argument("calibration", help="id or name")
    q = sub.add_parser("activate", help="make a calibration the active one of its pair")
    q.add_argument("calibration", help="id or name")
    q.add_argument("--by", help="who does it (written into the audit)")
    q = sub.add_parser("audit", help="accepts and activations, newest first")
    q.add_argument("--robot")
    q.add_argument("--camera")
    q.add_argument("--limit", type=int, default=50)
    q = sub.add_parser("export", help="the registry as one JSON document")
    q.add_argument("--robot")
    q.add_argument("--camera")
    q.add_argument("--active", action="store_true", help="only the active calibrations")
    q.add_argument("-o", "--output", type=Path, help="write here (default: stdout)")
    for q in sub.choices.values():
        _store_args(q)
    args = p.parse_args(argv)
    prog = f"gantrycal registry {args.cmd}"
    try:
        st = _open(args)
    except (StoreUnavailable, migrations.SchemaError, ValueError) as e:
        return _fail(prog, e)
    try:
        return _registry(st, args, prog)
    except StoreUnavailable as e:
        return _fail(prog, e)
    finally:
        st.close()


def _find(st, ref: str):
    c = st.get_calibration(int(ref)) if ref.isdigit() else None
    return c or st.find_calibration_by_name(ref)


def _registry(st, args, prog: str) -> int:
    if args.cmd == "list":
        cals = (st.active_calibrations if args.active else st.list_calibrations)(
            args.robot, args.camera)
        if args.json:
            print(json.dumps([_summary(c) for c in cals], indent=2))
            return 0
        print(_HEAD)
        for c in cals:
            print(_cal_line(c))
        if not cals:
            print("(no calibrations)")
        return 0
    if args.cmd in ("show", "activate"):
        c = _find(st, args.calibration)
        if c is None:
            print(f"{prog}: no calibration {args.calibration!r} (see `gantrycal registry "
                  "list`)", file=sys.stderr)
            return 1
        if args.cmd == "activate":
            c = st.activate_calibration(c.id, actor=args.by)
            print(f"calibration {c.id} is now active for robot {c.robot_id!r} camera "
                  f"{c.camera_id!r}")
            return 0
        d = c.to_dict()
        d["audit"] = [a for a in st.list_audit(c.robot_id, c.camera_id, limit=1000)
                      if a["calibration_id"] == c.id]
        print(json.dumps(d, indent=2))
        return 0
    if args.cmd == "audit":
        for a in st.list_audit(args.robot, args.camera, args.limit):
            when = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(a["at"]))
            print(f"{when}Z  {a['action']:<9} calibration {a['calibration_id']:<5} "
                  f"robot {a['robot_id']!r} camera {a['camera_id']!r} by {a['actor'] or '-'} "
                  f"on cell {a['cell_id'] or '-'}")
        return 0
    # export
    cals = (st.active_calibrations if args.active else st.list_calibrations)(
        args.robot, args.camera)
    doc = {"format": "gantrycal-registry", "version": 1, "exported_at": time.time(),
           "store": st.describe().get("url") or st.kind,
           "calibrations": [c.to_dict() for c in cals],
           "audit": st.list_audit(args.robot, args.camera, limit=100_000)}
    text = json.dumps(doc, indent=2)
    if args.output:
        args.output.write_text(text + "\n")
        print(f"wrote {len(cals)} calibration(s) to {args.output}")
    else:
        print(text)
    return 0


def _summary(c) -> dict:
    d = c.to_dict()
    d.pop("result")
    return d
