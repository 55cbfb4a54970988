"""The date of a session bundle: what dates its exports and report, never "now".

A bundle read twice must export to the same bytes, so the CLI's ``export``/``report`` date the
files by the session, as the service dates a stored calibration by its solve or acceptance
(:class:`calib_core.outcome.StoredCalibration`):

1. ``meta.created`` of session.json (ISO 8601, checked by the reader; without a time zone it is
   read as UTC, so the date does not depend on the machine's zone);
2. else the newest modification time of the bundle's own files: session.json and the images
   and clouds it names (a folder; not the other files in it, so a report written into the
   folder does not re-date the next one), or the newest member time of a zip (stored in the
   zip itself, so a copied zip keeps its date; zip times have no zone: read as UTC).

Fractions of a second are dropped.
"""

from __future__ import annotations

import json
import zipfile
from datetime import UTC, datetime
from pathlib import Path

from ._io import is_dir, is_file


def _utc(d: datetime) -> datetime:
    d = d if d.tzinfo is not None else d.replace(tzinfo=UTC)
    return d.astimezone(UTC).replace(microsecond=0)


def _named_files(doc: dict) -> list[str]:
    """session.json and the image/cloud paths its stations name (relative, as written)."""
    out = ["session.json"]
    for section in ("calibration", "verification"):
        for st in (doc.get(section) or {}).get("stations") or []:
            if isinstance(st, dict):
                out += [st[k] for k in ("image", "cloud") if isinstance(st.get(k), str)]
    return out


def _folder_date(root: Path) -> datetime | None:
    try:
        doc = json.loads((root / "session.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    times = [(root / rel).stat().st_mtime for rel in _named_files(doc if isinstance(doc, dict)
                                                                  else {})
             if (root / rel).is_file()]
    return datetime.fromtimestamp(int(max(times)), UTC) if times else None


def _zip_date(path: Path) -> datetime | None:
    try:
        with zipfile.ZipFile(path) as zf:
            stamps = [info.date_time for info in zf.infolist()
                      if not info.filename.endswith("/")]
    except (OSError, zipfile.BadZipFile):
        return None
    return datetime(*max(stamps), tzinfo=UTC) if stamps else None


def bundle_date(path: str | Path, meta: dict | None = None) -> datetime | None:
    """The UTC date of the bundle at ``path`` (folder, its session.json, or a .zip) whose
    session has ``meta`` (:attr:`Session.meta`, from :func:`read_bundle` of the same path).

    None only when ``path`` holds no readable bundle (read_bundle refuses such a path first).
    """
    created = (meta or {}).get("created")
    if isinstance(created, str):
        return _utc(datetime.fromisoformat(created))  # the reader checked the format
    p = Path(path)
    if is_dir(p):
        return _folder_date(p)
    if is_file(p) and p.name == "session.json":
        return _folder_date(p.parent)
    if is_file(p):
        return _zip_date(p)
    return None
