"""Where captures and robot TCPs come from.

Camera sources (``--source``):

- ``upload`` — files posted to ``PUT /sessions/{id}/stations/{name}``; ``{"capture": true}`` is
  refused (there is no camera to trigger).
- ``folder`` — the camera software drops image + cloud pairs into a folder (``--folder DIR``).
  Naming: ``<stem>.<image ext>`` + ``<stem>.<cloud ext>`` with the same stem, image ext one of
  ``png tif tiff bmp jpg jpeg``, cloud ext one of ``npy npz pcd ply`` (or ``<stem>_cloud.tif(f)``
  for a 3-channel XYZ TIFF), optionally ``<stem>.json`` with ``{"tcp": [x, y, z]}``. A capture
  takes the newest complete pair whose files have not changed for 0.2 s (so a half-written file
  is never read); a pair can be named explicitly with ``{"capture": true, "file": "<stem>"}``.
- ``sim`` — the simulated rig (:mod:`backend.sim_rig`) renders the board at the current TCP.

Robot TCP: typed with each request, pushed by the gateway (``POST /robot/tcp``, the latest
per robot id is kept and persisted), or the simulated rig's TCP.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib_core.formats import load_cloud, load_image
from calib_core.messages import sentence
from calib_core.session import check_point3

from .errors import Conflict, NotFound, Unprocessable
from .sim_rig import SimulatedRig
from .store import Store

log = logging.getLogger("gantrycal.backend.sources")

IMAGE_EXTS = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg")
CLOUD_EXTS = (".npy", ".npz", ".pcd", ".ply")
SETTLE_S = 0.2


@dataclass
class Captured:
    image: np.ndarray | None
    cloud: np.ndarray
    tcp: np.ndarray | None  # None: the caller decides (pushed TCP)
    tcp_source: str
    origin: str  # "sim", "folder:<stem>", "upload"


class CameraSource:
    kind = "upload"

    def capture(self, tcp=None, file: str | None = None) -> Captured:
        raise Conflict(
            code="capture_unavailable", message_code="err_capture_upload_source",
            source=self.kind,
            hint_items=[sentence("hint_capture_upload_source")],
        )


class UploadSource(CameraSource):
    kind = "upload"


class SimSource(CameraSource):
    kind = "sim"

    def __init__(self, rig: SimulatedRig) -> None:
        self.rig = rig

    def capture(self, tcp=None, file=None) -> Captured:
        cap = self.rig.capture(tcp)
        return Captured(cap.image, cap.cloud, np.asarray(cap.tcp_reported, float), "sim", "sim")


class FolderSource(CameraSource):
    kind = "folder"

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._lock = threading.Lock()
        self._watcher: threading.Thread | None = None
        self._stop = threading.Event()

    def watch(self, on_new_pair, interval_s: float = 0.5) -> None:
        """Poll the folder; call ``on_new_pair(pair_summary)`` when a new complete pair has
        settled (the wizard shows "new capture ready" from the event it publishes)."""
        def run():
            last = None
            while not self._stop.wait(interval_s):
                try:
                    pairs = [p for p in self.pairs() if time.time() - p["mtime"] >= SETTLE_S]
                except Exception:  # folder missing for a while: keep watching
                    continue
                if pairs and (pairs[0]["stem"], pairs[0]["mtime"]) != last:
                    if last is not None:
                        on_new_pair(summary(pairs[0]))
                    last = (pairs[0]["stem"], pairs[0]["mtime"])
                elif not pairs:
                    last = ("", 0.0)

        self._watcher = threading.Thread(target=run, daemon=True, name="folder-watch")
        self._watcher.start()

    def close(self) -> None:
        self._stop.set()

    def pairs(self) -> list[dict]:
        """Complete pairs, newest first: ``{stem, image, cloud, meta, mtime}``."""
        if not self.folder.is_dir():
            raise Conflict(
                code="capture_unavailable", message_code="err_capture_folder_missing",
                params={"folder": str(self.folder)},
                hint_items=[sentence("hint_capture_folder_missing")],
            )
        files: dict[str, dict] = {}
        for p in self.folder.iterdir():
            if not p.is_file() or p.name.startswith("."):
                continue
            suf = p.suffix.lower()
            stem = p.stem
            if suf in (".tif", ".tiff") and stem.endswith("_cloud"):
                files.setdefault(stem[: -len("_cloud")], {})["cloud"] = p
            elif suf in IMAGE_EXTS:
                files.setdefault(stem, {})["image"] = p
            elif suf in CLOUD_EXTS:
                files.setdefault(stem, {})["cloud"] = p
            elif suf == ".json":
                files.setdefault(stem, {})["meta"] = p
        out = []
        for stem, f in files.items():
            if "cloud" in f and "image" in f:
                mtime = max(f[k].stat().st_mtime for k in ("image", "cloud"))
                out.append({"stem": stem, "mtime": mtime, **f})
        out.sort(key=lambda d: d["mtime"], reverse=True)
        return out

    def capture(self, tcp=None, file=None) -> Captured:
        with self._lock:
            pairs = self.pairs()
            if file is not None:
                pairs = [p for p in pairs if p["stem"] == file]
                if not pairs:
                    raise NotFound(
                        code="capture_not_found",
                        message_code="err_capture_pair_missing",
                        params={"file": repr(file), "folder": str(self.folder)},
                        hint_items=[sentence("hint_capture_files")],
                    )
            now = time.time()
            ready = [p for p in pairs if now - p["mtime"] >= SETTLE_S]
            if not ready:
                raise Conflict(
                    code="capture_not_ready",
                    message_code="err_capture_not_ready", params={"folder": str(self.folder)},
                    hint_items=[sentence("hint_capture_trigger")],
                )
            pair = ready[0]
        image = load_image(pair["image"].read_bytes(), name=pair["image"].name)
        cloud = load_cloud(pair["cloud"].read_bytes(), name=pair["cloud"].name,
                           image_shape=image.shape[:2]).xyz
        tcp_out, tcp_source = (None, "robot")
        if tcp is not None:
            tcp_out, tcp_source = check_point3(tcp, name="tcp"), "typed"
        elif "meta" in pair:
            try:
                meta = json.loads(pair["meta"].read_text())
            except (OSError, ValueError):
                raise Unprocessable(
                    code="invalid_capture_meta", message_code="err_capture_meta_json",
                    params={"name": pair["meta"].name},
                    hint_items=[sentence("hint_capture_meta", example='{"tcp": [x, y, z]}')],
                ) from None
            if isinstance(meta, dict) and "tcp" in meta:
                tcp_out = check_point3(meta["tcp"], name=f"{pair['meta'].name} tcp")
                tcp_source = "folder"
        return Captured(image, cloud, tcp_out, tcp_source, f"folder:{pair['stem']}")


def summary(pair: dict) -> dict:
    return {"stem": pair["stem"], "mtime": pair["mtime"],
            **{k: pair[k].name for k in ("image", "cloud", "meta") if k in pair}}


def make_camera(settings, rig: SimulatedRig | None) -> CameraSource:
    if settings.source == "sim":
        return SimSource(rig)
    if settings.source == "folder":
        return FolderSource(settings.folder)
    return UploadSource()


class RobotTcp:
    """The latest TCP pushed per robot id (persisted), or the simulated rig's TCP."""

    _KV = "robot_tcp"

    def __init__(self, store: Store, rig: SimulatedRig | None = None) -> None:
        self.store = store
        self.rig = rig
        self._lock = threading.Lock()
        self._latest: dict[str, dict] = dict(store.get_kv(self._KV, {}) or {})
        #: robots whose TCP was read back from the store (pushed before a restart): stale
        #: until the gateway pushes again, as the robot may have moved in between
        self._restored: set[str] = set(self._latest)

    #: pushes are persisted at most this often (the latest wins): a gateway pushing at 50 Hz
    #: must not wait for one fsync per push; a kill loses at most this much of the stream,
    #: which the gateway repeats anyway (touches use the in-memory latest)
    PERSIST_EVERY_S = 0.2

    def push(self, tcp, robot_id: str) -> dict:
        p = check_point3(tcp, name="tcp")
        entry = {"tcp": p.tolist(), "robot_id": robot_id, "at": time.time()}
        with self._lock:
            self._latest[robot_id] = entry
            self._restored.discard(robot_id)
            if getattr(self, "_flush_timer", None) is None:
                self._flush_timer = threading.Timer(self.PERSIST_EVERY_S, self._flush)
                self._flush_timer.daemon = True
                self._flush_timer.start()
        if self.rig is not None:  # on the sim, the gateway's TCP is where the gantry is
            self.rig.jog(p)
        return entry

    def _flush(self) -> None:
        with self._lock:
            self._flush_timer = None
            latest = dict(self._latest)
        try:
            self.store.set_kv(self._KV, latest)
        except Exception:  # a full/read-only disk: the in-memory TCP still serves touches
            log.exception("persisting the robot TCP failed")

    def flush(self) -> None:
        """Persist the latest TCPs now (shutdown, tests)."""
        with self._lock:
            t, self._flush_timer = getattr(self, "_flush_timer", None), None
        if t is not None:
            t.cancel()
        self._flush()

    def latest(self, robot_id: str) -> dict | None:
        if self.rig is not None:
            return {"tcp": self.rig.tcp.tolist(), "robot_id": robot_id, "at": time.time(),
                    "source": "sim"}
        with self._lock:
            e = self._latest.get(robot_id)
            stale = robot_id in self._restored
        if e is None:
            return None
        # age_s: seconds since the gateway pushed it; stale: restored after a restart
        age = max(0.0, time.time() - float(e.get("at") or 0.0))
        return {**e, "source": "robot", "stale": stale, "age_s": round(age, 1)}

    def require(self, robot_id: str) -> tuple[np.ndarray, str]:
        e = self.latest(robot_id)
        if e is None:
            raise Conflict(
                code="no_robot_tcp", message_code="err_no_robot_tcp",
                params={"robot_id": robot_id},
                robot_id=robot_id,
                hint_items=[sentence(
                    "hint_no_robot_tcp", robot_id=robot_id)],
            )
        if e.get("stale"):
            raise self._stale_error(robot_id, e["age_s"])
        return np.array(e["tcp"], float), e.get("source", "robot")

    @staticmethod
    def _stale_error(robot_id: str, age_s: float) -> Conflict:
        age = f"{age_s:.0f}"
        return Conflict(
            code="robot_tcp_stale", robot_id=robot_id, age_s=age_s,
            message_code="err_robot_tcp_stale", params={"robot_id": robot_id, "s": age},
            hint_items=[sentence("hint_robot_tcp_stale")],
        )
