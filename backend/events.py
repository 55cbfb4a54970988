"""In-process event broker: every acknowledged change is published to SSE subscribers.

Writers run in worker threads; subscribers are asyncio queues on the server's loop, fed with
``call_soon_threadsafe``. Synchronous listeners (the 3D viewer) get the same events in the
writer's thread.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

log = logging.getLogger("gantrycal.backend.events")

QUEUE_SIZE = 256


class _Sub:
    __slots__ = ("loop", "queue", "session_id")

    def __init__(self, loop, queue, session_id):
        self.loop, self.queue, self.session_id = loop, queue, session_id


class EventBroker:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subs: list[_Sub] = []
        self._listeners: list[Callable[[dict], None]] = []
        self._seq = 0

    def subscribe(self, session_id: str | None = None) -> asyncio.Queue:
        """A queue of events for one session (or all, with None). Call on the event loop."""
        q: asyncio.Queue = asyncio.Queue(QUEUE_SIZE)
        with self._lock:
            self._subs.append(_Sub(asyncio.get_running_loop(), q, session_id))
        return q

    def unsubscribe(self, queue: asyncio.Queue) -> None:
        with self._lock:
            self._subs = [s for s in self._subs if s.queue is not queue]

    def add_listener(self, fn: Callable[[dict], None]) -> None:
        """Call ``fn(event)`` synchronously on every event (exceptions are logged)."""
        with self._lock:
            self._listeners.append(fn)

    @property
    def subscriber_count(self) -> int:
        with self._lock:
            return len(self._subs)

    def publish(self, type_: str, session_id: str | None = None, **data: Any) -> dict:
        with self._lock:
            self._seq += 1
            event = {"type": type_, "session_id": session_id, "seq": self._seq,
                     "at": time.time(), **data}
            subs = [s for s in self._subs if s.session_id in (None, session_id)]
            listeners = list(self._listeners)
        for s in subs:
            try:
                s.loop.call_soon_threadsafe(_offer, s.queue, event)
            except RuntimeError:  # loop closed: the subscriber is gone
                self.unsubscribe(s.queue)
        for fn in listeners:
            try:
                fn(event)
            except Exception:  # a listener must never break a write
                log.exception("event listener failed")
        return event


def _offer(q: asyncio.Queue, event: dict) -> None:
    if q.full():  # a slow client loses the oldest events, never blocks writers
        try:
            q.get_nowait()
        except asyncio.QueueEmpty:
            pass
    q.put_nowait(event)


def sse_format(event: dict, name: str | None = None) -> str:
    name = name or event.get("type", "message")
    return f"id: {event.get('seq', 0)}\nevent: {name}\ndata: {json.dumps(event)}\n\n"
