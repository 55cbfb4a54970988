"""Jobs for tests/hardening/test_workers.py (a worker imports them by module name)."""

from __future__ import annotations

import os
import time

import numpy as np

from calib_core.errors import InvalidInputError


def _sleep(s: float) -> int:
    time.sleep(s)
    return os.getpid()


def _allocate(mb: int) -> int:
    return int(np.ones(mb << 17).sum())  # float64: mb MiB


def _refuse() -> None:
    raise InvalidInputError("bad file", hint="fix it", message_code="err_x", params={"a": "1"})


def _placement() -> tuple[list[int], int, int]:
    """Where this worker runs: its CPUs, niceness and scheduling policy."""
    return sorted(os.sched_getaffinity(0)), os.nice(0), os.sched_getscheduler(0)


def _steps(limits_s: list[float], sleep_s: float) -> int:
    """One step per limit (``workers.next_step``), each sleeping ``sleep_s``."""
    from backend import workers

    for k, limit in enumerate(limits_s):
        workers.next_step(limit, f"step {k}")
        time.sleep(sleep_s)
    return len(limits_s)


def _disk_error(code: int) -> None:
    raise OSError(code, os.strerror(code), "/srv/gantrycal/data/staging/x/secret-path")
