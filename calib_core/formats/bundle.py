"""Session bundles: a folder or .zip with ``session.json`` at its root (docs/session-format.md).

Reading validates everything and collects every problem with its JSON path
(``calibration.stations[1].tcp: must be three numbers [x, y, z] in mm, got [1, 2]``) into one
:class:`InvalidInputError` (field ``problems``). Zip bundles are checked member by member
(path escape, count, total size, compression ratio) before any member is decompressed;
members are read in memory, nothing is extracted to disk.
"""

from __future__ import annotations

import io
import json
import re
import struct
import zipfile
import zlib
from datetime import datetime
from pathlib import Path, PurePosixPath
from typing import Any, Literal

import numpy as np

from ..board import Board
from ..errors import CalibError, InvalidInputError, TooLargeError
from ..jsonable import jsonable
from ..messages import english, sentence
from ..session import Session, Station, Touch
from ..values import Point3, check_point3
from ._io import _read_regular_file, is_dir, is_file, plain_detail
from .clouds import load_cloud, write_npy, write_npz
from .images import encode_png, image_from_intensity, load_image
from .intrinsics import intrinsics_from, intrinsics_problems
from .limits import (
    MAX_BUNDLE_BYTES,
    MAX_BUNDLE_FILES,
    MAX_BUNDLE_STATIONS,
    MAX_BUNDLE_TOUCHES,
    MAX_COMPRESSION_RATIO,
    MAX_COORD_MM,
    RATIO_CHECK_MIN_BYTES,
)

FORMAT = "gantrycal.session"
VERSION = 1
TOP_KEYS = ("format", "version", "units", "board", "meta", "camera", "calibration",
            "verification")
SECTION_KEYS = ("touches", "stations")
TOUCH_KEYS = ("corner", "circle", "base")
STATION_KEYS = ("name", "tcp", "image", "cloud", "units", "camera")
META_STRINGS = ("robot_id", "camera_id", "operator", "created")


# --------------------------------------------------------------------------- sources


def _path_problem(rel) -> dict | None:
    """Why ``rel`` is not a safe relative path inside the bundle (a sentence), or None."""
    if not isinstance(rel, str) or not rel:
        return sentence("bundle_path_not_string",
                        value=repr(rel))
    if "\\" in rel:
        return sentence("bundle_path_backslash", value=repr(rel))
    if rel.startswith("/") or re.match(r"^[A-Za-z]:", rel):
        return sentence("bundle_path_absolute",
                        value=repr(rel))
    if ".." in PurePosixPath(rel).parts:
        return sentence("bundle_path_escapes",
                        value=repr(rel))
    return None


def _member_problem(name: str) -> dict | None:
    """Why a zip member's name is refused (a sentence), or None."""
    n = name.replace("\\", "/")
    if n.startswith("/") or re.match(r"^[A-Za-z]:", n):
        return sentence("bundle_member_absolute")
    if ".." in PurePosixPath(n).parts:
        return sentence("bundle_member_escapes")
    return None


class _FolderSource:
    def __init__(self, root: Path, *, max_total_bytes: int = MAX_BUNDLE_BYTES) -> None:
        self.root = root.resolve()
        self.label = str(root)
        self.max_total_bytes = self.budget = max_total_bytes  # the zip's cap, for folders too

    def read(self, rel: str) -> bytes:
        p = (self.root / rel).resolve()
        if not p.is_relative_to(self.root):
            raise InvalidInputError(file=rel, message_code="err_bundle_outside_folder",
                                    params={"name": rel})
        if not p.exists():
            raise InvalidInputError(file=rel,
                                    message_code="err_bundle_file_missing",
                                    params={"name": rel}, hint_code="hint_bundle_paths")
        data = _read_regular_file(p, rel)  # refuses folders, devices and FIFOs
        self.budget -= len(data)
        if self.budget < 0:
            raise TooLargeError(
                file=self.label, message_code="err_bundle_folder_size",
                params={"label": self.label, "max": f"{self.max_total_bytes:,}"},
                hint_code="hint_bundle_split")
        return data


#: what zipfile raises on a damaged archive (bad offsets give ValueError "negative seek",
#: an unknown method NotImplementedError, a bad password RuntimeError)
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError,
               NotImplementedError, RuntimeError, struct.error)


