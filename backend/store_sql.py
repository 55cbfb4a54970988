"""The SQL both stores run, written once; rows turned into records once.

:class:`backend.store.SqliteStore` and :class:`backend.store_pg.PostgresStore` share the
schema (``backend/migrations``) and so the statements; they differ in the placeholder
(sqlite3 ``?``, psycopg ``%s``) and in how a boolean is written (SQLite ``1``/``0``, PostgreSQL
``TRUE``/``FALSE``: each matches its schema and its one-active index's ``WHERE``).
:class:`Statements` renders every statement for one dialect. What only one store does stays
there: PostgreSQL's one-statement session read, ``FOR UPDATE``, advisory locks, ``NOTIFY``
and per-cell key/values; SQLite's ``BEGIN IMMEDIATE``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Literal

CAL_COLS = ("id, session_id, robot_id, camera_id, name, accepted_at, accepted_by, method, "
            "lift, cam2tool, result, verification, active, cell_id")
SESSION_LIST_COLS = "id, created_at, updated_at, revision, state, body, cell_id"
SESSION_COLS = "id, created_at, updated_at, revision, state, body"
AUDIT_COLS = ("id, at, cell_id, action, actor, calibration_id, session_id, robot_id, "
              "camera_id, detail")


@dataclass(frozen=True)
class Dialect:
    placeholder: Literal["?", "%s"]
    true: str
    false: str
    is_active: str  # the condition of the one-active index


SQLITE = Dialect("?", "1", "0", "active=1")
POSTGRESQL = Dialect("%s", "TRUE", "FALSE", "active")


class Statements:
    """Every shared statement, written with ``?`` and ``{true}``/``{false}``/``{active}``,
    rendered for ``dialect``."""

    insert_session = ("INSERT INTO sessions(id, created_at, updated_at, revision, state, body, "
                      "cell_id) VALUES (?,?,?,?,?,?,?)")
    update_session = ("UPDATE sessions SET updated_at=?, revision=?, state=?, body=? "
                      "WHERE id=? AND revision=?")
    session_revision = "SELECT revision FROM sessions WHERE id=?"
    list_sessions = f"SELECT {SESSION_LIST_COLS} FROM sessions ORDER BY created_at DESC"
    delete_session = "DELETE FROM sessions WHERE id=?"
    delete_touches = "DELETE FROM touches WHERE session_id=?"
    delete_stations = "DELETE FROM stations WHERE session_id=?"
    insert_touch = "INSERT INTO touches(session_id, phase, corner, body) VALUES (?,?,?,?)"
    insert_station = "INSERT INTO stations(session_id, phase, name, body) VALUES (?,?,?,?)"
    name_taken = "SELECT 1 FROM calibrations WHERE name=?"
    deactivate_pair = ("UPDATE calibrations SET active={false} WHERE robot_id=? AND camera_id=? "
                       "AND {active}")
    activate = "UPDATE calibrations SET active={true} WHERE id=?"
    insert_calibration = (
        "INSERT INTO calibrations(session_id, robot_id, camera_id, name, accepted_at, "
        "accepted_by, method, lift, cam2tool, result, verification, active, cell_id) "
        "VALUES (?,?,?,?,?,?,?,?,?,?,?,{true},?)")
    calibration_pair = "SELECT robot_id, camera_id, session_id FROM calibrations WHERE id=?"
    insert_audit = ("INSERT INTO audit(at, cell_id, action, actor, calibration_id, session_id, "
                    "robot_id, camera_id, detail) VALUES (?,?,?,?,?,?,?,?,?)")

    def __init__(self, dialect: Dialect) -> None:
        self.dialect = dialect
        for name, text in vars(Statements).items():
            if isinstance(text, str) and not name.startswith("_"):
                setattr(self, name, self.render(text))

    def render(self, text: str) -> str:
        """``text`` (``?`` placeholders, ``{true}``/``{false}``/``{active}``) in this
        dialect."""
        d = self.dialect
        text = text.format(true=d.true, false=d.false, active=d.is_active)
        return text.replace("?", d.placeholder)

    def select_cals(self, where: str) -> str:
        return f"SELECT {CAL_COLS} FROM calibrations {where} ORDER BY id DESC"

    def select_audit(self, where: str) -> str:
        return self.render(f"SELECT {AUDIT_COLS} FROM audit {where} ORDER BY id DESC LIMIT ?")

    def pair_where(self, robot_id, camera_id, *, active: bool = False) -> tuple[str, tuple]:
        """``WHERE`` of a (robot, camera) filter (either may be None: any), only the active
        calibrations if ``active``; with its arguments."""
        conds, args = [], []
        if robot_id is not None:
            conds.append("robot_id=?")
            args.append(robot_id)
        if camera_id is not None:
            conds.append("camera_id=?")
            args.append(camera_id)
        if active:
            conds.append("{active}")
        return (self.render("WHERE " + " AND ".join(conds)) if conds else ""), tuple(args)

    def by(self, column: Literal["id", "name"]) -> str:
        return self.render(f"WHERE {column}=?")


def calibration_from_row(row):
    """A ``calibrations`` row (columns :data:`CAL_COLS`) as a ``CalibrationRec``."""
    from .store import CalibrationRec

    return CalibrationRec(
        id=int(row[0]), session_id=row[1], robot_id=row[2], camera_id=row[3], name=row[4],
        accepted_at=row[5], accepted_by=row[6], method=row[7], lift=row[8],
        cam2tool=json.loads(row[9]), result=json.loads(row[10]),
        verification=json.loads(row[11]) if row[11] else None, active=bool(row[12]),
        cell_id=row[13],
    )


def session_from_rows(row, touches, stations):
    """A ``SessionRec`` of its ``sessions`` row (columns :data:`SESSION_COLS`) and its
    children's ``(phase, body)`` rows (bodies as JSON text)."""
    from .store import _SESSION_BODY_FIELDS, SessionRec, StationRec, TouchRec

    body = json.loads(row[5])
    rec = SessionRec(
        id=row[0], created_at=row[1], updated_at=row[2], revision=row[3], state=row[4],
        **{k: body[k] for k in _SESSION_BODY_FIELDS if k in body},
    )
    # sessions stored before touch_checks was a field kept them in setup["_touch_checks"]
    legacy = rec.setup.pop("_touch_checks", None)
    if legacy and not rec.touch_checks:
        rec.touch_checks = legacy
    legacy_fixes = rec.setup.pop("_fixes", None)  # likewise the fixes, in setup["_fixes"]
    if legacy_fixes and not rec.fixes_applied:
        rec.fixes_applied = legacy_fixes
    for phase, tb in touches:
        t = TouchRec(**json.loads(tb))
        rec.touches_of(phase)[t.corner] = t
    parsed = [(phase, json.loads(sb)) for phase, sb in stations]
    for phase, sb in sorted(parsed, key=lambda r: r[1].get("seq", 0)):
        s = StationRec(**sb)
        rec.stations_of(phase)[s.name] = s
    return rec


def session_summary(row) -> dict[str, Any]:
    """A ``sessions`` row (columns :data:`SESSION_LIST_COLS`) as the session list shows it."""
    body = json.loads(row[5])
    setup = body.get("setup", {})
    return {"id": row[0], "created_at": row[1], "updated_at": row[2], "revision": row[3],
            "state": row[4], "robot_id": setup.get("robot_id"),
            "camera_id": setup.get("camera_id"), "operator": setup.get("operator"),
            "bundle_name": setup.get("bundle_name"), "cell_id": row[6],
            "importing": bool(body.get("importing", False))}


def calibration_args(c: dict, now: float, cell_id: str | None) -> tuple:
    """The arguments of :attr:`Statements.insert_calibration` for an accepted calibration."""
    return (c.get("session_id"), c["robot_id"], c["camera_id"], c.get("name"), now,
            c.get("accepted_by"), c["method"], c["lift"], json.dumps(c["cam2tool"]),
            json.dumps(c["result"]), json.dumps(c.get("verification")), cell_id)


def audit_args(at, cell_id, action, actor, cal_id, session_id, robot_id, camera_id,
               detail) -> tuple:
    return (at, cell_id, action, actor, cal_id, session_id, robot_id, camera_id,
            json.dumps(detail))
