"""The worker pool that parses uploads and analyses stations (backend/workers.py): a job past
its time limit is killed, one past the memory cap refused, a full queue refused at once, the
pool recovers after each; and through the API a malformed upload keeps its documented body."""

from __future__ import annotations

import errno
import os
import threading
import time

import pytest

from backend import upload_parsing, workers
from calib_core.errors import InternalError, InvalidInputError
from tests.backend.conftest import API, new_session, touch_all
from tests.hardening.worker_jobs import _allocate, _disk_error, _placement, _refuse, _sleep, _steps


@pytest.fixture(scope="module")
def pool():
    p = workers.WorkerPool(size=1, max_waiting=1, memory_limit=1 << 30)
    yield p
    p.close()


def test_worker_cpus_spec(monkeypatch):
    monkeypatch.setattr(workers.os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    assert workers.worker_cpus("last") == {3}
    assert workers.worker_cpus("all") is None
    assert workers.worker_cpus("1, 2") == {1, 2}
    assert workers.worker_cpus("7") is None and workers.worker_cpus("x") is None
    monkeypatch.setattr(workers.os, "sched_getaffinity", lambda pid: {0})
    assert workers.worker_cpus("last") is None  # one CPU: nothing to keep free


def test_workers_run_niced_on_their_cpus_and_never_real_time():
    cpus = sorted(os.sched_getaffinity(0))
    p = workers.WorkerPool(size=1, nice=workers.UPLOAD_NICE, cpus={cpus[-1]})
    try:
        where, nice, policy = p.run(_placement, (), timeout_s=30)
    finally:
        p.close()
    assert where == [cpus[-1]] and nice == os.nice(0) + workers.UPLOAD_NICE
    assert policy == os.SCHED_OTHER
    expected = {cpus[-1]} if len(cpus) >= 2 else None
    assert workers.POOL.cpus == workers.ANALYSIS_POOL.cpus == workers.worker_cpus("last") \
        == expected


def test_time_limit_kills_and_the_pool_recovers(pool):
    pid = pool.run(_sleep, (0,), timeout_s=30)
    with pytest.raises(workers.JobTimeout):
        pool.run(_sleep, (30,), timeout_s=0.5)
    assert pool.run(_sleep, (0,), timeout_s=30) != pid  # a new worker
    assert pool.stats()["running"] == 0


def test_each_step_has_its_own_limit(pool):
    # 4 steps of 0.4 s under a 1 s job limit: each step is within its own 1 s
    assert pool.run(_steps, ([1.0] * 4, 0.4), timeout_s=1.0) == 4
    with pytest.raises(workers.JobTimeout) as e:  # the third step's 0.2 s is too short
        pool.run(_steps, ([1.0, 1.0, 0.2], 0.4), timeout_s=1.0)
    assert e.value.step == "step 2" and e.value.timeout_s == 0.2
    assert pool.run(_sleep, (0,), timeout_s=30) and pool.stats()["running"] == 0


def test_next_step_outside_a_worker_does_nothing():
    assert _steps([0.001], 0.01) == 1  # run in this thread: no pipe, no limit


def test_a_full_or_read_only_disk_comes_back_as_its_oserror(pool):
    for code in (errno.ENOSPC, errno.EROFS):
        with pytest.raises(OSError) as e:
            pool.run(_disk_error, (code,), timeout_s=30)
        assert e.value.errno == code and "secret-path" not in str(e.value)
    with pytest.raises(InternalError):  # any other OSError is a bug in a job: err_internal
        pool.run(_disk_error, (errno.EIO,), timeout_s=30)


def test_memory_cap_refuses_and_the_pool_recovers(pool):
    with pytest.raises(workers.JobOutOfMemory):
        pool.run(_allocate, (2048,), timeout_s=60)
    assert pool.run(_allocate, (8,), timeout_s=60) == 8 << 17


def test_core_errors_come_back_whole(pool):
    with pytest.raises(InvalidInputError) as e:
        pool.run(_refuse, (), timeout_s=30)
    assert e.value.hint == "fix it" and e.value.fields["params"] == {"a": "1"}


def test_a_full_queue_is_refused_at_once(pool):
    pool.run(_sleep, (0,), timeout_s=30)  # warm
    threads = [threading.Thread(target=pool.run, args=(_sleep, (1.5,)),
                                kwargs={"timeout_s": 30}) for _ in range(2)]
    for t in threads:  # one runs, one waits
        t.start()
        time.sleep(0.2)
    t0 = time.perf_counter()
    with pytest.raises(workers.PoolBusy):
        pool.run(_sleep, (0,), timeout_s=30)
    assert time.perf_counter() - t0 < 0.5
    for t in threads:
        t.join()
    assert pool.stats() == {"running": 0, "waiting": 0, "idle": 1, "size": 1}


def test_busy_and_timeout_as_api_errors(monkeypatch, pool):
    monkeypatch.setattr(workers, "POOL", pool)
    with pytest.raises(upload_parsing.WorkersBusy) as e:
        monkeypatch.setattr(pool, "max_waiting", 0)
        t = threading.Thread(target=pool.run, args=(_sleep, (1.0,)), kwargs={"timeout_s": 30})
        t.start()
        time.sleep(0.3)
        upload_parsing.run(_sleep, (0,), 30, "bundle")
    t.join()
    assert e.value.status == 503 and e.value.code == "busy_workers"
    with pytest.raises(upload_parsing.Unprocessable) as e:
        upload_parsing.run(_sleep, (30,), 0.5, "station upload")
    body = e.value.to_dict()
    assert body["code"] == "upload_timeout" and body["message_code"] == "err_upload_timeout"
    assert body["params"]["what"]["code"] == "upload_what_station"


def test_malformed_uploads_keep_their_bodies(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    touch_all(c, sid, sim_files.touches)  # a state that takes stations: the body is parsed
    url = f"{API}/sessions/{sid}/stations/P0"
    r = c.put(url, content=b"--x\r\nnot a part", headers={
        "Content-Type": "multipart/form-data; boundary=x"})
    assert r.status_code == 422 and r.json()["code"] == "invalid_request", r.text
    r = c.put(url, files={"image": ("P0.png", b"")})
    assert r.status_code == 422 and "'image' and 'cloud'" in r.json()["message"], r.text
    _, png, _ = sim_files.stations["P0"]
    r = c.put(url, files={"image": ("P0.png", png), "cloud": ("P0.npy", b"\x93NUMPY junk")})
    assert r.status_code == 422 and r.json()["code"] == "invalid_input", r.text
    r = c.post(f"{API}/bundles", content=b"", headers={"Content-Type": "application/zip"})
    assert r.status_code == 422 and "empty upload" in r.json()["message"], r.text
    r = c.post(f"{API}/bundles", files={"other": ("b.zip", b"PK")})
    assert r.status_code == 422 and "'bundle'" in r.json()["message"], r.text
    r = c.post(f"{API}/bundles", content=b"not a zip", headers={"Content-Type": "application/zip"})
    assert r.status_code == 422 and r.json()["message_code"] == "err_upload_not_zip", r.text