class _ZipSource:
    def __init__(self, data: bytes, label: str, *, max_total_bytes: int, max_files: int,
                 max_ratio: float) -> None:
        self.label = label
        try:
            self.zf = zipfile.ZipFile(io.BytesIO(data))
            infos = self.zf.infolist()
        except _ZIP_ERRORS as e:
            raise InvalidInputError(file=label,
                                    message_code="err_bundle_not_zip",
                                    params={"label": label, "detail": plain_detail(e)},
                                    hint_code="hint_bundle_rezip") from None
        if len(infos) > max_files:
            raise TooLargeError(
                file=label, members=len(infos), max_files=max_files,
                message_code="err_bundle_too_many_members",
                params={"label": label, "n": str(len(infos)), "max": str(max_files)},
                hint_code="hint_bundle_members",
            )
        total = 0
        for info in infos:
            why = _member_problem(info.filename)
            if why:
                raise InvalidInputError(
                    file=label, member=info.filename, message_code="err_bundle_member_path",
                    params={"label": label, "member": repr(info.filename), "why": why},
                    hint_code="hint_bundle_relative_paths",
                )
            if info.flag_bits & 0x1:
                raise InvalidInputError(file=label, member=info.filename,
                                        message_code="err_bundle_member_encrypted",
                                        params={"label": label,
                                                "member": repr(info.filename)})
            total += info.file_size
            ratio = info.file_size / max(info.compress_size, 1)
            if info.file_size > RATIO_CHECK_MIN_BYTES and ratio > max_ratio:
                raise TooLargeError(
                    file=label, member=info.filename, ratio=ratio,
                    message_code="err_bundle_member_ratio",
                    params={"label": label, "member": repr(info.filename),
                            "ratio": f"{ratio:.0f}", "packed": f"{info.compress_size:,}",
                            "size": f"{info.file_size:,}", "max": f"{max_ratio:.0f}"},
                    hint_code="hint_bundle_ratio",
                )
        if total > max_total_bytes:
            raise TooLargeError(
                file=label, total_bytes=total, max_total_bytes=max_total_bytes,
                message_code="err_bundle_total_size",
                params={"label": label, "n": f"{total:,}", "max": f"{max_total_bytes:,}"},
                hint_code="hint_bundle_split",
            )
        # a member with an empty name (a damaged directory) names nothing: skipped
        # (ZipInfo.is_dir() raises IndexError on it; found by the bundle fuzzer)
        self.infos = {i.filename.replace("\\", "/"): i for i in infos
                      if i.filename and not i.filename.endswith("/")}
        self.prefix = ""
        if "session.json" not in self.infos:
            tops = [n for n in self.infos if n.endswith("/session.json") and n.count("/") == 1]
            if len(tops) == 1:  # zipped folder: one top-level directory holding the bundle
                self.prefix = tops[0][: -len("session.json")]

    def read(self, rel: str) -> bytes:
        info = self.infos.get(self.prefix + str(PurePosixPath(rel)))
        if info is None:
            raise InvalidInputError(file=rel,
                                    message_code="err_bundle_file_missing",
                                    params={"name": rel}, hint_code="hint_bundle_paths")
        try:
            return self.zf.read(info)  # zipfile stops at the declared size and checks the CRC
        except _ZIP_ERRORS as e:
            raise InvalidInputError(file=rel,
                                    message_code="err_bundle_member_corrupt",
                                    params={"name": rel, "detail": plain_detail(e)}) from None


#: the name of an uploaded zip whose file name the client did not send
UPLOADED_ZIP = "uploaded.zip"


def upload_name(filename: str | None) -> str:
    """The base name of an uploaded file as a client sent it (no folders), or ``uploaded.zip``."""
    base = re.split(r"[\\/]", (filename or "").strip())[-1][:120]
    return "".join(ch for ch in base if ch.isprintable()) or UPLOADED_ZIP


def _open_source(path, name: str | None = None, **caps) -> _ZipSource | _FolderSource:
    if isinstance(path, bytes | bytearray | memoryview):
        return _ZipSource(bytes(path), upload_name(name), **caps)
    p = Path(path)
    if is_dir(p):
        return _FolderSource(p, max_total_bytes=caps["max_total_bytes"])
    if is_file(p) and p.name == "session.json":
        return _FolderSource(p.parent, max_total_bytes=caps["max_total_bytes"])
    if is_file(p):
        if p.stat().st_size > caps["max_total_bytes"]:
            raise TooLargeError(file=str(p), message_code="err_bundle_file_over",
                                params={"name": p.name, "n": f"{p.stat().st_size:,}"})
        return _ZipSource(p.read_bytes(), p.name, **caps)
    raise InvalidInputError(file=str(p),
                            message_code="err_bundle_no_such", params={"path": str(p)},
                            hint_code="hint_bundle_give_folder")


