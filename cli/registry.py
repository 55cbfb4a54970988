"""``gantrycal registry list|show|activate|audit|export``: the calibration registry from a desk.

The same store the servers use (``--store`` / ``$GANTRYCAL_STORE``, else the SQLite of
``--data-dir``; flags in ``cli/db.py``). An activation on PostgreSQL reaches every server's
``/transform`` through NOTIFY; on SQLite the server of that data dir sees the commit at its
next ``/transform`` (``PRAGMA data_version``). ``show``/``activate`` of an unknown calibration
exit 1.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from .db import add_store_arguments, check_store_url
from .errors import EXIT_NEGATIVE, CommandError
from .say import pad, say, width


def add_parser(sub) -> None:
    p = sub.add_parser(
        "registry", help="list|show|activate|audit|export calibrations",
        description="The calibration registry: which calibration is active on which "
        "robot/camera, who accepted it, when, on which cell, with what verification.")
    rsub = p.add_subparsers(dest="cmd", required=True)
    q = rsub.add_parser("list", help="calibrations, newest first (* = active)")
    q.add_argument("--robot")
    q.add_argument("--camera")
    q.add_argument("--active", action="store_true", help="only the active ones")
    q.add_argument("--json", action="store_true")
    q = rsub.add_parser("show", help="one calibration (id or name) with its audit")
    q.add_argument("calibration", help="id or name")
    q = rsub.add_parser("activate", help="make a calibration the active one of its pair")
    q.add_argument("calibration", help="id or name")
    q.add_argument("--by", help="who does it (written into the audit)")
    q = rsub.add_parser("audit", help="accepts and activations, newest first")
    q.add_argument("--robot")
    q.add_argument("--camera")
    q.add_argument("--limit", type=_at_least_one, default=50, help="at most this many lines")
    q = rsub.add_parser("export", help="the registry as one JSON document")
    q.add_argument("--robot")
    q.add_argument("--camera")
    q.add_argument("--active", action="store_true", help="only the active calibrations")
    q.add_argument("-o", "--output", type=Path, help="write here (default: stdout)")
    for q in rsub.choices.values():
        add_store_arguments(q)
    p.set_defaults(run=run)


def _at_least_one(text: str) -> int:
    """argparse type of ``--limit``: an integer ≥ 1 (a negative LIMIT is a database error)."""
    import argparse

    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(say("cli_limit_range", value=repr(text)))
    return n


def run(args) -> int:
    from backend.store import open_store

    check_store_url(args)
    if not args.store and not (args.data_dir / "gantrycal.sqlite3").is_file():
        # a typo in --data-dir would otherwise create an empty store and list nothing
        raise CommandError(message_code="cli_registry_no_store",
                           params={"path": str(args.data_dir / "gantrycal.sqlite3")},
                           hint_code="cli_registry_no_store_hint", code="store_not_found")
    target = args.store if args.store else args.data_dir
    st = open_store(target, data_dir=args.data_dir, cell_id=args.cell_id)
    try:
        return _registry(st, args)
    finally:
        st.close()


#: the table's columns: (catalog code of the heading, least width, alignment); a column
#: widens to its longest cell so a long name or id never shifts the columns after it
_COLUMNS = (("cli_col_id", 5, ">"), ("cli_col_active", 1, "<"), ("cli_col_robot", 12, "<"),
            ("cli_col_camera", 12, "<"), ("cli_col_name", 16, "<"),
            ("cli_col_accepted", 18, "<"), ("cli_col_by", 10, "<"), ("cli_col_cell", 10, "<"),
            ("cli_col_method", 5, "<"), ("cli_col_max", 7, ">"))


def _table(rows: list[list[str]]) -> list[str]:
    """The heading and ``rows`` as aligned lines."""
    rows = [[say(code) for code, _, _ in _COLUMNS], *rows]
    widths = [max(w, *(width(r[i]) for r in rows)) for i, (_, w, _) in enumerate(_COLUMNS)]
    return [" ".join(pad(c, w, a) for c, w, (_, _, a) in zip(r, widths, _COLUMNS, strict=True))
            .rstrip() for r in rows]


def _cal_cells(c) -> list[str]:
    v = c.verification or {}
    mx = v.get("max_mm")
    when = time.strftime("%Y-%m-%d %H:%M", time.gmtime(c.accepted_at)) + "Z"
    return [str(c.id), "*" if c.active else " ", c.robot_id, c.camera_id, c.name or "-",
            when, c.accepted_by or "-", c.cell_id or "-", c.method,
            "-" if mx is None else f"{mx:.3f}"]


def _find(st, ref: str):
    c = st.get_calibration(int(ref)) if ref.isdigit() else None
    return c or st.find_calibration_by_name(ref)


def _registry(st, args) -> int:
    if args.cmd == "list":
        cals = (st.active_calibrations if args.active else st.list_calibrations)(
            args.robot, args.camera)
        if args.json:
            print(json.dumps([_summary(c) for c in cals], indent=2))
            return 0
        print("\n".join(_table([_cal_cells(c) for c in cals])))
        if not cals:
            print(say("cli_registry_none"))
        return 0
    if args.cmd in ("show", "activate"):
        c = _find(st, args.calibration)
        if c is None:
            raise CommandError(message_code="cli_no_calibration",
                               params={"ref": repr(args.calibration),
                                       "command": "gantrycal registry list"},
                               code="not_found", exit_code=EXIT_NEGATIVE)
        if args.cmd == "activate":
            c = st.activate_calibration(c.id, actor=args.by)
            print(say("cli_registry_activated", id=str(c.id), robot=repr(c.robot_id),
                      camera=repr(c.camera_id)))
            return 0
        d = c.to_dict()
        d["audit"] = [a for a in st.list_audit(c.robot_id, c.camera_id, limit=1000)
                      if a["calibration_id"] == c.id]
        print(json.dumps(d, indent=2))
        return 0
    if args.cmd == "audit":
        for a in st.list_audit(args.robot, args.camera, args.limit):
            when = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(a["at"]))
            print(say("cli_audit_line", when=when, action=f"{a['action']:<9}",
                      id=f"{a['calibration_id']:<5}", robot=repr(a["robot_id"]),
                      camera=repr(a["camera_id"]), by=a["actor"] or "-",
                      cell=a["cell_id"] or "-"))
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
        print(say("cli_registry_wrote", n=str(len(cals)), path=str(args.output)))
    else:
        print(text)
    return 0


def _summary(c) -> dict:
    d = c.to_dict()
    d.pop("result")
    return d
