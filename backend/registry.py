"""The registry of accepted calibrations: history, the active one per robot/camera pair,
activation (roll back), the audit trail, and the ``/transform`` map (cached).

An accepted calibration is immutable: :meth:`Registry.accepted_calibration` rebuilds its
exports from what was stored at acceptance.
"""

from __future__ import annotations

import threading
from datetime import UTC, datetime
from typing import Any

import numpy as np

from calib_core.board import Board
from calib_core.jsonable import jsonable
from calib_core.messages import sentence
from calib_core.outcome import StoredCalibration, stored_outcome
from calib_core.session import Session

from .errors import Conflict, NotFound, Unprocessable
from .events import EventBroker
from .store import Store


class Registry:
    """Accepted calibrations (no HTTP); the ``/transform`` lookups are cached while the store
    reports every change (:attr:`Store.caching_safe`)."""

    def __init__(self, store: Store, events: EventBroker) -> None:
        self.store = store
        self.events = events
        self._cal_cache: dict[tuple, Any] = {}
        self._cal_lock = threading.Lock()
        # bumped by every invalidation: a lookup that started before one does not fill the cache
        self._cal_gen = 0
        # another server on the same database accepted/activated: drop the cached answers
        store.watch_calibrations(self.invalidate)

    def calibration(self, cal_id: int) -> dict:
        c = self.store.get_calibration(cal_id) if _db_id(cal_id) else None
        if c is None:
            raise NotFound(code="calibration_not_found",
                           **_no_calibration(cal_id))
        return jsonable(c.to_dict())

    def list_calibrations(self, robot_id=None, camera_id=None) -> list[dict]:
        out = []
        for c in self.store.list_calibrations(robot_id, camera_id):
            d = c.to_dict()
            d.pop("result")
            out.append(jsonable(d))
        return out

    def active_calibration(self, robot_id=None, camera_id=None) -> dict:
        cals = self.store.active_calibrations(robot_id, camera_id)
        if not cals:
            raise NotFound(
                code="no_active_calibration",
                robot_id=robot_id, camera_id=camera_id, **_no_active(robot_id, camera_id),
                hint_items=[sentence("hint_accept_first")],
            )
        if len(cals) > 1:
            raise Conflict(
                code="ambiguous_calibration",
                pairs=[[c.robot_id, c.camera_id] for c in cals],
                message_code="err_ambiguous_calibration", params={"n": str(len(cals))},
                hint_items=[sentence("hint_name_pair")],
            )
        return jsonable(cals[0].to_dict())

    def activate(self, cal_id: int, actor: str | None = None) -> dict:
        c = self.store.activate_calibration(cal_id, actor=actor) if _db_id(cal_id) else None
        if c is None:
            raise NotFound(code="calibration_not_found",
                           **_no_calibration(cal_id, hint=False))
        self.invalidate()
        self.events.publish("calibration", c.session_id, what="activated", calibration_id=c.id)
        return jsonable(c.to_dict())

    def invalidate(self) -> None:
        with self._cal_lock:
            self._cal_gen += 1
            self._cal_cache.clear()

    @property
    def generation(self) -> int:
        """Counts the cache invalidations (every change of the active calibrations seen by
        this process, whoever polled or was notified): compare it to follow them."""
        return self._cal_gen

    def poll_elsewhere(self) -> bool:
        """True (and the cache dropped) if another process committed to a store without change
        notifications since the last poll (e.g. `gantrycal registry activate` on SQLite)."""
        if self.store.changed_elsewhere():
            self.invalidate()
            return True
        return False

    def transform_calibration(self, robot_id, camera_id, calibration_id, calibration_name):
        """(id, robot_id, camera_id, camera_to_commanded (4, 4)) for /transform, cached (only
        while the store reports every change: :attr:`Store.caching_safe`).

        The stored run-time map of the calibration (cam2tool without corrections)."""
        key = (robot_id, camera_id, calibration_id, calibration_name)
        self.poll_elsewhere()
        with self._cal_lock:
            hit = self._cal_cache.get(key)
            gen = self._cal_gen
        if hit is not None:
            return hit
        if calibration_id is not None:
            c = self.store.get_calibration(calibration_id) if _db_id(calibration_id) else None
            if c is None:
                raise NotFound(code="calibration_not_found",
                               **_no_calibration(calibration_id))
        elif calibration_name is not None:
            c = self.store.find_calibration_by_name(calibration_name)
            if c is None:
                raise NotFound(code="calibration_not_found",
                               message_code="err_calibration_name_not_found",
                               params={"name": repr(calibration_name)},
                               hint_items=[_HINT_LIST_CALIBRATIONS])
        else:
            d = self.active_calibration(robot_id, camera_id)
            c = self.store.get_calibration(d["id"])
        _check_pinned_pair(c, robot_id, camera_id)
        m = np.asarray((c.result or {}).get("camera_to_commanded", c.cam2tool), float)
        hit = (c.id, c.robot_id, c.camera_id, m)
        with self._cal_lock:
            if gen == self._cal_gen and self.store.caching_safe:
                self._cal_cache[key] = hit
        return hit

    def accepted_calibration(self, cal_id: int) -> StoredCalibration:
        """An accepted calibration as stored at acceptance (immutable), for its exports."""
        c = self.store.get_calibration(cal_id)
        if c is None:
            raise NotFound(code="calibration_not_found",
                           **_no_calibration(cal_id))
        hand = (c.result or {}).get("hand_over") or {}
        board_d = hand.get("board")
        if board_d is None and c.session_id:  # accepted before hand_over existed
            rec = self.store.load_session(c.session_id)
            board_d = rec.setup["board"] if rec is not None else None
        meta = {"robot_id": c.robot_id, "camera_id": c.camera_id,
                "operator": c.accepted_by, **(hand.get("meta") or {}), "calibration_id": c.id}
        session = Session(board=Board.from_dict(board_d), meta=meta) if board_d else None
        outcome = stored_outcome(c.result, hand.get("verification"))
        return StoredCalibration(outcome, session, utc(hand.get("solved_at") or c.accepted_at),
                                 utc(c.accepted_at))

    def audit(self, robot_id=None, camera_id=None, limit: int = 200) -> list[dict]:
        """Accepts and activations, newest first (at most ``limit``)."""
        return self.store.list_audit(robot_id, camera_id, limit)


