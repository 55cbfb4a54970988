"""Shared input plumbing of the readers: path-or-bytes in, (bytes, display name, extension) out."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InvalidInputError

Source = str | os.PathLike | bytes | bytearray | memoryview
# first four bytes of classic and BigTIFF files, little and big endian
TIFF_MAGICS = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")


def read_source(path_or_bytes: Source, name: str | None) -> tuple[bytes, str, str]:
    """Return ``(data, name, ext)``; ``ext`` is the lower-case suffix of ``name`` ('' if none).

    Raises
    ------
    InvalidInputError
        When a path does not exist or is not a file.
    """
    if isinstance(path_or_bytes, bytes | bytearray | memoryview):
        data = bytes(path_or_bytes)
        shown = name or "<bytes>"
    else:
        path = Path(path_or_bytes)
        shown = name or path.name
        if not path.is_file():
            raise InvalidInputError(
                f"{shown}: file not found ({path})",
                hint="check the path; paths in session.json are relative to session.json",
                message_code="err_file_not_found", params={"name": shown, "path": str(path)},
                hint_code="hint_check_path",
                file=str(path),
            )
        data = path.read_bytes()
    return data, shown, ext_of(name if name else shown)


def ext_of(name: str) -> str:
    """Lower-case extension with the dot (``'.pcd'``), ``''`` for a name without one."""
    return os.path.splitext(name)[1].lower() if name and not name.startswith("<") else ""
