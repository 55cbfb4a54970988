"""A small pool of killable worker processes for the heavy work on user data.

Station analysis (backend/analysis.py, :data:`ANALYSIS_POOL`) and upload parsing
(backend/upload_parsing.py, :data:`POOL`: multipart bodies, images, clouds, bundle zips) run
here, never on the server's event loop or in its threads, so a hostile or huge upload costs a
worker's CPU, not the PLC's ``/transform`` latency, and whatever runs away is stopped:

- **time**: each job has a limit, or each of its steps (:func:`next_step`: a bundle's
  stations); past it the worker is killed (SIGKILL) and restarted, and the caller gets
  :class:`JobTimeout` (naming the step);
- **memory**: each worker's address space is capped (``RLIMIT_AS``, :data:`MEMORY_LIMIT_BYTES`);
  a job that hits it gets :class:`JobOutOfMemory` and the worker is replaced;
- **concurrency**: at most ``size`` jobs run at once (one per worker, started on demand); up
  to ``max_waiting`` more wait, each at most its own time limit, for a free worker; beyond
  that :class:`PoolBusy` at once (queued, never unbounded);
- **priority**: the upload workers run niced (:data:`UPLOAD_NICE`): under a flood of
  uploads the server process, which answers the PLC, gets the CPU first; and (2 CPUs or
  more) every worker runs on the last CPU only (:func:`worker_cpus`), so the server's event
  loop does not have to win its CPU back from a parse or an analysis. A worker never runs
  real-time, whatever the server does.

Workers are started with ``spawn`` (no fork of a threaded server) and shared by every app in
the process. Jobs are our own module-level functions; their arguments and results (bytes,
arrays, sessions) travel over a local pipe between our own processes (never untrusted
pickles). A job's first call on a new worker also waits for the worker's imports (~1–2 s).
"""

from __future__ import annotations

import errno
import logging
import multiprocessing as mp
import os
import resource
import threading
import time
from typing import Any

from calib_core import errors as core_errors

from .errors import ApiError

log = logging.getLogger("gantrycal.backend.workers")

#: worker processes at most (the machine's 2 cores: more would only queue in the kernel)
POOL_SIZE = 2
#: jobs that may wait for a free worker; one more is refused at once (PoolBusy)
MAX_WAITING = 4
#: address-space cap of a worker (a 2 GiB bundle decoded, with room for numpy and OpenCV)
MEMORY_LIMIT_BYTES = 6 * 1024**3
#: niceness of the upload-parsing workers (relative to the server)
UPLOAD_NICE = 10
#: extra time for a job on a cold worker (its imports: numpy, OpenCV, tifffile, ...)
COLD_START_S = 10.0


class JobTimeout(Exception):
    """Past the job's limit; ``step`` is the label of the last :func:`next_step` (None: the
    job's first step) and ``timeout_s`` that step's limit."""

    def __init__(self, timeout_s: float, step: str | None = None) -> None:
        super().__init__(f"the job took longer than {timeout_s:g} s")
        self.timeout_s = timeout_s
        self.step = step


class JobOutOfMemory(Exception):
    def __init__(self, limit: int) -> None:
        super().__init__(f"the job needed more than {limit >> 20} MB")
        self.limit_mb = limit >> 20


class PoolBusy(Exception):
    def __init__(self, running: int, waiting: int) -> None:
        super().__init__(f"{running} jobs running and {waiting} waiting")
        self.running, self.waiting = running, waiting


class WorkerDied(Exception):
    """The worker process ended during the job (a crash in a decoder, or killed)."""


class MultipartError(Exception):
    """Starlette's MultiPartException, carried back (the route answers it as a 400 would)."""


#: the errno values of a full or read-only data folder: a job's OSError with one of them comes
#: back as that OSError (the app answers 507 ``storage_full`` / 503 ``storage_read_only``)
STORAGE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS)

_job_conn = None  # in a worker process: the pipe of the running job (for next_step)


def next_step(limit_s: float, label: str) -> None:
    """From inside a job: the job's next step starts now and has ``limit_s`` seconds (its time
    limit is reset; past it the worker is killed and the caller's :class:`JobTimeout` names
    ``label``). A job of many steps (a bundle's stations) is bounded per step, not by one
    guess of the whole. Outside a worker (a job run in the calling thread) it does nothing."""
    if _job_conn is not None:
        _job_conn.send(("step", float(limit_s), str(label)))


