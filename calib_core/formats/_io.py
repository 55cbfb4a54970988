"""Shared input plumbing of the readers: path-or-bytes in, (bytes, display name, extension) out."""

from __future__ import annotations

import errno
import os
import re
import stat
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
        When the data is empty (0 bytes); when a path has a NUL byte or is longer than the
        system allows, does not exist, is a folder, a device or a pipe (``/dev/zero``, a
        FIFO: reading would never end), or cannot be read.
    """
    if isinstance(path_or_bytes, bytes | bytearray | memoryview):
        data = bytes(path_or_bytes)
        shown = name or "<bytes>"
    else:
        path = Path(path_or_bytes)
        shown = name or path.name
        data = _read_regular_file(path, shown)
    if not data:
        raise InvalidInputError(message_code="err_file_empty",
                                params={"name": shown}, hint_code="hint_file_empty", file=shown)
    return data, shown, ext_of(name if name else shown)


_HINT_PATH = "check the path; paths in session.json are relative to session.json"


def _path_error(code: str, shown: str, file_path: str, **params) -> InvalidInputError:
    return InvalidInputError(message_code=code,
                             params={"name": shown, **params}, hint_code="hint_check_path",
                             file=file_path)


def _read_regular_file(path: Path, shown: str) -> bytes:
    """The bytes of a regular file; every way a path can fail is an InvalidInputError."""
    text = str(path)
    if "\x00" in text:
        shown = shown.replace("\x00", "\\0")
        raise _path_error("err_path_nul", shown, text.replace("\x00", "\\0"))
    try:
        st = path.stat()
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:
            shown = shown[:60] + "…" if len(shown) > 60 else shown
            raise _path_error("err_path_too_long", shown, text[:60] + "…",
                              n=str(len(text))) from None
        if e.errno in (errno.ENOENT, errno.ENOTDIR):
            raise InvalidInputError(
                message_code="err_file_not_found", params={"name": shown, "path": text},
                hint_code="hint_check_path", file=text,
            ) from None
        raise _path_error("err_path_unreadable", shown, text,
                          reason=e.strerror or "error") from None
    if stat.S_ISDIR(st.st_mode):
        raise _path_error("err_path_is_dir", shown, text, path=text)
    if not stat.S_ISREG(st.st_mode):
        raise _path_error("err_path_not_regular", shown, text, path=text)
    try:
        return path.read_bytes()
    except OSError as e:
        raise _path_error("err_path_unreadable", shown, text,
                          reason=e.strerror or "error") from None


_ENUM_REPR = re.compile(r"<(\w+)\.(\w+): [^>]*>")  # <COMPRESSION.LZW: 5> → LZW
_OBJECT_REPR = re.compile(r"<[\w.]+ object at 0x[0-9a-fA-F]+>")  # <ast.Call object at 0x…>
_OTHER_REPR = re.compile(r"<[^<>]{1,80}>")  # <class 'x'>, <built-in …>
# a backslash is matched only as an escape (``\\.``), never also as a plain character: the
# ambiguous ``\\.|(?!\1).`` backtracked exponentially on a long bytes repr full of ``\x..``
# (a zip member name of 64 KB in zipfile's BadZipFile text: minutes per error); any length,
# up to its closing quote or the end of the text, in one linear pass
_BYTES_REPR = re.compile(r"""\bb(['"])(?:\\.|(?!\1)[^\\])*(?:\1|\Z)""")  # b'\x93NUMPY…'
# only at the first "/" of a path (the lookbehind): starting again at every "/" of a long
# path-like run ("/a/a/a…", a hostile member name) was quadratic, 30 s for 32 KB
_LIB_PATH = re.compile(
    r"(?<![\w.+/-])(?:/[\w.+-]+)+/(?:site-packages|dist-packages|lib/python[\d.]+)/\S*")


def scrub_reprs(text: str) -> str:
    """``text`` without library reprs (enum, object, byte) and installed-library paths."""
    text = _ENUM_REPR.sub(r"\2", text)
    text = _OBJECT_REPR.sub("an expression", text)
    text = _BYTES_REPR.sub("other bytes", text)
    return _LIB_PATH.sub("", text)


def plain_detail(e: BaseException | str, max_len: int = 160) -> str:
    """A library's exception text without its internals, for a user-facing sentence.

    Enum reprs become their name, object and byte reprs and installed-library paths are
    dropped (``<ast.Call object at 0x7f…>``, ``b'\x93NUMPY'``), and the rest is cut short.
    """
    text = str(e) if not isinstance(e, str) else e
    text = _ENUM_REPR.sub(r"\2", text)
    text = _OBJECT_REPR.sub("an expression", text)
    text = _OTHER_REPR.sub("", text)
    text = _BYTES_REPR.sub("other bytes", text)
    text = _LIB_PATH.sub("", text)
    text = " ".join(text.split())
    if not text:
        text = type(e).__name__ if isinstance(e, BaseException) else "unreadable"
    return text if len(text) <= max_len else text[: max_len - 1] + "…"


def is_dir(path: Path) -> bool:
    """``path.is_dir()`` that is False (not an OSError) for an overlong or NUL-byte path."""
    try:
        return path.is_dir()
    except (OSError, ValueError):
        return False


def is_file(path: Path) -> bool:
    """``path.is_file()`` that is False (not an OSError) for an overlong or NUL-byte path."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def ext_of(name: str) -> str:
    """Lower-case extension with the dot (``'.pcd'``), ``''`` for a name without one."""
    return os.path.splitext(name)[1].lower() if name and not name.startswith("<") else ""