# --------------------------------------------------------------------------- reading


class _Problems:
    """Each item: ``path``, ``code`` + ``params`` (a catalog sentence, calib_core/catalog/),
    its English ``message`` rendered from the catalog, ``hint_items`` when there is a hint."""

    def __init__(self) -> None:
        self.items: list[dict[str, Any]] = []

    def add(self, path: str, message: str | None = None, hint: str = "", *,
            code: str | None = None, params: dict | None = None,
            hint_items: list | None = None) -> None:
        if code:
            message = english(code, params, message)
        if hint_items and not hint:
            hint = "; ".join(h["message"] for h in hint_items if h.get("message"))
        item: dict[str, Any] = {"path": path, "message": message or ""}
        if hint:
            item["hint"] = hint
        if code:
            item["code"] = code
            item["params"] = dict(params or {})
        if hint_items:
            item["hint_items"] = hint_items
        self.items.append(item)

    def add_error(self, path: str, e: CalibError) -> None:
        """A core error as a problem, keeping its sentence code and params."""
        self.add(path, e.message, e.hint, code=e.fields.get("message_code"),
                 params=e.fields.get("params"), hint_items=e.fields.get("hint_items"))


def _is_number(v) -> bool:
    return (isinstance(v, int | float) and not isinstance(v, bool) and bool(np.isfinite(v))
            and abs(v) <= MAX_COORD_MM)


def _point3(v, path: str, probs: _Problems) -> Point3 | None:
    """The checked point of a bundle's ``[x, y, z]`` (its one validation), else a problem at
    ``path`` (None)."""
    try:
        return check_point3(v, name=path)
    except InvalidInputError as e:
        if e.fields.get("message_code") == "err_point3_range":
            shown = json.dumps(v)[:120]
            probs.add(path, code="bundle_point3_range",
                      params={"max": f"{MAX_COORD_MM:,.0f}", "value": shown})
        else:
            probs.add(path, code="bundle_point3", params={"value": json.dumps(v)})
    return None


def _units(v, path: str, probs: _Problems) -> str | None:
    if v in ("mm", "m"):
        return v
    probs.add(path, code="bundle_units",
              params={"value": json.dumps(v)})
    return None


def _unknown(d: dict, allowed, path: str, probs: _Problems) -> None:
    for key in sorted(set(d) - set(allowed)):
        probs.add(f"{path}.{key}" if path else key,
                  code="bundle_unknown_key",
                  params={"allowed": ", ".join(allowed)})


def _parse_board(d, probs: _Problems) -> Board | None:
    if not isinstance(d, dict):
        probs.add("board", code="bundle_board_object",
                  params={"value": json.dumps(d)})
        return None
    allowed = ("pattern", "cols", "rows", "spacing_mm", "diameter_mm", "polarity")
    _unknown(d, allowed, "board", probs)
    missing = [k for k in ("cols", "rows", "spacing_mm", "diameter_mm") if k not in d]
    for k in missing:
        probs.add(f"board.{k}", code="bundle_missing")
    if missing:
        return None
    try:
        return Board(**{k: d[k] for k in allowed if k in d})
    except InvalidInputError as e:
        field = e.fields.get("field")
        probs.add_error(f"board.{field}" if field else "board", e)
        return None


def _parse_meta(d, probs: _Problems) -> dict:
    if not isinstance(d, dict):
        probs.add("meta", code="bundle_meta_object",
                  params={"value": json.dumps(d)})
        return {}
    for key in META_STRINGS:
        if key in d and not isinstance(d[key], str):
            probs.add(f"meta.{key}", code="bundle_meta_string",
                      params={"value": json.dumps(d[key])})
    if isinstance(d.get("created"), str):
        try:
            datetime.fromisoformat(d["created"])
        except ValueError:
            probs.add("meta.created", code="bundle_meta_date",
                      params={"example": '"2026-12-13T10:00:00"',
                              "value": json.dumps(d["created"])})
    if "tolerance_mm" in d and not (_is_number(d["tolerance_mm"]) and d["tolerance_mm"] > 0):
        probs.add("meta.tolerance_mm", code="bundle_meta_tolerance",
                  params={"value": json.dumps(d["tolerance_mm"])})
    return d