def utc(t: float | None) -> datetime | None:
    return None if t is None else datetime.fromtimestamp(float(t), UTC)


_HINT_LIST_CALIBRATIONS = sentence("hint_list_calibrations")


def _no_calibration(cal_id, hint: bool = True) -> dict:
    out = {"message_code": "err_calibration_not_found", "params": {"id": str(cal_id)}}
    if hint:
        out["hint_items"] = [_HINT_LIST_CALIBRATIONS]
    return out


def _check_pinned_pair(c, robot_id, camera_id) -> None:
    """A pinned calibration (id or name) of another pair than the one named: refused (its map
    and that robot's TCP would give base points of the wrong camera, with no sign of it)."""
    if (robot_id is None or robot_id == c.robot_id) and (
            camera_id is None or camera_id == c.camera_id):
        return
    asked_robot = c.robot_id if robot_id is None else robot_id
    asked_camera = c.camera_id if camera_id is None else camera_id
    raise Unprocessable(
        code="calibration_other_pair", calibration_id=c.id, robot_id=c.robot_id,
        camera_id=c.camera_id, message_code="err_calibration_other_pair",
        params={"id": str(c.id), "robot": repr(c.robot_id), "camera": repr(c.camera_id),
                "asked_robot": repr(asked_robot), "asked_camera": repr(asked_camera)},
        hint_items=[sentence("hint_calibration_other_pair")])


def _no_active(robot_id, camera_id) -> dict:
    """The sentence of "no active calibration[ for robot 'r'[ and camera 'c']]"."""
    params = {}
    if robot_id:
        params["robot"] = repr(robot_id)
    if camera_id:
        params["camera"] = repr(camera_id)
    code = "err_no_active_calibration" + ("_robot" if robot_id else "") + \
        ("_camera" if camera_id else "")
    return {"message_code": code, "params": params}


def _db_id(value) -> bool:
    """An id the database can hold (SQLite integers are 64-bit): larger ones exist nowhere."""
    return isinstance(value, int) and 0 <= value < 2**63
