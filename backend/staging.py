"""Staging directories: files a worker process prepares for the store, so that large bytes
never pass through the server process (its event loop answers the PLC; a 30 MB copy there
holds the GIL for ~20 ms: docs/reliability.md §4).

A bundle import streams the uploaded body into a staging directory, the worker reads it from
there and writes each station's image and cloud as finished blob files (``stage_blob``:
hashed, fsynced); the server then only renames them into the blob store
(``BlobFiles.adopt_blob``). The staging root is on the blobs' file system. A directory is
removed by whoever made it when its request ends; one left by a killed server is removed at
the next start or :func:`new_dir` (:func:`sweep`: by its process id, or after
:data:`LEFTOVER_S`).
"""

from __future__ import annotations

import hashlib
import io
import os
import shutil
import time
import uuid
from pathlib import Path

import numpy as np

#: a staging directory older than this belongs to no running request (a killed server's)
LEFTOVER_S = 3600.0
#: free space an upload's body may not take: the server's own writes (captures, TCP, results)
RESERVE_BYTES = 64 * 2**20


def free_bytes(root: Path) -> int | None:
    """Free bytes for an unprivileged writer on ``root``'s file system (its nearest existing
    folder); None when it cannot be told."""
    p = Path(root)
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return shutil.disk_usage(p).free
    except OSError:
        return None


def npy_bytes(a: np.ndarray) -> bytes:
    """An array as .npy bytes (no pickle): the blob format of every stored capture."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def new_dir(root: Path) -> Path:
    """A fresh, empty staging directory under ``root`` (made if need be), named by this
    process (``<pid>-<random>``); leftovers of dead processes are removed first."""
    root.mkdir(parents=True, exist_ok=True)
    sweep(root)
    path = root / f"{os.getpid()}-{uuid.uuid4().hex}"
    path.mkdir()
    return path


def sweep(root: Path) -> int:
    """Remove the staging directories under ``root`` whose process is gone (a killed
    server's), and any older than :data:`LEFTOVER_S`; returns how many."""
    if not root.is_dir():
        return 0
    removed, now = 0, time.time()
    for old in root.iterdir():
        pid = old.name.split("-", 1)[0]
        try:
            gone = not pid.isdigit() or not _alive(int(pid))
            if gone or now - old.stat().st_mtime > LEFTOVER_S:
                remove(old)
                removed += 1
        except FileNotFoundError:
            continue
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def remove(path: Path) -> None:
    """A staging directory and what is left in it (adopted blobs were renamed out)."""
    shutil.rmtree(path, ignore_errors=True)


def stage_blob(directory: Path, a: np.ndarray, suffix: str = ".npy") -> str:
    """``a`` as a finished blob file in ``directory`` (in a worker): .npy bytes, named by their
    sha256 + ``suffix`` as ``put_blob`` names them, written and fsynced; returns the name."""
    data = npy_bytes(a)
    name = hashlib.sha256(data).hexdigest() + suffix
    path = Path(directory) / name
    if not path.exists():
        tmp = path.with_name(f".tmp-{uuid.uuid4().hex}")
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    return name