def _parse_touches(lst, path: str, session: Session | None, probs: _Problems) -> list[Touch]:
    if not isinstance(lst, list):
        probs.add(path, code="bundle_touches_list", params={"value": json.dumps(lst)})
        return []
    out = []
    for i, t in enumerate(lst):
        p = f"{path}[{i}]"
        if not isinstance(t, dict):
            probs.add(p, code="bundle_touch_object",
                      params={"shape": '{"corner" or "circle", "base"}', "value": json.dumps(t)})
            continue
        _unknown(t, TOUCH_KEYS, p, probs)
        base = _point3(t.get("base"), f"{p}.base", probs) if "base" in t else None
        if "base" not in t:
            probs.add(f"{p}.base", code="bundle_missing_base")
        corner, circle = t.get("corner"), t.get("circle")
        if corner is not None and circle is not None:
            probs.add(p, code="bundle_touch_both")
            continue
        if corner is None and circle is None:
            probs.add(p, code="bundle_touch_neither")
            continue
        if circle is not None and not (
            isinstance(circle, list) and len(circle) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in circle)
        ):
            probs.add(f"{p}.circle", code="bundle_touch_circle",
                      params={"value": json.dumps(circle)})
            continue
        if base is None or session is None:
            continue
        try:
            out.append(session.make_touch(base, corner=corner, circle=circle))
        except InvalidInputError as e:
            probs.add_error(f"{p}.corner" if corner is not None else f"{p}.circle", e)
    return out


def _parse_stations(lst, path: str, ctx: dict, src, probs: _Problems) -> list[Station]:
    if not isinstance(lst, list) or not lst:
        probs.add(path, code="bundle_stations_list", params={"value": json.dumps(lst)[:80]})
        return []
    out, seen = [], set()
    for i, s in enumerate(lst):
        p = f"{path}[{i}]"
        if not isinstance(s, dict):
            probs.add(p, code="bundle_station_object", params={"value": json.dumps(s)})
            continue
        n_before = len(probs.items)
        _unknown(s, STATION_KEYS, p, probs)
        name = s.get("name")
        if not isinstance(name, str) or not name.strip():
            probs.add(f"{p}.name", code="bundle_station_name", params={"value": json.dumps(name)})
        elif name in seen:
            probs.add(f"{p}.name", code="bundle_station_duplicate", params={"name": repr(name)})
        else:
            seen.add(name)
        tcp = _point3(s.get("tcp"), f"{p}.tcp", probs)
        units = _units(s["units"], f"{p}.units", probs) if "units" in s else ctx["units"]
        camera = ctx["camera"]
        if "camera" in s:
            cam_probs = intrinsics_problems(s["camera"], f"{p}.camera")
            for cp, cm in cam_probs:
                probs.add(cp, code=cm["code"], params=cm["params"])
            camera = None if cam_probs else intrinsics_from(s["camera"])
        for key in ("image", "cloud"):
            if key in s:
                why = _path_problem(s[key])
                if why:
                    probs.add(f"{p}.{key}", why["message"], code=why["code"],
                              params=why["params"])
        if "cloud" not in s:
            probs.add(f"{p}.cloud", code="bundle_missing_cloud")
        if len(probs.items) > n_before or units is None:
            continue
        image = None
        if "image" in s:
            try:
                image = load_image(src.read(s["image"]), name=s["image"])
            except TooLargeError:
                raise  # a cap: stop reading, not one problem among others
            except CalibError as e:
                probs.add_error(f"{p}.image", e)
        try:
            # read even when the image failed, so every missing or broken file is listed
            cloud = load_cloud(src.read(s["cloud"]), name=s["cloud"], units=units,
                               intrinsics=camera,
                               image_shape=None if image is None else image.shape[:2])
        except TooLargeError:
            raise
        except CalibError as e:
            probs.add_error(f"{p}.cloud", e)
            continue
        if len(probs.items) > n_before:
            continue
        if image is None:
            try:
                image = image_from_intensity(cloud)
            except CalibError:
                probs.add(f"{p}.image", code="bundle_no_image", hint_items=[sentence(
                              "hint_bundle_add_image")])
                continue
        try:
            out.append(Station(name=name, tcp=tcp, cloud=cloud.xyz, image=image))
        except InvalidInputError as e:
            probs.add_error(p, e)
    return out


