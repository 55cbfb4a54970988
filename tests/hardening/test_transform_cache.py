"""/transform's calibration cache is emptied by another process's commit (``gantrycal
registry activate``), not by this store's own writes (robot TCP flushes, captures): those
used to empty it every 0.2 s, and the refill waited on the event loop behind a write's fsync."""

from __future__ import annotations

import threading
import time

from backend.store import SqliteStore


def test_changed_elsewhere_sees_other_connections_only(tmp_path):
    mine, other = SqliteStore(tmp_path), SqliteStore(tmp_path)
    try:
        time.sleep(0.11)
        assert mine.changed_elsewhere() is False
        mine.set_kv("robot_tcp", {"r": 1})  # our own write
        time.sleep(0.11)
        assert mine.changed_elsewhere() is False
        other.set_kv("x", 1)  # another process's commit
        time.sleep(0.11)
        assert mine.changed_elsewhere() is True
        time.sleep(0.11)
        assert mine.changed_elsewhere() is False
        held, done = threading.Event(), threading.Event()

        def writer():  # a write in progress on another thread: not waited for
            with mine._lock:
                held.set()
                done.wait(5)

        t = threading.Thread(target=writer)
        t.start()
        held.wait(5)
        other.set_kv("x", 2)
        time.sleep(0.11)
        t0 = time.perf_counter()
        assert mine.changed_elsewhere() is False and time.perf_counter() - t0 < 0.05
        done.set()
        t.join()
        time.sleep(0.11)
        assert mine.changed_elsewhere() is True
    finally:
        mine.close()
        other.close()
