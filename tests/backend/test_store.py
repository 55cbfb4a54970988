"""The store suite, on SQLite (backend/store.py) and on a real PostgreSQL server
(backend/store_pg.py, a throw-away cluster the run starts: tests/backend/pg_cluster.py):
atomic content-hashed blobs, session round trip, revisions, history, blob collection."""

from __future__ import annotations

import os
import threading
import time

import pytest

from backend import store as store_module
from backend.store import (
    NameTaken,
    RevisionConflict,
    SessionRec,
    SqliteStore,
    StationRec,
    StoreUnavailable,
    TouchRec,
    open_store,
)


@pytest.fixture(params=["sqlite", "postgresql"])
def make(request, tmp_path):
    """``make(data_dir=tmp_path)`` opens a store of the kind (each call: another connection,
    as another server would have; PostgreSQL: one fresh database per test)."""
    opened = []
    url = request.getfixturevalue("pg_url") if request.param == "postgresql" else None

    def _make(data_dir=tmp_path, cell_id="cell-A"):
        st = (SqliteStore(data_dir, cell_id=cell_id) if url is None else
              open_store(url, data_dir=data_dir, cell_id=cell_id, upgrade=True))
        opened.append(st)
        return st

    _make.kind = request.param
    _make.url = url
    yield _make
    for st in opened:
        st.close()


def session(sid="s1") -> SessionRec:
    now = time.time()
    return SessionRec(id=sid, created_at=now, updated_at=now, revision=1, state="touching",
                      setup={"board": {}, "robot_id": "r", "camera_id": "c"})


def test_blobs_are_content_hashed_and_written_once(tmp_path, make):
    st = make()
    a = st.put_blob(b"hello", ".npy")
    assert a == st.put_blob(b"hello", ".npy")  # same content, same file
    assert a.startswith("2cf24dba") and a.endswith(".npy")
    assert st.read_blob(a) == b"hello"
    assert st.blob_path(a).parent.name == a[:2]
    leftovers = [p for p in (tmp_path / "blobs").rglob(".tmp-*")]
    assert leftovers == []
    for bad in ("../x", ".hidden", "a/b", ""):
        with pytest.raises(ValueError):
            st.blob_path(bad)


def test_a_failed_blob_write_leaves_no_file(tmp_path, monkeypatch, make):
    st = make()

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        st.put_blob(b"data")
    assert [p for p in (tmp_path / "blobs").rglob("*") if p.is_file()] == []


def test_session_round_trip_and_revisions(tmp_path, make):
    st = make()
    rec = st.create_session(session())
    rec.touches["A"] = TouchRec("A", [1.0, 2.0, 3.0], "typed", 1.0, warnings=["w"])
    rec.stations["P0"] = StationRec("P0", [0, 0, 0], "sim", "i.npy", "c.npy", 4, 5,
                                    {"circles_found": 44}, 2.0, seq=1)
    rec.verification_touches["A"] = TouchRec("A", [4.0, 5.0, 6.0], "sim", 3.0, stale=True)
    rec.state = "capturing"
    saved, _ = st.save_session(rec, 1)
    assert saved.revision == 2
    back = make().load_session("s1")  # a second connection sees it all
    assert back.revision == 2 and back.state == "capturing"
    assert back.touches["A"] == rec.touches["A"]
    assert back.stations["P0"] == rec.stations["P0"]
    assert back.verification_touches["A"].stale is True
    with pytest.raises(RevisionConflict):
        st.save_session(back, 1)
    assert st.list_sessions()[0]["id"] == "s1"
    assert st.delete_session("s1") and st.load_session("s1") is None


