"""Bundle imports prepared in a worker (backend/bundle_prep.py, backend/staging.py): the
server process receives no arrays, the staging directory is gone after every import (stored,
refused, disk full), a station's analysis is bounded by its own limit, and the imported
session equals the one the wizard's operations make."""

from __future__ import annotations

import hashlib
import os
import pickle
import subprocess
import time

import pytest

from backend import staging
from backend.bundle_prep import prepare_bundle_job
from backend.config import Settings
from calib_core.formats import bundle_to_zip_bytes
from tests.backend.conftest import API, make_client, small_sim_session


@pytest.fixture(scope="module")
def small():
    return small_sim_session(3)


@pytest.fixture(scope="module")
def bundle(small):
    return bundle_to_zip_bytes(small)


def _post(c, data):
    return c.post(f"{API}/bundles?filename=cell.zip", content=data,
                  headers={"content-type": "application/zip"})


def _no_timings(v):
    """A stored result without its run times (everything else is deterministic)."""
    if isinstance(v, dict):
        return {k: _no_timings(x) for k, x in v.items() if "timing" not in k}
    if isinstance(v, list):
        return [_no_timings(x) for x in v]
    return v


def _staging_left(data_dir):
    root = data_dir / "staging"
    return sorted(p.name for p in root.iterdir()) if root.is_dir() else []


def test_the_prepared_bundle_carries_no_arrays(tmp_path, small, bundle):
    body = tmp_path / "body"
    body.write_bytes(bundle)
    stage = staging.new_dir(tmp_path / "staging")
    prepared = prepare_bundle_job(str(body), "application/zip", Settings(viewer=False),
                                  {"filename": "cell.zip"}, str(stage))
    # what crosses back to the server: names, TCPs, analyses (44 centres each), no pixels
    assert len(pickle.dumps(prepared)) < 0.02 * len(bundle)
    staged = prepared.stations + prepared.verification_stations
    assert [s.name for s in staged] == [s.name for s in small.stations
                                        + small.verification_stations]
    for s in staged:  # each blob file finished and named by its content, as put_blob names it
        for name in (s.image_blob, s.cloud_blob):
            assert hashlib.sha256((stage / name).read_bytes()).hexdigest() + ".npy" == name
        assert s.analysis.detection.found and s.error is None


def test_an_import_through_the_workers_leaves_no_staging(tmp_path, bundle):
    with make_client(tmp_path, source="upload") as c:  # the real worker pools
        r = _post(c, bundle)
        assert r.status_code == 201, r.text
        again = _post(c, bundle)  # the same blobs again: adopted once, the copies dropped
        assert again.status_code == 201, again.text
        sid = r.json()["id"]
        assert _no_timings(r.json()["result"]) == _no_timings(again.json()["result"])
        bundle_back = c.get(f"{API}/sessions/{sid}/bundle")
        assert bundle_back.status_code == 200
    assert _staging_left(tmp_path / "data") == []
    for p in (tmp_path / "data" / "blobs").rglob("*.npy"):
        assert hashlib.sha256(p.read_bytes()).hexdigest() == p.name.split(".")[0]


def test_import_equals_the_in_thread_path(tmp_path, bundle):
    """Workers or not, the same stored result (the analyses are deterministic)."""
    results = []
    for k, kw in enumerate(({}, {"analysis_timeout_s": None, "upload_parse_timeout_s": None})):
        with make_client(tmp_path / str(k), source="upload", **kw) as c:
            r = _post(c, bundle)
            assert r.status_code == 201, r.text
            results.append(r.json()["result"])
    assert _no_timings(results[0]) == _no_timings(results[1])


def test_a_refused_import_leaves_nothing(tmp_path, small):
    bad = small_sim_session(3)
    bad.stations[1].image[:] = 0  # PX: the board out of view
    with make_client(tmp_path, source="upload") as c:
        r = _post(c, bundle_to_zip_bytes(bad))
        assert r.status_code == 422, r.text
        assert r.json()["code"] == "grid_not_found" and r.json()["station"] == "PX"
        assert c.get(f"{API}/sessions").json() == []
    assert _staging_left(tmp_path / "data") == []


def test_a_station_past_its_analysis_limit_is_named(tmp_path, bundle):
    with make_client(tmp_path, source="upload", analysis_timeout_s=0.001) as c:
        r = _post(c, bundle)
        assert r.status_code == 422, r.text
        body = r.json()
        assert body["code"] == "analysis_timeout" and body["station"] == "P0", body
        assert "P0" in body["message"]
    assert _staging_left(tmp_path / "data") == []


def test_leftovers_of_a_killed_server_are_swept(tmp_path):
    root = tmp_path / "staging"
    old = staging.new_dir(root)
    (old / "body").write_bytes(b"x" * 10)
    past = time.time() - staging.LEFTOVER_S - 60
    os.utime(old, (past, past))
    fresh = staging.new_dir(root)
    assert not old.exists() and fresh.exists()
    young = staging.new_dir(root)  # a running request's directory is kept
    assert fresh.exists() and young.exists()
    dead = root / "999999999-0123"  # a killed server's (no such process)
    dead.mkdir()
    (root / "junk").mkdir()  # not ours
    assert staging.sweep(root) == 2 and not dead.exists() and fresh.exists()
    assert staging.free_bytes(tmp_path / "not" / "made") > 0  # its nearest existing folder


@pytest.fixture
def small_fs(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")

    def mount(size_mb):
        mnt = tmp_path / f"mnt{size_mb}"
        mnt.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs",
                            str(mnt)], capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
        mounted.append(mnt)
        return mnt

    mounted = []
    yield mount
    for mnt in mounted:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.mark.parametrize("size_mb, reserve, message_code", [
    (4, None, "err_storage_low"),  # too little room for the 8.7 MB body: refused unread
    (13, 0, "err_storage_full"),   # the body fits, its staged blobs do not (in the worker)
])
def test_a_full_disk_during_an_import_is_507_and_leaves_nothing(small_fs, bundle, size_mb,
                                                                reserve, message_code,
                                                                monkeypatch):
    mnt = small_fs(size_mb)
    if reserve is not None:
        monkeypatch.setattr(staging, "RESERVE_BYTES", reserve)
    with make_client(mnt, source="upload", raise_server_exceptions=False) as c:
        r = _post(c, bundle)
        assert r.status_code == 507, r.text
        body = r.json()
        assert body["code"] == "storage_full" and body["message_code"] == message_code, body
        assert str(mnt) not in r.text
        assert c.get(f"{API}/sessions").json() == []
        assert c.get(f"{API}/health").status_code == 200
    assert _staging_left(mnt / "data") == []
    for p in (mnt / "data" / "blobs").rglob("*"):
        if p.is_file():  # whatever is there is whole
            assert hashlib.sha256(p.read_bytes()).hexdigest() == p.name.split(".")[0]


def test_an_import_cut_off_by_a_kill_is_dropped_at_the_next_start(tmp_path):
    from backend.store import SessionRec, open_store
    from backend.workflow import INITIAL_STATE

    store = open_store(tmp_path / "data")
    now = time.time()
    for sid, importing in (("cutoff", True), ("kept", False)):
        store.create_session(SessionRec(id=sid, created_at=now, updated_at=now, revision=1,
                                        state=INITIAL_STATE.value, setup={"board": {}},
                                        importing=importing))
    (store.staging_root / "999999999-dead").mkdir(parents=True)
    with make_client(tmp_path, source="upload") as c:
        ids = [s["id"] for s in c.get(f"{API}/sessions").json()]
    assert ids == ["kept"]
    assert _staging_left(tmp_path / "data") == []
