"""The last refused capture per session and phase: its image, so the operator sees what the
camera saw (board out of view, glare, ...) next to the refusal.

In memory only (a refused capture stores nothing in the session); one image per (session,
phase), replaced by the next refusal and dropped when a capture of that phase succeeds.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from calib_core.formats.images import encode_png

#: sessions whose last refused image is kept (oldest dropped first)
MAX_SESSIONS = 32


class FailedCaptures:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: dict[tuple[str, str], dict] = {}

    def remember(self, session_id: str, phase: str, name: str, image) -> str | None:
        """Keep ``image`` (H×W[×3] array or None) of a refused capture; returns its URL."""
        if image is None:
            return None
        png = encode_png(np.asarray(image))
        with self._lock:
            self._items[(session_id, phase)] = {"name": name, "png": png, "at": time.time(),
                                                "width": int(image.shape[1]),
                                                "height": int(image.shape[0])}
            while len(self._items) > 2 * MAX_SESSIONS:
                oldest = min(self._items, key=lambda k: self._items[k]["at"])
                del self._items[oldest]
        return url(session_id, phase)

    def forget(self, session_id: str, phase: str) -> None:
        with self._lock:
            self._items.pop((session_id, phase), None)

    def get(self, session_id: str, phase: str) -> dict | None:
        with self._lock:
            return self._items.get((session_id, phase))


def url(session_id: str, phase: str) -> str:
    return f"/api/v1/sessions/{session_id}/failed_capture.png?phase={phase}"