def _check_count(lst, path: str, cap: int, what: str) -> None:
    """Refuse an over-long touch or station list before any of its files is read."""
    if isinstance(lst, list) and len(lst) > cap:
        raise TooLargeError(
            field=path, count=len(lst), limit=cap, message_code="err_bundle_count",
            params={"path": path, "n": f"{len(lst):,}", "what": what, "max": str(cap)},
            hint_code="hint_bundle_count")


def _parse_section(d, path: str, ctx: dict, session, src, probs: _Problems):
    if not isinstance(d, dict):
        probs.add(path, code="bundle_section_object", params={"value": json.dumps(d)[:80]})
        return [], []
    _unknown(d, SECTION_KEYS, path, probs)
    _check_count(d.get("touches"), f"{path}.touches", MAX_BUNDLE_TOUCHES, "touches")
    _check_count(d.get("stations"), f"{path}.stations", MAX_BUNDLE_STATIONS, "stations")
    if "touches" not in d:
        probs.add(f"{path}.touches", code="bundle_missing_touches")
    touches = _parse_touches(d.get("touches", []), f"{path}.touches", session, probs)
    stations = _parse_stations(d.get("stations"), f"{path}.stations", ctx, src, probs)
    return touches, stations


def parse_session(doc: Any, src, *, label: str = "session.json") -> Session:
    """Validate a parsed ``session.json`` and load its files from ``src`` (has ``read(rel)``).

    Raises
    ------
    InvalidInputError
        One error listing every problem; ``fields["problems"]`` = [{"path", "message"}, …].
    """
    probs = _Problems()
    if not isinstance(doc, dict):
        probs.add("", code="bundle_doc_object", params={"type": type(doc).__name__})
        _raise(probs, label)
    _unknown(doc, TOP_KEYS, "", probs)
    if doc.get("format") != FORMAT:
        probs.add("format", code="bundle_format", params={"format": f'"{FORMAT}"',
                                                "value": json.dumps(doc.get("format"))})
    version = doc.get("version")
    if not (isinstance(version, int) and not isinstance(version, bool) and version == VERSION):
        probs.add("version", code="bundle_version",
                  params={"version": str(VERSION), "value": json.dumps(version)})
    units = _units(doc.get("units", "mm"), "units", probs) or "mm"
    board = _parse_board(doc.get("board"), probs) if "board" in doc else None
    if "board" not in doc:
        probs.add("board", code="bundle_missing_board")
    meta = _parse_meta(doc.get("meta", {}), probs)
    camera = None
    if "camera" in doc:
        cam_probs = intrinsics_problems(doc["camera"], "camera")
        for cp, cm in cam_probs:
            probs.add(cp, code=cm["code"], params=cm["params"])
        camera = None if cam_probs else intrinsics_from(doc["camera"])
    ctx = {"units": units, "camera": camera}
    session = Session(board=board, meta=dict(meta)) if board is not None else None
    if session is not None and camera is not None:
        # kept (as given) so that writing the bundle back keeps the camera's intrinsics
        session.meta["camera"] = dict(doc["camera"])
    if "calibration" not in doc:
        probs.add("calibration", code="bundle_missing_calibration",
                  params={"shape": '{"touches": [...], "stations": [...]}'})
    else:
        t, s = _parse_section(doc["calibration"], "calibration", ctx, session, src, probs)
        if session is not None:
            session.touches, session.stations = t, s
    if "verification" in doc:
        t, s = _parse_section(doc["verification"], "verification", ctx, session, src, probs)
        if session is not None:
            session.verification_touches, session.verification_stations = t, s
    if probs.items:
        _raise(probs, label)
    return session


def _raise(probs: _Problems, label: str):
    n = len(probs.items)
    top = english("bundle_top_level")
    lines = "\n".join(f"- {p['path'] or top}: {p['message']}" for p in probs.items)
    # the first line from the catalog, then one "- path: problem" line per item (the wizard
    # and the report render each item from its own code + params)
    e = InvalidInputError(
        message_code="err_bundle_problems" if n > 1 else "err_bundle_problem",
        params={"label": label, "n": str(n)}, hint_code="hint_bundle_fix",
        problems=probs.items,
    )
    e.message = f"{e.message}\n{lines}"
    e.args = (e.message,)
    raise e


