"""Backend fixtures: a fresh app per test on tmp_path, and one simulated session reused as files."""

from __future__ import annotations

import subprocess
import warnings
from dataclasses import dataclass

import numpy as np
import pytest

from backend.app import create_app
from backend.config import Settings
from calib_core.formats import write_npy
from calib_core.formats.images import encode_png
from calib_core.simulate import RigConfig, simulate_session

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

API = "/api/v1"
SEED = 7


def small_sim_session(seed: int):
    """A simulated session on a small camera (364×272 px), tolerance 5 mm: fast to upload."""
    cfg = RigConfig(width=364, height=272, fx=700.0, fy=700.0)
    session, _ = simulate_session(seed, config=cfg)
    session.meta["tolerance_mm"] = 5.0
    return session


def make_client(tmp_path, **overrides) -> TestClient:
    raise_exc = overrides.pop("raise_server_exceptions", True)
    settings = Settings(data_dir=tmp_path / "data", viewer=False, **overrides)
    return TestClient(create_app(settings), raise_server_exceptions=raise_exc)


@pytest.fixture
def client(tmp_path) -> TestClient:
    """Sim source, no token."""
    with make_client(tmp_path) as c:
        yield c


@pytest.fixture
def upload_client(tmp_path) -> TestClient:
    with make_client(tmp_path, source="upload") as c:
        yield c


@dataclass
class SimFiles:
    """A simulated session as upload-ready files, with its ground truth."""

    board: dict
    touches: dict[str, list[float]]
    stations: dict[str, tuple[list[float], bytes, bytes]]  # name → (tcp, png, npy)
    verification_touches: dict[str, list[float]]
    verification_stations: dict[str, tuple[list[float], bytes, bytes]]
    truth: dict
    session: object


def _files(stations):
    return {s.name: ([float(v) for v in s.tcp], encode_png(s.image), write_npy(s.cloud))
            for s in stations}


@pytest.fixture(scope="session")
def sim_files() -> SimFiles:
    session, truth = simulate_session(SEED)
    return SimFiles(
        board=session.board.to_dict(),
        touches={t.corner: t.base.tolist() for t in session.touches},
        stations=_files(session.stations),
        verification_touches={t.corner: t.base.tolist() for t in session.verification_touches},
        verification_stations=_files(session.verification_stations),
        truth=truth,
        session=session,
    )


def upload_station(c: TestClient, sid: str, name: str, files, *, phase="calibration",
                   headers=None, tcp=None):
    tcp0, png, npy = files
    prefix = "" if phase == "calibration" else "verification/"
    return c.put(
        f"{API}/sessions/{sid}/{prefix}stations/{name}",
        files={"image": (f"{name}.png", png, "image/png"),
               "cloud": (f"{name}.npy", npy, "application/octet-stream")},
        data={"tcp": str(tcp if tcp is not None else tcp0)},
        headers=headers or {},
    )


def new_session(c: TestClient, **body) -> dict:
    """A new session; with an operator unless the test says otherwise (operator=None): the
    server requires one by default."""
    body.setdefault("operator", "ada")
    body = {k: v for k, v in body.items() if v is not None}
    r = c.post(f"{API}/sessions", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def touch_all(c, sid, touches: dict, phase="calibration"):
    prefix = "" if phase == "calibration" else "verification/"
    last = None
    for k, base in touches.items():
        last = c.put(f"{API}/sessions/{sid}/{prefix}touches/{k}", json={"base": base})
        assert last.status_code == 200, last.text
    return last.json()


def solved_upload_session(c, sim_files: SimFiles, verification=True, **body) -> str:
    """Upload the whole simulated session through the API; returns the session id."""
    sid = new_session(c, board=sim_files.board, **body)["id"]
    touch_all(c, sid, sim_files.touches)
    for name, f in sim_files.stations.items():
        r = upload_station(c, sid, name, f)
        assert r.status_code == 200, r.text
    r = c.post(f"{API}/sessions/{sid}/solve")
    assert r.status_code == 200, r.text
    if verification:
        touch_all(c, sid, sim_files.verification_touches, "verification")
        for name, f in sim_files.verification_stations.items():
            r = upload_station(c, sid, name, f, phase="verification")
            assert r.status_code == 200, r.text
    return sid


def rotation_error_deg(Ra, Rb) -> float:
    c = (np.trace(np.asarray(Ra).T @ np.asarray(Rb)) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


@pytest.fixture(scope="session")
def pg_cluster():
    """One throw-away PostgreSQL cluster for the test run (tests/backend/pg_cluster.py)."""
    from .pg_cluster import Cluster

    try:
        cluster = Cluster()
    except RuntimeError as e:  # the package is not installed (and could not be)
        pytest.skip(f"no PostgreSQL server for the tests: {e}")
    try:
        cluster.start()
    except subprocess.CalledProcessError as e:  # installed but broken: a failure, not a skip
        cluster.stop()
        pytest.fail(f"the test PostgreSQL cluster did not start: {e}\n"
                    f"{(e.stderr or b'').decode()[-800:]}")
    yield cluster
    cluster.stop()


@pytest.fixture
def pg_url(pg_cluster):
    """A fresh, empty database on the test cluster (dropped afterwards)."""
    name = pg_cluster.new_database()
    yield pg_cluster.url(name)
    pg_cluster.drop_database(name)
