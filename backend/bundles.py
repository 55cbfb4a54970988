"""Session bundles: a session out as a bundle zip, and a bundle zip in as a new session.

An import goes through the same operations as the wizard (touches, stations, solve, verify);
a bundle that does not go through leaves nothing behind.
"""

from __future__ import annotations

import io
import zipfile

from calib_core.consistency import InconsistentDataError
from calib_core.errors import InvalidInputError
from calib_core.formats import bundle_to_zip_bytes, read_bundle
from calib_core.formats.bundle import upload_name
from calib_core.messages import sentence
from calib_core.options import DEFAULT_TOLERANCE_MM, LIFTS, METHODS
from calib_core.session import Session

from . import workflow as wf
from .calibration import Calibration
from .config import Settings
from .errors import NotFound, PayloadTooLarge
from .records import SessionRecords, no_session
from .session_data import SessionData, _check_station_name
from .session_view import board_of


class Bundles:
    """Bundle download and upload (no HTTP)."""

    def __init__(self, settings: Settings, records: SessionRecords, sessions: SessionData,
                 calibration: Calibration) -> None:
        self.settings = settings
        self.records = records
        self.store = records.store
        self.events = records.events
        self.sessions = sessions
        self.calibration = calibration

    def export_bundle(self, session_id: str) -> bytes:
        rec = self.store.load_session(session_id)
        if rec is None:
            raise NotFound(code="session_not_found",
                           **no_session(session_id, hint=False))
        session = self.records.core_session(rec, verification=True)
        return bundle_to_zip_bytes(session)

    def import_bundle(self, data: bytes | Session, overrides: dict) -> dict:
        """A bundle's zip bytes, or the Session a worker read from them (upload_parsing)."""
        if isinstance(data, Session):
            session = data
        else:
            _check_zip(data, self.settings, overrides.get("filename"))
            session = read_bundle(data, name=overrides.get("filename"))
        meta = session.meta or {}
        body = {
            "board": session.board.to_dict(),
            "method": overrides.get("method") or meta.get("method") or METHODS[0],
            "lift": overrides.get("lift") or meta.get("lift") or LIFTS[0],
            "tolerance_mm": overrides.get("tolerance_mm") or meta.get("tolerance_mm")
            or DEFAULT_TOLERANCE_MM,
            "robot_id": overrides.get("robot_id") or meta.get("robot_id"),
            "camera_id": overrides.get("camera_id") or meta.get("camera_id"),
            "operator": overrides.get("operator") or meta.get("operator"),
            "notes": "imported from a bundle",
            "bundle_name": overrides.get("bundle_name"),  # shown in the session list
        }
        if any(t.corner is None for t in session.touches + session.verification_touches):
            raise InvalidInputError(
                message_code="err_import_inner_circles", hint_code="hint_solve_offline",
            )
        _check_import_stations(session)
        _check_import_corners(session)
        created = self.sessions.create_session(body, from_bundle=True)
        sid = created["id"]
        try:
            for t in session.touches:
                self._import_touch(sid, "calibration", t)
            for s in session.stations:
                self._import_station(sid, "calibration", s)
            self.calibration.solve(sid, {}, None)
            if session.verification_touches and session.verification_stations:
                for t in session.verification_touches:
                    self._import_touch(sid, "verification", t)
                for s in session.verification_stations:
                    self._import_station(sid, "verification", s)
                return self.calibration.verify(sid, {}, None)
        except BaseException as e:
            self.store.delete_session(sid)  # a bundle that does not go through leaves nothing
            self.events.publish("session", sid, what="deleted", state=None, revision=None)
            self.records.collect_blobs()
            if isinstance(e, InconsistentDataError):
                _fix_not_here(e, overrides.get("filename"))
            raise
        return self.sessions.get_session(sid)

    def _import_touch(self, sid, phase, t):
        with self.records.session(sid, None) as rec:
            self.sessions.record_touch(rec, rec.revision, board_of(rec), phase, t.corner, t.base,
                               "bundle")

    def _import_station(self, sid, phase, s):
        with self.records.session(sid, None) as rec:
            if phase == "calibration":
                self.sessions.check_move(rec, phase, s.name, s.tcp)
            self.sessions.record_station(rec, rec.revision, phase, s.name, s.image, s.cloud, s.tcp,
                                 "bundle")


def _fix_not_here(e: InconsistentDataError, name: str | None) -> None:
    """The solve offered its fix on the session it was importing into, which is gone now: no
    dead apply route; say where the fix can be made instead."""
    fix = e.fields.get("fix")
    if not fix:
        return
    e.fields["fix"] = {k: v for k, v in fix.items() if k != "apply"}
    item = sentence("bundle_fix_not_stored", name=upload_name(name),
                    command="`gantrycal solve BUNDLE --apply-fix`")
    e.fields["hint_items"] = [*e.fields.get("hint_items", []), item]
    e.hint = "; ".join(i["message"] for i in e.fields["hint_items"] if i.get("message"))


def _check_import_stations(session: Session) -> None:
    """The station route's name rule, and the wizard's P0/PX/PY, before anything is stored."""
    for s in session.stations + session.verification_stations:
        _check_station_name(s.name)
    names = [s.name for s in session.stations]
    missing = [n for n in wf.REQUIRED_STATIONS if n not in names]
    if missing:
        shown = ", ".join(names[:8]) + (", …" if len(names) > 8 else "")
        raise InvalidInputError(
            field="calibration.stations", missing=missing,
            message_code="err_import_station_roles",
            params={"names": shown, "missing": ", ".join(missing)},
            hint_code="hint_import_station_roles")


def _check_import_corners(session: Session) -> None:
    """The wizard's corners A–D in each phase it imports, before anything is stored (else a
    station would be refused with a misleading "waiting for the corner touches")."""
    phases = [("calibration.touches", session.touches)]
    if session.verification_touches and session.verification_stations:
        phases.append(("verification.touches", session.verification_touches))
    for field, touches in phases:
        have = [t.corner for t in touches]
        missing = [c for c in wf.CORNERS if c not in have]
        if missing:
            raise InvalidInputError(
                field=field, missing=missing, message_code="bundle_import_corners",
                params={"field": field, "have": ", ".join(have) or "-",
                        "missing": ", ".join(missing)},
                hint_code="bundle_import_corners_hint",
                hint_params={"command": "`gantrycal solve`"})


def _check_zip(data: bytes, settings: Settings, name: str | None = None) -> None:
    """Cheap guard before the core reads it: size caps (the core checks paths and ratios)."""
    if len(data) > settings.max_bundle_bytes:
        raise PayloadTooLarge(code="too_large",
                              message_code="err_bundle_upload_over",
                              params={"n": str(len(data)), "name": upload_name(name),
                                      "limit": str(settings.max_bundle_bytes)})
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise InvalidInputError(message_code="err_upload_not_zip",
                                params={"name": upload_name(name)},
                                hint_code="hint_export_bundle",
                                hint_params={"endpoint": "GET /sessions/{id}/bundle",
                                             "command": "`gantrycal simulate`"}) from None
    total = sum(i.file_size for i in zf.infolist())
    if total > settings.max_bundle_uncompressed_bytes:
        raise PayloadTooLarge(
            code="too_large",
            message_code="err_bundle_upload_expands",
            params={"n": str(total), "name": upload_name(name),
                    "limit": str(settings.max_bundle_uncompressed_bytes)})
