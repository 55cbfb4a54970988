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
