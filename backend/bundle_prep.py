"""A bundle upload prepared for import in a worker process (backend/workers.py).

The route streams the uploaded body into a staging directory (backend/staging.py); the job
here reads it (raw zip, or the multipart field ``bundle``), checks what the wizard needs
(corners A–D, stations P0/PX/PY, their names), analyses every station with the session's lift
(detect + lift: :func:`calib_core.pipeline.analyse_station`, bounded per station by
``Settings.analysis_timeout_s`` through :func:`workers.next_step`) and writes each station's
image and cloud as a finished blob file there. The server then runs the wizard's operations
on the result (backend/bundles.py) and never holds the body, the arrays or their bytes: each
of those copies held the GIL for up to ~20 ms, which the PLC's ``/transform`` waited for
(docs/reliability.md §4).

An analysis that raises (a station without an image) is carried to its station's turn, so
the import reports the same first error as the wizard's operations in order would.
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calib_core import errors as core_errors
from calib_core.board import Board
from calib_core.errors import InvalidInputError
from calib_core.formats import read_bundle
from calib_core.formats.bundle import upload_name
from calib_core.options import DEFAULT_TOLERANCE_MM, LIFTS, METHODS
from calib_core.pipeline import StationAnalysis, analyse_station
from calib_core.session import Session, Station, Touch
from calib_core.values import Point3

from . import workers
from . import workflow as wf
from .config import Settings
from .errors import PayloadTooLarge
from .session_data import _check_station_name
from .staging import stage_blob


@dataclass(frozen=True)
class StagedCapture:
    """A bundle station ready to record: its TCP (base mm), its analysis (or the core error
    its analysis raised, as ``(class name, message, hint, fields)``), its image and cloud as
    blob files staged in ``staging`` (by blob name) and its image size px."""

    name: str
    tcp: Point3
    analysis: StationAnalysis | None
    error: tuple | None
    image_blob: str | None
    cloud_blob: str
    height: int
    width: int
    staging: str

    def staged_file(self, blob: str) -> Path:
        """Where the worker left the blob file ``blob`` (one of this capture's)."""
        return Path(self.staging, blob)

    def raise_error(self) -> None:
        """The analysis's own error, raised as the wizard's capture would have raised it."""
        if self.error is not None:
            name, message, hint, fields = self.error
            raise getattr(core_errors, name, core_errors.CalibError)(message, hint=hint, **fields)


@dataclass(frozen=True)
class PreparedBundle:
    """What the import records (backend/bundles.py): the new session's set-up and, per phase,
    the touches (base mm) and staged stations, in the bundle's order."""

    setup: dict[str, Any]
    touches: list[Touch]
    stations: list[StagedCapture]
    verification_touches: list[Touch]
    verification_stations: list[StagedCapture]
    filename: str | None


def import_setup(session: Session, overrides: dict) -> dict[str, Any]:
    """The new session's set-up: the request's choices first, then the bundle's meta, then
    the defaults."""
    meta = session.meta or {}
    return {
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


def prepare_bundle_job(body_path: str, content_type: str, settings: Settings,
                       overrides: dict, staging: str) -> PreparedBundle:
    """The uploaded body at ``body_path`` (raw zip + ``?filename=``, or multipart field
    ``bundle``) → a :class:`PreparedBundle` with its blobs in ``staging`` (runs in a worker;
    errors name the uploaded file)."""
    from .upload_parsing import form_file, parse_form

    filename = overrides.get("filename")
    data = Path(body_path).read_bytes()
    if content_type.startswith("multipart/form-data"):
        data, sent_name = form_file(parse_form(data, content_type, max_files=1, max_fields=8),
                                    "bundle")
        if data is None:
            raise InvalidInputError(message_code="err_upload_no_bundle_field",
                                    hint_code="hint_upload_bundle_field")
        filename = sent_name or filename
    if not data:
        raise InvalidInputError(message_code="err_upload_empty", hint_code="hint_upload_empty")
    name = upload_name(filename)
    check_zip(data, settings, name)
    session = read_bundle(data, name=name)
    del data
    check_importable(session)
    setup = import_setup(session, overrides)
    board = Board.from_dict(setup["board"])  # as the session's record will give it back
    limit = settings.analysis_timeout_s or settings.upload_parse_timeout_s

    def staged(s: Station) -> StagedCapture:
        if limit is not None:
            workers.next_step(limit, s.name)
        analysis, error = None, None
        try:
            analysis = analyse_station(s, board, lift=setup["lift"])
        except core_errors.CalibError as e:
            error = (type(e).__name__, e.message, e.hint, e.fields)
        h, w = s.cloud.shape[:2]
        return StagedCapture(
            name=s.name, tcp=s.tcp, analysis=analysis, error=error,
            image_blob=stage_blob(Path(staging), s.image) if s.image is not None else None,
            cloud_blob=stage_blob(Path(staging), s.cloud), height=int(h), width=int(w),
            staging=staging)

    with_verification = bool(session.verification_touches and session.verification_stations)
    return PreparedBundle(
        setup=setup, touches=list(session.touches),
        stations=[staged(s) for s in session.stations],
        verification_touches=list(session.verification_touches) if with_verification else [],
        verification_stations=([staged(s) for s in session.verification_stations]
                               if with_verification else []),
        filename=name)


def check_zip(data: bytes, settings: Settings, name: str | None = None) -> None:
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


def check_importable(session: Session) -> None:
    """What the wizard's operations need, before anything is analysed or stored: corners A–D
    (no inner circles), stations named as the station route allows, P0/PX/PY present."""
    if any(t.corner is None for t in session.touches + session.verification_touches):
        raise InvalidInputError(
            message_code="err_import_inner_circles", hint_code="hint_solve_offline",
        )
    _check_import_stations(session)
    _check_import_corners(session)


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