def _serve(conn, memory_limit: int, nice: int, cpus=None) -> None:  # in the worker process
    try:
        resource.setrlimit(resource.RLIMIT_AS, (memory_limit, memory_limit))
    except (ValueError, OSError):  # a lower hard limit already: keep it
        pass
    if hasattr(os, "sched_setscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # never real-time
    if nice:
        os.nice(nice)
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
        except OSError:
            pass
    global _job_conn
    _job_conn = conn
    while True:
        try:
            fn, args = conn.recv()
        except (EOFError, OSError, KeyboardInterrupt):
            return
        except Exception as e:  # noqa: BLE001 - a job this worker cannot import (a bug)
            conn.send(("exc", repr(e)))
            continue
        try:
            conn.send(("ok", fn(*args)))
        except core_errors.CalibError as e:
            conn.send(("calib", type(e).__name__, e.message, e.hint, e.fields))
        except ApiError as e:  # a backend check run in the job (pickles with its fields)
            conn.send(("raise", e))
        except MemoryError:
            conn.send(("memory",))
            return  # a fresh worker for the next job
        except OSError as e:
            if e.errno not in STORAGE_ERRNOS:
                conn.send(("exc", repr(e)))
            else:  # the errno and text only: no server path crosses back
                conn.send(("storage", e.errno, os.strerror(e.errno)))
        except Exception as e:  # noqa: BLE001 - starlette's multipart error, or a bug (500)
            if type(e).__name__ == "MultiPartException":
                conn.send(("multipart", getattr(e, "message", str(e))))
            else:
                conn.send(("exc", repr(e)))


class _Worker:
    def __init__(self, memory_limit: int, nice: int, cpus=None) -> None:
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child, memory_limit, nice, cpus),
                                daemon=True,
                                name="gantrycal-worker")
        self.proc.start()
        child.close()
        self.cold = True

    def alive(self) -> bool:
        return self.proc.is_alive()

    def kill(self) -> None:
        self.proc.kill()
        self.proc.join(5)
        self.conn.close()