def test_concurrent_writers_on_one_revision_one_wins(tmp_path, make):
    st = make()
    other = make()  # another connection (PostgreSQL: as a second server would)
    st.create_session(session())
    results = []

    def write(i):
        rec = (st, other)[i % 2].load_session("s1")
        rec.setup["writer"] = i
        try:
            (st, other)[i % 2].save_session(rec, 1)
            results.append(i)
        except RevisionConflict:
            pass

    threads = [threading.Thread(target=write, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 1
    assert st.load_session("s1").setup["writer"] == results[0]


def test_calibration_history_one_active_per_pair(tmp_path, make):
    st = make()
    st.create_session(session())

    def accept(robot, name=None):
        rec = st.load_session("s1")
        cal = {"session_id": "s1", "robot_id": robot, "camera_id": "c", "name": name,
               "method": "lsq", "lift": "plane", "cam2tool": [[1, 0, 0, 0]] * 4,
               "result": {}, "verification": {"max_mm": 0.1}}
        return st.save_session(rec, rec.revision, cal)[1]

    a, b, c = accept("r1", "first"), accept("r1"), accept("r2")
    assert [x.id for x in st.active_calibrations()] == [c, b]
    assert [x.id for x in st.list_calibrations("r1")] == [b, a]
    assert st.find_calibration_by_name("first").id == a
    st.activate_calibration(a)
    assert [x.id for x in st.active_calibrations("r1")] == [a]
    assert st.get_calibration(c).active  # another pair is untouched
    assert st.activate_calibration(999) is None
    assert st.get_calibration(a).cell_id == "cell-A"
    audit = st.list_audit("r1")
    assert [(x["action"], x["calibration_id"], x["cell_id"]) for x in audit] == [
        ("activated", a, "cell-A"), ("accepted", b, "cell-A"), ("accepted", a, "cell-A")]
    with pytest.raises(NameTaken):  # the name is the registry's, not the session's
        accept("r3", "first")
    assert [x.id for x in st.list_calibrations("r3")] == []


def test_concurrent_accepts_on_one_pair_leave_one_active(tmp_path, make):
    stores = [make() for _ in range(4)]
    for i in range(8):
        stores[0].create_session(session(f"s{i}"))
    barrier = threading.Barrier(8)

    def accept(i):
        st = stores[i % 4]
        rec = st.load_session(f"s{i}")
        barrier.wait()
        st.save_session(rec, 1, {"session_id": rec.id, "robot_id": "r", "camera_id": "c",
                                 "method": "lsq", "lift": "plane", "cam2tool": [[1.0]],
                                 "result": {}})

    threads = [threading.Thread(target=accept, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(stores[1].list_calibrations("r", "c")) == 8
    active = stores[2].active_calibrations("r", "c")
    assert len(active) == 1 and active[0].id == max(c.id for c in stores[3].list_calibrations())


def test_kv(tmp_path, make):
    st = make()
    assert st.get_kv("k", "d") == "d"
    st.set_kv("k", {"a": [1, 2]})
    st.set_kv("k", {"a": [3]})
    assert st.get_kv("k") == {"a": [3]}
    if make.kind == "postgresql":  # one database, many cells: each its own key/values
        other = make(tmp_path / "b", cell_id="cell-B")
        assert other.get_kv("k") is None
        other.set_kv("k", 1)
        assert st.get_kv("k") == {"a": [3]}


def test_store_url_picks_the_store(tmp_path):
    assert isinstance(open_store(tmp_path), SqliteStore)
    with pytest.raises(ValueError, match="data dir"):
        open_store("postgresql://db/gantrycal")
    with pytest.raises(StoreUnavailable, match="cannot connect") as e:
        open_store(f"postgresql://u:secret@127.0.0.1:{_closed_port()}/x", data_dir=tmp_path)
    assert "secret" not in str(e.value) + e.value.where
    st = open_store(f"postgresql://u:secret@127.0.0.1:{_closed_port()}/x", data_dir=tmp_path,
                    fallback_sqlite=True)
    assert isinstance(st, SqliteStore) and st.describe()["fallback"] is True
    assert "cannot connect" in st.describe()["reason"]


def _closed_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # nothing listens there once closed


def _blob_files(tmp_path):
    return sorted(p.name for p in (tmp_path / "blobs").glob("??/*") if p.is_file())


def _with_station(st, sid, image, cloud):
    rec = st.create_session(session(sid))
    rec.stations["P0"] = StationRec("P0", [0, 0, 0], "sim", image, cloud, 4, 5, {}, 1.0)
    st.save_session(rec, 1)


def test_collect_blobs_removes_only_what_nothing_names(tmp_path, make):
    st = make()
    shared, only_a, only_b = st.put_blob(b"shared"), st.put_blob(b"a"), st.put_blob(b"b", ".png")
    _with_station(st, "a", only_a, shared)
    _with_station(st, "b", only_b, shared)  # same content hash: one file, two sessions
    cal_only = st.put_blob(b"cal")
    rec = st.load_session("b")
    st.save_session(rec, 2, calibration={
        "robot_id": "r", "camera_id": "c", "method": "lsq", "lift": "plane",
        "cam2tool": [[1.0]], "result": {"station_images": [cal_only]}})
    (tmp_path / "blobs" / "notes.txt").write_text("not a blob")
    assert st.collect_blobs() == (0, 0)
    assert st.delete_session("a")
    assert st.collect_blobs() == (1, 1)  # only a's own image
    assert _blob_files(tmp_path) == sorted([shared, only_b, cal_only])
    assert st.delete_session("b")
    st.collect_blobs()
    # the calibration (kept in the history after its session went) still names its blob
    assert _blob_files(tmp_path) == [cal_only]
    assert (tmp_path / "blobs" / "notes.txt").is_file()


def test_collect_blobs_keeps_blobs_whose_row_is_not_committed(tmp_path, monkeypatch, make):
    st = make()
    _with_station(st, "a", None, st.put_blob(b"cloud"))
    assert st.delete_session("a")
    # another request uploads the same content but has not saved its session yet
    name = st.put_blob(b"cloud")
    done = threading.Event()

    def other_request():
        st.collect_blobs()  # e.g. someone else's DELETE meanwhile, in another thread
        done.set()

    threading.Thread(target=other_request).start()
    assert done.wait(10)
    assert st.read_blob(name) == b"cloud"
    _with_station(st, "b", None, name)  # committed: named by a row now
    assert st.collect_blobs() == (0, 0) and st.read_blob(name) == b"cloud"
    # a blob whose request failed before its row was written stays for an hour, then goes
    lost = st.put_blob(b"lost")
    st.collect_blobs()
    assert lost in _blob_files(tmp_path)
    monkeypatch.setattr(store_module, "_IN_FLIGHT_S", 0.0)
    st.collect_blobs()
    assert lost not in _blob_files(tmp_path) and name in _blob_files(tmp_path)


def test_delete_session_removes_its_capture_files_but_not_shared_ones(tmp_path):
    from calib_core.formats import bundle_to_zip_bytes
    from calib_core.simulate import simulate_session

    from .conftest import make_client

    zipped = bundle_to_zip_bytes(simulate_session(3)[0])
    with make_client(tmp_path, source="upload") as c:
        ids = []
        for name in ("line 3/cell2.zip", None):  # the same captures twice: shared blobs
            r = c.post("/api/v1/bundles", content=zipped, params={"filename": name} if name
                       else {}, headers={"content-type": "application/zip"})
            assert r.status_code == 201, r.text
            ids.append(r.json()["id"])
        # the list tells the imports apart by the uploaded file's name (none sent: null)
        names = {s["id"]: s["bundle_name"] for s in c.get("/api/v1/sessions").json()}
        assert names == {ids[0]: "cell2.zip", ids[1]: None}
        blobs = _blob_files(tmp_path / "data")
        assert len(blobs) >= 8
        assert c.delete(f"/api/v1/sessions/{ids[0]}").status_code == 200
        assert _blob_files(tmp_path / "data") == blobs  # all still named by the other session
        assert c.get(f"/api/v1/sessions/{ids[1]}/bundle").status_code == 200
        assert c.delete(f"/api/v1/sessions/{ids[1]}").status_code == 200
        assert _blob_files(tmp_path / "data") == []
