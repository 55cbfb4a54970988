"""Session bundles: a session out as a bundle zip, and a bundle zip in as a new session.

An import goes through the same operations as the wizard (touches, stations, solve, verify),
on what a worker prepared from the upload (backend/bundle_prep.py: checks, analyses, blob
files); a bundle that does not go through leaves nothing behind.
"""

from __future__ import annotations

import logging
from pathlib import Path

from calib_core.consistency import InconsistentDataError
from calib_core.formats import bundle_to_zip_bytes
from calib_core.formats.bundle import upload_name
from calib_core.messages import sentence

from . import staging
from .bundle_prep import PreparedBundle, StagedCapture
from .calibration import Calibration
from .config import Settings
from .errors import NotFound, StorageLow
from .records import SessionRecords, no_session
from .session_data import SessionData
from .session_view import board_of

log = logging.getLogger("gantrycal.backend.bundles")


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

    def new_staging(self, body_bytes: int | None) -> Path:
        """A fresh staging directory for one import's body (``body_bytes`` as announced, None
        when not: the size cap) and blob files (backend/staging.py); the caller removes it
        when the request ends. Refused (507, nothing read) when the data folder could not
        hold the body and still keep :data:`staging.RESERVE_BYTES` free for the server's own
        writes."""
        need = body_bytes if body_bytes is not None else self.settings.max_bundle_bytes
        root = self.store.staging_root
        free = staging.free_bytes(root)
        if free is not None and free < need + staging.RESERVE_BYTES:
            raise StorageLow(
                message_code="err_storage_low",
                params={"free_mb": f"{free / 2**20:.0f}", "need_mb": f"{need / 2**20:.0f}",
                        "reserve_mb": f"{staging.RESERVE_BYTES / 2**20:.0f}"},
                hint_items=[sentence("hint_storage_full")], free_bytes=free,
                needed_bytes=need)
        return staging.new_dir(root)

    def import_bundle(self, prepared: PreparedBundle) -> dict:
        """A bundle a worker prepared (backend/bundle_prep.py) through the wizard's operations:
        touches, stations, solve, then the verification if the bundle has one."""
        created = self.sessions.create_session(prepared.setup, from_bundle=True)
        sid = created["id"]
        try:
            for t in prepared.touches:
                self._import_touch(sid, "calibration", t)
            for s in prepared.stations:
                self._import_station(sid, "calibration", s)
            self.calibration.solve(sid, {}, None)
            if prepared.verification_stations:
                for t in prepared.verification_touches:
                    self._import_touch(sid, "verification", t)
                for s in prepared.verification_stations:
                    self._import_station(sid, "verification", s)
                self.calibration.verify(sid, {}, None)
            with self.records.session(sid, None) as rec:  # done: no longer cut off by a kill
                rec.importing = False
                view, _ = self.records.save(rec, rec.revision, "imported")
            return view
        except BaseException as e:
            self.store.delete_session(sid)  # a bundle that does not go through leaves nothing
            self.events.publish("session", sid, what="deleted", state=None, revision=None)
            self.records.collect_blobs()
            if isinstance(e, InconsistentDataError):
                _fix_not_here(e, prepared.filename)
            raise

    def drop_cut_off_imports(self) -> list[str]:
        """At start-up: this cell's sessions whose import a kill cut off (still ``importing``)
        deleted, their blobs collected; returns their ids."""
        cell = getattr(self.store, "cell_id", None)
        cut = [s["id"] for s in self.store.list_sessions()
               if s.get("importing") and s.get("cell_id") == cell]
        for sid in cut:
            self.store.delete_session(sid)
        if cut:
            log.warning("dropped %d bundle import(s) cut off by a stop: %s", len(cut),
                        ", ".join(cut))
            self.records.collect_blobs()
        return cut

    def _import_touch(self, sid, phase, t):
        with self.records.session(sid, None) as rec:
            self.sessions.record_touch(rec, rec.revision, board_of(rec), phase, t.corner, t.base,
                               "bundle")

    def _import_station(self, sid, phase, s: StagedCapture):
        with self.records.session(sid, None) as rec:  # record_station checks the move first
            self.sessions.record_station(rec, rec.revision, phase, s.name, None, None, s.tcp,
                                         "bundle", staged=s)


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