class WorkerPool:
    def __init__(self, size: int = POOL_SIZE, max_waiting: int = MAX_WAITING,
                 memory_limit: int = MEMORY_LIMIT_BYTES, nice: int = 0,
                 cpus: set[int] | None = None) -> None:
        self.size, self.max_waiting, self.memory_limit = size, max_waiting, memory_limit
        self.nice = nice
        self.cpus = cpus
        self._cond = threading.Condition()
        self._idle: list[_Worker] = []
        self._running = 0  # workers in use (or being started)
        self._waiting = 0

    def _acquire(self, timeout_s: float) -> _Worker:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            if not self._idle and self._running >= self.size:
                if self._waiting >= self.max_waiting:
                    raise PoolBusy(self._running, self._waiting)
                self._waiting += 1
                try:
                    while not self._idle and self._running >= self.size:
                        left = deadline - time.monotonic()
                        if left <= 0:
                            raise PoolBusy(self._running, self._waiting - 1)
                        self._cond.wait(left)
                finally:
                    self._waiting -= 1
            self._running += 1
            w = self._idle.pop() if self._idle else None
        if w is not None and w.alive():
            return w
        if w is not None:
            w.kill()
        try:
            return _Worker(self.memory_limit, self.nice, self.cpus)
        except BaseException:
            self._release(None)
            raise

    def _release(self, w: _Worker | None) -> None:
        with self._cond:
            self._running -= 1
            if w is not None:
                self._idle.append(w)
            self._cond.notify()

    def run(self, fn, args: tuple, *, timeout_s: float) -> Any:
        """``fn(*args)`` in a worker, within ``timeout_s`` (plus the worker's start, if cold).

        Raises what ``fn`` raised for the core's errors (CalibError subclasses), the
        backend's (ApiError) and a full or read-only disk (OSError, :data:`STORAGE_ERRNOS`), or
        JobTimeout, JobOutOfMemory, PoolBusy, MultipartError, WorkerDied; RuntimeError for
        anything else (a bug).
        """
        w = self._acquire(timeout_s)
        keep = None
        try:
            limit_s, step = timeout_s, None
            try:
                w.conn.send((fn, args))
                deadline = time.monotonic() + timeout_s + (COLD_START_S if w.cold else 0.0)
                while True:
                    ready = w.conn.poll(max(0.0, deadline - time.monotonic()))
                    msg = w.conn.recv() if ready else None
                    if msg is None or msg[0] != "step":
                        break
                    _, limit_s, step = msg  # next_step(): the job's next step, its own limit
                    deadline = time.monotonic() + limit_s
            except (BrokenPipeError, EOFError, OSError):
                msg = ("died",)  # killed (the OOM killer) or crashed in a C library
            if msg is None:
                log.warning("%s: over %.1f s%s, worker killed", getattr(fn, "__name__", fn),
                            limit_s, f" at {step}" if step else "")
                raise JobTimeout(limit_s, step)
            w.cold = False
            if msg[0] not in ("memory", "died"):
                keep = w
        finally:
            if keep is None:
                w.kill()
            self._release(keep)
        if msg[0] == "ok":
            return msg[1]
        if msg[0] == "calib":
            cls = getattr(core_errors, msg[1], core_errors.CalibError)
            raise cls(msg[2], hint=msg[3], **msg[4])
        if msg[0] == "raise":
            raise msg[1]
        if msg[0] == "memory":
            raise JobOutOfMemory(self.memory_limit)
        if msg[0] == "multipart":
            raise MultipartError(msg[1])
        if msg[0] == "storage":
            raise OSError(msg[1], msg[2])
        if msg[0] == "died":
            raise WorkerDied(getattr(fn, "__name__", str(fn)))
        # internal: an exception the job did not raise on purpose (CalibError, MultipartError,
        # memory and death are answered above); the HTTP layer answers it as err_internal
        raise core_errors.InternalError(
            f"{getattr(fn, '__name__', fn)} failed in the worker: {msg[1]}")

    def warm(self) -> None:
        """Start one worker ahead of the first job (its imports take a second or two)."""
        try:
            w = self._acquire(0.0)
        except PoolBusy:
            return
        try:
            w.conn.send((_ping, ()))
            if w.conn.poll(60):
                w.conn.recv()
                w.cold = False
        except (BrokenPipeError, EOFError, OSError):
            w.kill()
            w = None
        self._release(w)

    def close(self) -> None:
        """Stop the idle workers (a busy one is stopped by its job's end)."""
        with self._cond:
            idle, self._idle = self._idle, []
        for w in idle:
            w.kill()

    def stats(self) -> dict:
        with self._cond:
            return {"running": self._running, "waiting": self._waiting,
                    "idle": len(self._idle), "size": self.size}


def worker_cpus(spec: str | None = None) -> set[int] | None:
    """The CPUs the worker processes run on: ``GANTRYCAL_WORKER_CPUS`` = ``last`` (default:
    the last CPU this process may use, when it may use 2 or more), ``all`` (no pinning), or
    a list such as ``2,3``. The server itself is not pinned: its event loop finds the other
    CPUs free of upload parsing and analysis."""
    if spec is None:
        spec = os.environ.get("GANTRYCAL_WORKER_CPUS", "")
    spec = spec.strip().lower() or "last"
    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if spec == "all" or len(allowed) < 2:
        return None
    if spec == "last":
        return {allowed[-1]}
    try:
        cpus = {int(c) for c in spec.split(",") if c.strip()} & set(allowed)
    except ValueError:
        cpus = set()
    if not cpus:
        log.warning("GANTRYCAL_WORKER_CPUS=%r names none of the CPUs %s: workers not pinned",
                    spec, allowed)
    return cpus or None


def _ping() -> bool:
    import calib_core.formats  # noqa: F401 - the imports a first job would wait for
    import calib_core.pipeline  # noqa: F401

    return True


#: upload parsing: niced, so that a flood of uploads yields the CPU to the PLC's requests
#: (its jobs have a 60 s limit: a slower parse under load is fine)
POOL = WorkerPool(nice=UPLOAD_NICE, cpus=worker_cpus())
#: station analysis: one worker at normal priority (its 5 s limit must hold on a busy cell)
ANALYSIS_POOL = WorkerPool(size=1, max_waiting=8, cpus=worker_cpus())