def read_bundle(
    path: str | Path | bytes,
    *,
    max_total_bytes: int = MAX_BUNDLE_BYTES,
    max_files: int = MAX_BUNDLE_FILES,
    max_ratio: float = MAX_COMPRESSION_RATIO,
    name: str | None = None,
) -> Session:
    """Read a session bundle: a folder, a ``session.json`` path, a ``.zip`` path or zip bytes.

    ``name``: the file name of zip bytes (an upload's file name), used in every message about
    it (default ``uploaded.zip``).

    Returns
    -------
    Session
        Clouds in camera mm (float32, NaN = invalid), images as loaded (BGR for colour);
        ``meta`` is the bundle's ``meta`` object. A station without an image gets its
        cloud's intensity channel as image.

    Raises
    ------
    InvalidInputError
        Every problem of session.json and its files, each with its JSON path
        (``fields["problems"]``); unsafe zip members (path escape) and paths.
    TooLargeError
        Zip over ``max_total_bytes`` uncompressed or ``max_files`` members, or a member
        expanding more than ``max_ratio`` times.
    """
    src = _open_source(path, name, max_total_bytes=max_total_bytes, max_files=max_files,
                       max_ratio=max_ratio)
    label = (f"{src.label}/session.json" if isinstance(src, _ZipSource)
             else str(Path(src.label) / "session.json"))
    try:
        raw = src.read("session.json")
    except InvalidInputError:
        raise InvalidInputError(
            file=src.label, message_code="err_bundle_no_session_json",
            params={"label": src.label}, hint_code="hint_bundle_layout",
        ) from None
    try:
        doc = json.loads(raw.decode("utf-8"))
    except RecursionError:
        raise InvalidInputError(file=label, message_code="err_bundle_json_deep",
                                params={"label": label},
                                hint_code="hint_bundle_json_deep") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InvalidInputError(file=label, message_code="err_bundle_json",
                                params={"label": label, "detail": plain_detail(e)},
                                hint_code="hint_bundle_json") from None
    return parse_session(doc, src, label=label)


def read_ground_truth(path: str | Path | bytes) -> dict | None:
    """The bundle's ``ground_truth.json`` (simulated sessions) or None when absent."""
    src = _open_source(path, max_total_bytes=MAX_BUNDLE_BYTES, max_files=MAX_BUNDLE_FILES,
                       max_ratio=MAX_COMPRESSION_RATIO)
    try:
        raw = src.read("ground_truth.json")
    except InvalidInputError:
        return None
    try:
        return json.loads(raw.decode("utf-8"))
    except (RecursionError, UnicodeDecodeError, json.JSONDecodeError):
        return None  # ground truth is optional (simulated sessions only)


# --------------------------------------------------------------------------- writing


def _safe_stem(name: str, used: set[str]) -> str:
    stem = re.sub(r"[^A-Za-z0-9._-]", "_", name).strip(".") or "station"
    out, k = stem, 1
    while out.lower() in used:
        k += 1
        out = f"{stem}_{k}"
    used.add(out.lower())
    return out


