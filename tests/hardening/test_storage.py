"""Full disk and read-only data folder: a clear error, nothing half-written (real tmpfs
mounts; root only, skipped otherwise)."""

from __future__ import annotations

import errno
import hashlib
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from backend.app import create_app
from backend.config import Settings

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")


@pytest.fixture
def tiny_fs(tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _blobs_whole(data_dir: Path) -> list[str]:
    """Blob files whose content does not match their name (half-written), and stray temps."""
    bad = []
    for p in (data_dir / "blobs").rglob("*"):
        if p.is_file():
            stem = p.name.split(".")[0]
            if hashlib.sha256(p.read_bytes()).hexdigest() != stem:
                bad.append(p.name)
    return bad


def test_full_disk_is_507_and_nothing_is_half_written(tiny_fs, sim_files):
    settings = Settings(data_dir=tiny_fs / "data", viewer=False, source="upload",
                        analysis_timeout_s=None)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        sid = c.post("/api/v1/sessions", json={"board": sim_files.board}).json()["id"]
        for k, base in sim_files.touches.items():
            assert c.put(f"/api/v1/sessions/{sid}/touches/{k}", json={"base": base}
                         ).status_code == 200
        full = None
        before = None
        for name, (tcp, png, npy) in [*sim_files.stations.items(),
                                      *sim_files.verification_stations.items()] * 3:
            before = c.get(f"/api/v1/sessions/{sid}").json()
            r = c.put(f"/api/v1/sessions/{sid}/stations/{name}x",
                      files={"image": ("a.png", png), "cloud": ("c.npy", npy)},
                      data={"tcp": str(tcp)})
            if r.status_code != 200:
                full = r
                break
        assert full is not None, "the 3 MB disk never filled"
        assert full.status_code == 507, full.text
        assert full.json()["code"] == "storage_full"
        after = c.get(f"/api/v1/sessions/{sid}").json()
        assert after["revision"] == before["revision"]
        assert [s["name"] for s in after["stations"]] == [s["name"] for s in before["stations"]]
    assert _blobs_whole(tiny_fs / "data") == []


def test_read_only_data_folder_at_start_is_a_clear_refusal(tiny_fs):
    (tiny_fs / "data").mkdir()
    subprocess.run(["mount", "-o", "remount,ro", str(tiny_fs)], check=True)
    p = subprocess.run([sys.executable, "-m", "cli", "serve", "--data-dir",
                        str(tiny_fs / "data"), "--no-viewer", "--port", "0"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 2, p.stderr
    assert "read-only file system" in p.stderr and "Traceback" not in p.stderr


def test_read_only_while_running_is_503_storage_read_only(tmp_path, monkeypatch):
    settings = Settings(data_dir=tmp_path / "data", viewer=False)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        sid = c.post("/api/v1/sessions", json={}).json()["id"]
        store = c.app.state.store

        def ro(*a, **k):
            raise OSError(errno.EROFS, "Read-only file system")

        monkeypatch.setattr(store, "save_session", ro)
        r = c.put(f"/api/v1/sessions/{sid}/touches/A", json={"base": [0, 0, 0]})
        assert r.status_code == 503 and r.json()["code"] == "storage_read_only", r.text
        assert "/" not in r.json()["message"]
