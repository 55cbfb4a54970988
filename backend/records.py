"""Session records: lock, load and revision-check a session, save it and publish the change.

Every write is: lock the session → check the revision → check the data → compute → one store
transaction (:meth:`SessionRecords.save`) → publish an event. Also the capture blobs (npy in
the store) and the core :class:`~calib_core.session.Session` of a record's fresh data.
"""

from __future__ import annotations

import io
import logging
import threading
from collections import defaultdict
from contextlib import contextmanager

import numpy as np

from calib_core.messages import sentence
from calib_core.pipeline import NOISE_SETTINGS
from calib_core.session import Session, Station
from calib_core.values import Cloud, Point3

from . import workflow as wf
from .errors import Conflict, NotFound, StaleRevision
from .events import EventBroker
from .session_view import SessionView, board_of, fresh, next_action
from .store import NameTaken, RevisionConflict, SessionRec, Store, StoreUnavailable

log = logging.getLogger("gantrycal.backend.service")


def no_session(session_id, hint: bool = True) -> dict:
    """message_code/params (and the hint's sentence) of "no session 'x'"."""
    out = {"message_code": "err_no_session", "params": {"session_id": repr(session_id)}}
    if hint:
        out["hint_items"] = [sentence("hint_list_sessions")]
    return out


class SessionRecords:
    """The store's session rows for the service parts: one lock per session, revision checks,
    save + publish (with the session's view), blobs."""

    def __init__(self, store: Store, events: EventBroker, views: SessionView) -> None:
        self.store = store
        self.events = events
        self.views = views
        self._locks: dict[str, threading.Lock] = defaultdict(threading.Lock)
        self._locks_guard = threading.Lock()

    @contextmanager
    def session(self, session_id: str, if_match: int | None):
        """Lock, load and revision-check a session; yields the record."""
        with self._locks_guard:
            lock = self._locks.get(session_id)
        if lock is None and self.store.load_session(session_id) is not None:
            with self._locks_guard:  # locks only for sessions that exist
                lock = self._locks.setdefault(session_id, threading.Lock())
        with lock or threading.Lock():
            yield self._checked(self.store.load_session(session_id), session_id, if_match)

    def peek(self, session_id: str, if_match: int | None) -> SessionRec:
        """The session as :meth:`session` checks it, without its lock (an early refusal: the
        write itself checks again under the lock)."""
        return self._checked(self.store.load_session(session_id), session_id, if_match)

    @staticmethod
    def _checked(rec: SessionRec | None, session_id: str, if_match: int | None) -> SessionRec:
        if rec is None:
            raise NotFound(code="session_not_found", session_id=session_id,
                **no_session(session_id),
            )
        if if_match is not None and if_match != rec.revision:
            raise StaleRevision(
                session_id=session_id, revision=rec.revision, if_match=if_match,
                message_code="err_stale_revision",
                params={"session_id": str(session_id), "revision": str(rec.revision),
                        "if_match": str(if_match)},
                hint_items=[sentence("hint_reload_redo")],
            )
        return rec

    def save(self, rec: SessionRec, expected: int, what: str, calibration=None, **extra):
        try:
            rec, cal_id = self.store.save_session(rec, expected, calibration)
        except RevisionConflict as e:  # a writer outside this process (or a bug)
            raise StaleRevision(revision=e.actual, message_code="err_revision_conflict",
                                params={"session_id": str(e.session_id),
                                        "actual": str(e.actual), "expected": str(e.expected)},
                                hint_items=[sentence("hint_reload_retry")]) from None
        except NameTaken as e:  # another server took the name between our check and write
            raise Conflict(code="name_taken", name=e.name,
                           message_code="err_name_taken", params={"name": repr(e.name)},
                           hint_items=[sentence("hint_choose_name")]
                           ) from None
        view = self.views.view(rec)
        self.events.publish(
            "session", rec.id, what=what, state=rec.state, revision=rec.revision,
            next_action=view["next_action"], **extra,
        )
        return view, cal_id

    def advance(self, rec: SessionRec, event: wf.Event) -> wf.State:
        try:
            new = wf.advance(wf.State(rec.state), event)
        except wf.InvalidTransition as e:
            e.session_fields = {
                "session_id": rec.id, "revision": rec.revision,
                "next_action": next_action(rec).to_dict(),
            }
            raise
        return new

    def forget(self, session_id: str) -> None:
        """Drop a deleted session's lock."""
        with self._locks_guard:
            self._locks.pop(session_id, None)

    def collect_blobs(self) -> None:
        """Remove the capture files no session or calibration names any more (after a delete)."""
        try:
            files, size = self.store.collect_blobs()
        except (OSError, StoreUnavailable):
            # the delete itself went through: the files go at the next collection
            log.exception("collecting unreferenced capture files failed")
            return
        if files:
            log.info("removed %d unreferenced capture files (%.1f MB)", files, size / 1e6)

    def load_npy(self, blob: str) -> np.ndarray:
        return np.load(io.BytesIO(self.store.read_blob(blob)), allow_pickle=False)

    def core_session(self, rec: SessionRec, *, verification: bool,
                     captures: bool = True) -> Session:
        """The core Session of the fresh data; ``captures`` False: stations left out (the
        analyzer loads their blobs only on a cache miss)."""
        board = board_of(rec)
        s = Session(board=board, meta={"tolerance_mm": rec.setup["tolerance_mm"],
                                       "robot_id": rec.setup["robot_id"],
                                       "camera_id": rec.setup["camera_id"],
                                       "method": rec.setup["method"],
                                       "lift": rec.setup["lift"],
                                       "session_id": rec.id,
                                       **{k: rec.setup[k] for k in NOISE_SETTINGS
                                          if rec.setup.get(k) is not None}})
        if rec.setup.get("operator"):  # exports name who calibrated (a bundle: no null)
            s.meta["operator"] = rec.setup["operator"]

        def stations(d):
            # stored after their one validation: restored, not checked again
            return [Station(x.name, Point3.restore(x.tcp),
                            Cloud.restore(self.load_npy(x.cloud_blob)),
                            self.load_npy(x.image_blob) if x.image_blob else None)
                    for x in fresh(d).values()]

        s.touches = [s.make_touch(Point3.restore(t.base), corner=t.corner)
                     for t in sorted(fresh(rec.touches).values(), key=lambda t: t.corner)]
        if captures:
            s.stations = stations(rec.stations)
        if verification:
            s.verification_touches = [
                s.make_touch(Point3.restore(t.base), corner=t.corner)
                for t in sorted(fresh(rec.verification_touches).values(),
                                key=lambda t: t.corner)]
            if captures:
                s.verification_stations = stations(rec.verification_stations)
        return s