def bundle_files(
    session: Session,
    *,
    ground_truth: dict | None = None,
    cloud_format: Literal["npy", "npz"] = "npy",
) -> dict[str, bytes]:
    """Every file of the bundle of ``session``: relative path → bytes (session.json first)."""
    if cloud_format not in ("npy", "npz"):
        raise InvalidInputError(message_code="err_format_unsupported",
                                params={"what": "cloud_format", "value": repr(cloud_format)},
                                hint_code="hint_use_one_of",
                                hint_params={"choices": "npy (fast), npz"},
                                field="cloud_format")
    files: dict[str, bytes] = {}

    def stations(lst: list[Station], folder: str) -> list[dict]:
        out, used = [], set()
        for st in lst:
            if st.image is None:
                raise InvalidInputError(
                    message_code="err_bundle_station_no_image", params={"station": st.name},
                    hint_code="hint_bundle_station_image",
                    station=st.name,
                )
            stem = _safe_stem(st.name, used)
            img, cld = f"{folder}/{stem}.png", f"{folder}/{stem}.{cloud_format}"
            files[img] = encode_png(st.image)
            files[cld] = write_npy(st.cloud) if cloud_format == "npy" else write_npz(st.cloud)
            out.append({"name": st.name, "tcp": [float(v) for v in st.tcp],
                        "image": img, "cloud": cld})
        return out

    doc: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "units": "mm",
        "board": session.board.to_dict(),
        "meta": {k: v for k, v in session.meta.items() if k != "camera"},
        **({"camera": session.meta["camera"]} if "camera" in session.meta else {}),
        "calibration": {"touches": [t.to_dict() for t in session.touches],
                        "stations": stations(session.stations, "cal")},
    }
    if session.verification_stations or session.verification_touches:
        doc["verification"] = {
            "touches": [t.to_dict() for t in session.verification_touches],
            "stations": stations(session.verification_stations, "verify"),
        }
    text = json.dumps(jsonable(doc), indent=2, allow_nan=False)
    files = {"session.json": (text + "\n").encode(), **files}
    if ground_truth is not None:
        gt = json.dumps(jsonable(ground_truth), indent=2, allow_nan=False)
        files["ground_truth.json"] = (gt + "\n").encode()
    return files


def _zip_bytes(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for rel, data in files.items():
            # arrays and PNGs barely compress (noise): store them, deflate the JSON only
            method = zipfile.ZIP_DEFLATED if rel.endswith(".json") else zipfile.ZIP_STORED
            zf.writestr(rel, data, compress_type=method)
    return buf.getvalue()


def write_bundle(
    session: Session,
    path: str | Path,
    *,
    ground_truth: dict | None = None,
    cloud_format: Literal["npy", "npz"] = "npy",
) -> Path:
    """Write ``session`` as a bundle folder, or a zip when ``path`` ends in ``.zip``.

    Layout: ``session.json``, ``cal/<station>.png`` + ``.npy`` (float32 mm), ``verify/…``
    for verification stations, ``ground_truth.json`` when given. ``read_bundle`` of the
    result equals ``session`` (arrays bit-identical when invalid points are NaN).

    Raises
    ------
    InvalidInputError
        A station without an image; unsupported ``cloud_format``; meta that is not JSON.
    """
    files = bundle_files(session, ground_truth=ground_truth, cloud_format=cloud_format)
    p = Path(path)
    if p.suffix.lower() == ".zip":
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(_zip_bytes(files))
        return p
    for rel, data in files.items():
        target = p / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    return p


def bundle_to_zip_bytes(
    session: Session,
    *,
    ground_truth: dict | None = None,
    cloud_format: Literal["npy", "npz"] = "npy",
) -> bytes:
    """The zip bundle of ``session`` as bytes (for downloads)."""
    return _zip_bytes(bundle_files(session, ground_truth=ground_truth, cloud_format=cloud_format))


# --------------------------------------------------------------------------- comparison


def _arrays_identical(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def session_differences(a: Session, b: Session) -> list[str]:
    """What differs between two sessions (arrays compared bit for bit); empty if equal."""
    out = []
    if a.board != b.board:
        out.append(f"board: {a.board} != {b.board}")
    if a.meta != b.meta:
        out.append(f"meta: {a.meta} != {b.meta}")
    for label, ta, tb in (("touches", a.touches, b.touches),
                          ("verification_touches", a.verification_touches,
                           b.verification_touches)):
        if len(ta) != len(tb):
            out.append(f"{label}: {len(ta)} != {len(tb)}")
            continue
        for i, (x, y) in enumerate(zip(ta, tb, strict=True)):
            if (not _arrays_identical(x.base, y.base) or tuple(x.circle) != tuple(y.circle)
                    or x.corner != y.corner):
                out.append(f"{label}[{i}]: {x} != {y}")
    for label, sa, sb in (("stations", a.stations, b.stations),
                          ("verification_stations", a.verification_stations,
                           b.verification_stations)):
        if len(sa) != len(sb):
            out.append(f"{label}: {len(sa)} != {len(sb)}")
            continue
        for i, (x, y) in enumerate(zip(sa, sb, strict=True)):
            if x.name != y.name:
                out.append(f"{label}[{i}].name: {x.name!r} != {y.name!r}")
            for attr in ("tcp", "cloud", "image"):
                if not _arrays_identical(getattr(x, attr), getattr(y, attr)):
                    out.append(f"{label}[{i}].{attr} differs")
    return out
