"""The 3D view: owns the viser server and draws a session. It computes nothing.

Everything drawn comes from the stored session (touches, stations, the solve result and the
verification figures); frames are placed with the transforms the session already holds, and
viser's scene graph chains them (``base ← tool (TCP) ← camera (cam2tool) ← cloud``), so after a
solve every station cloud lands in the base frame — where they must overlap. Before a solve
the camera frame is unknown: the clouds are drawn as if the camera looked straight down from the
TCP (a display assumption, labelled in the scene), so each capture shows at once.

Scene units are metres (viser's camera and grid expect them): mm ÷ 1000 at the draw boundary.
Nodes keep stable names and are updated in place; nodes of a previous drawing that are not part
of the new one are removed, so a tab opened later replays only the current scene.

Runs in its own thread (viser has its own asyncio loop); store events only set a flag, so a
write is never slowed by drawing.
"""

from __future__ import annotations

import io
import logging
import threading
from typing import Any

import numpy as np

from calib_core.verify import DEFAULT_TOLERANCE_MM

log = logging.getLogger("gantrycal.backend.viewer")

MM = 1e-3  # scene unit per mm
MAX_CLOUD_POINTS = 12_000  # per station, for display (a full cloud is ~400k points)
WORST_LABELLED = 3
STATION_COLOURS = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
]
TOUCH_COLOUR = (230, 20, 20)
VERIFY_TOUCH_COLOUR = (20, 20, 230)
CENTRE_COLOUR = (255, 215, 0)


# the scene's few words, in the wizard's language (PUT /viser/focus {"lang": ...}); the notes
# are wrapped ("\n", viser stacks the lines) to at most CAPTION_COLUMNS columns (a CJK character
# counts two): a label runs to the right of its anchor and the view is ~470 px wide in the wizard
CAPTION_COLUMNS = 44
LABELS = {
    "en": {
        "base": "base", "gantry": "gantry {axis}", "stale": " (stale)",
        "uncal": "not solved yet: clouds drawn as if\nthe camera looked straight down",
        "solved": "solved: all station clouds in the\nbase frame (they should overlap)",
        "verification": "verification: error vectors drawn ×{scale}\n"
                        "green ≤ {half} mm, red ≥ {tol} mm (tolerance)",
    },
    "zh-CN": {
        "base": "基坐标系", "gantry": "龙门 {axis}", "stale": "（已过期）",
        "uncal": "尚未求解：\n点云按相机竖直向下绘制",
        "solved": "已求解：所有工位点云均在基坐标系中\n（应当重合）",
        "verification": "验证：误差向量放大 ×{scale} 绘制\n"
                        "绿色 ≤ {half} mm，红色 ≥ {tol} mm（容差）",
    },
}


def caption_columns(text: str) -> int:
    """The widest line of a label in columns (a wide, i.e. CJK, character counts two)."""
    import unicodedata

    return max(sum(2 if unicodedata.east_asian_width(ch) in "WF" else 1 for ch in line)
               for line in text.split("\n"))


def _colour(i: int) -> tuple[int, int, int]:
    return STATION_COLOURS[i % len(STATION_COLOURS)]


def _get(obj: Any, key: str, default=None):
    """Field of a dataclass record or a dict (the store's records or their JSON)."""
    if isinstance(obj, dict):
        return obj.get(key, default)
    return getattr(obj, key, default)


def decimate_indices(cloud: np.ndarray, max_points: int = MAX_CLOUD_POINTS) -> np.ndarray:
    """Flat pixel indices of the valid (finite) points of an organized cloud, thinned on a
    regular stride (the same indices pick the matching image pixels)."""
    pts = np.asarray(cloud, dtype=np.float32).reshape(-1, 3)
    idx = np.flatnonzero(np.isfinite(pts).all(axis=1))
    if len(idx) > max_points:
        idx = idx[::int(np.ceil(len(idx) / max_points))]
    return idx


def decimate_cloud(cloud: np.ndarray, max_points: int = MAX_CLOUD_POINTS) -> np.ndarray:
    """Valid (finite) points of an organized cloud, thinned on a regular pixel stride."""
    pts = np.asarray(cloud, dtype=np.float32).reshape(-1, 3)
    return pts[decimate_indices(cloud, max_points)]


def cloud_colours(image: np.ndarray | None, idx: np.ndarray, colour, n_pixels: int) -> np.ndarray:
    """Per-point colours: the station colour shaded by the camera image's intensity.

    The board is white paper: drawn with the image's own grey it would be white points on the
    viewer's white background — the board vanishes and reads as a white hole. So intensity only
    shades the station colour (white paper → the full station colour, black circles and the
    darker table → darker), never towards white. Without a matching image: the flat colour.
    """
    base = np.asarray(colour, dtype=np.float32)
    if image is None:
        return np.broadcast_to(base.astype(np.uint8), (len(idx), 3)).copy()
    img = np.asarray(image, dtype=np.float32)
    grey = img.mean(axis=2) if img.ndim == 3 else img
    if grey.size != n_pixels:
        return np.broadcast_to(base.astype(np.uint8), (len(idx), 3)).copy()
    g = grey.reshape(-1)[idx]
    lo, hi = np.percentile(g, (2, 98)) if len(g) else (0.0, 1.0)
    f = np.clip((g - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    return np.clip(base[None, :] * (0.3 + 0.7 * f[:, None]), 0, 255).astype(np.uint8)


def error_colour(norm_mm: float, tolerance_mm: float) -> tuple[int, int, int]:
    """Green at 0, yellow at half the tolerance, red at and beyond the tolerance."""
    f = float(np.clip(norm_mm / max(tolerance_mm, 1e-9), 0.0, 1.0))
    if f < 0.5:
        return (int(510 * f), 200, 40)
    return (255, int(200 * (2 - 2 * f)), 40)


def vector_scale(max_error_mm: float, target_mm: float = 20.0) -> float:
    """A round display scale (1, 2, 5 × 10^k) making the largest error vector ≈ target."""
    if not np.isfinite(max_error_mm) or max_error_mm <= 0:
        return 1.0
    raw = target_mm / max_error_mm
    k = np.floor(np.log10(raw))
    for m in (5, 2, 1):
        if m * 10**k <= raw:
            return float(m * 10**k)
    return float(10**k)


class Viewer:
    """Owns one viser server on 127.0.0.1 and keeps it showing the focused session."""

    def __init__(self, store, broker=None, *, host: str = "127.0.0.1", port: int = 0) -> None:
        self.store = store
        self.broker = broker
        self.host, self._want_port = host, int(port)
        self.server = None
        self._focus: str | None = None
        self._lang = self._base_lang = "en"
        self._dirty = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._drawn: dict[str, Any] = {}  # node name → content key (skip resending clouds)
        self._lock = threading.Lock()
        self._draw_lock = threading.Lock()  # one drawer at a time (worker thread, tests)

    # lifecycle ---------------------------------------------------------------------------
    def start(self) -> Viewer:
        # viser prints a box with its internal port even when not verbose: the console must
        # show only the one URL to open (the wizard relays the view at /viser/)
        import contextlib
        import io

        import viser

        with contextlib.redirect_stdout(io.StringIO()):
            self.server = viser.ViserServer(host=self.host, port=self._want_port, verbose=False)
        self.server.gui.configure_theme(show_share_button=False, control_width="small")
        self.server.gui.main_panel.minimize()  # the wizard is the control panel
        self.server.scene.set_up_direction("+z")
        self._draw_static()
        if self.broker is not None:
            self.broker.add_listener(self.on_event)
        self._thread = threading.Thread(target=self._run, name="gantrycal-viewer", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._dirty.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self.server is not None:
            self.server.stop()
            self.server = None

    @property
    def port(self) -> int | None:
        return None if self.server is None else int(self.server.get_port())

    @property
    def focus_session(self) -> str | None:
        return self._focus

    # following the session ---------------------------------------------------------------
    def focus(self, session_id: str | None) -> None:
        """Show ``session_id`` (the wizard calls this when it opens a session)."""
        with self._lock:
            self._focus = session_id
        self._dirty.set()

    def set_language(self, lang: str) -> None:
        """Draw the scene's labels in ``lang`` (``en`` | ``zh-CN``; anything else: English)."""
        lang = lang if lang in LABELS else "en"
        if lang != self._lang:
            self._lang = lang
            self._dirty.set()

    def _txt(self, key: str, **params) -> str:
        return LABELS.get(self._lang, LABELS["en"])[key].format(**params)

    def on_event(self, event: dict) -> None:
        """Broker listener: runs in the writer's thread, so it only flags a redraw."""
        sid = event.get("session_id")
        if sid is None:
            return
        if (event.get("type") == "session" and event.get("what") == "deleted"
                and sid == self._focus):  # the broker's shape: session_data/bundles publish it
            self.focus(None)
            return
        with self._lock:
            if self._focus is None:
                self._focus = sid
            relevant = sid == self._focus
        if relevant:
            self._dirty.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._dirty.wait()
            if self._stop.is_set():
                return
            self._dirty.clear()
            try:
                self.redraw()
            except Exception:  # drawing must never take the server down
                log.exception("viewer redraw failed")

    # drawing -----------------------------------------------------------------------------
    def _draw_static(self) -> None:
        sc = self.server.scene
        sc.add_frame("/base", axes_length=100 * MM, axes_radius=2 * MM)
        sc.add_label("/base/label", self._txt("base"), position=(0, 0, 10 * MM))
        self._base_lang = self._lang

    def redraw(self) -> None:
        with self._draw_lock:
            self._redraw()

    def _redraw(self) -> None:
        if self.server is None:
            return
        with self._lock:
            sid = self._focus
        rec = self.store.load_session(sid) if sid else None
        if self._base_lang != self._lang:
            self.server.scene.add_label("/base/label", self._txt("base"), position=(0, 0, 10 * MM))
            self._base_lang = self._lang
        names: set[str] = set()
        if rec is not None:
            self._draw_session(rec, names)
        for name in list(self._drawn):
            if name not in names:
                self.server.scene.remove_by_name(name)
                del self._drawn[name]

    def _put(self, names: set[str], name: str, key, make) -> None:
        """Add/replace node ``name`` unless it already shows content ``key``."""
        names.add(name)
        if key is not None and self._drawn.get(name) == key:
            return
        make(name)
        self._drawn[name] = key

    def _draw_session(self, rec, names: set[str]) -> None:
        sc = self.server.scene
        result = _get(rec, "result") or None
        result_fresh = result is not None and not _get(rec, "result_stale", False)
        cam2tool = np.asarray(result["cam2tool"], float) if result_fresh else None
        touches = _get(rec, "touches", {}) or {}
        stations = _get(rec, "stations", {}) or {}
        v_touches = _get(rec, "verification_touches", {}) or {}
        v_stations = _get(rec, "verification_stations", {}) or {}

        # gantry axes through the first station's TCP (where the method starts)
        first = next(iter(stations.values()), None)
        note_pos = np.zeros(3)
        if first is not None:
            p0 = np.asarray(_get(first, "tcp"), float)
            segs, cols = [], []
            for axis, col in zip(np.eye(3), ((200, 40, 40), (40, 160, 40), (40, 40, 200)),
                                 strict=True):
                segs.append([(p0 - 150 * axis) * MM, (p0 + 150 * axis) * MM])
                cols.append([col, col])
            key = ("gantry", tuple(p0))
            self._put(names, "/gantry/axes", key, lambda n: sc.add_line_segments(
                n, np.array(segs, np.float32), np.array(cols, np.uint8), thickness=1.5,
                thickness_units="screen"))
            for i, txt in enumerate(self._txt("gantry", axis=a) for a in "XYZ"):
                pos = (p0 + 155 * np.eye(3)[i]) * MM
                self._put(names, f"/gantry/label_{'xyz'[i]}", (txt, tuple(pos)),
                          lambda n, t=txt, p=pos: sc.add_label(n, t, position=p))
            # look at the touched board (where the clouds must overlap), else below P0
            looked = [np.asarray(_get(t, "base"), float) for t in touches.values()]
            target = np.mean(looked, axis=0) if looked else p0 - [0, 0, 300]
            self.server.initial_camera.look_at = tuple(target * MM)
            self.server.initial_camera.position = tuple((target + [170, -260, 300]) * MM)
            # the note sits just above the board, where the operator looks (in view)
            # (left of the board: a label runs to the right of its anchor)
            note_pos = (target + [-110, 0, 100]) * MM

        # touched points (base frame)
        for phase, recs, colour, suffix in (("cal", touches, TOUCH_COLOUR, ""),
                                            ("ver", v_touches, VERIFY_TOUCH_COLOUR, "′")):
            for corner, t in recs.items():
                if _get(t, "stale", False):
                    continue
                p = np.asarray(_get(t, "base"), float) * MM
                self._put(names, f"/touches/{phase}/{corner}", ("t", tuple(p)),
                          lambda n, p=p, c=colour: sc.add_icosphere(
                              n, radius=2.0 * MM, color=c, position=p, subdivisions=2))
                text = f"{corner}{suffix}"
                self._put(names, f"/touches/{phase}/{corner}/label", ("l", text),
                          lambda n, t=text: sc.add_label(n, t, position=(0, 0, 4 * MM)))

        # stations: tool frame at the TCP, camera frame (after solve), cloud, detected centres
        index = 0
        for phase, recs in (("cal", stations), ("ver", v_stations)):
            for name, st in recs.items():
                self._draw_station(names, phase, name, st, cam2tool, index, result)
                index += 1

        if cam2tool is None and (stations or v_stations):
            note = self._txt("uncal")
            self._put(names, "/note", ("note-uncal", note, tuple(note_pos)),
                      lambda n: sc.add_label(n, note, position=note_pos))
        elif cam2tool is not None:
            note = self._txt("solved")
            self._put(names, "/note", ("note-solved", note, tuple(note_pos)),
                      lambda n: sc.add_label(n, note, position=note_pos))

        verification = _get(rec, "verification")
        if verification and not _get(rec, "verification_stale", False):
            self._draw_verification(names, verification, v_touches,
                                    note_pos / MM + [0, 0, 25] if first is not None else None)

    def _draw_station(self, names, phase, name, st, cam2tool, index, result) -> None:
        sc = self.server.scene
        tcp = np.asarray(_get(st, "tcp"), float)
        stale = bool(_get(st, "stale", False))
        base = f"/stations/{phase}_{name}"
        self._put(names, base, ("tool", tuple(tcp)), lambda n: sc.add_frame(
            n, position=tcp * MM, axes_length=25 * MM, axes_radius=1.0 * MM))
        label = f"{name}{self._txt('stale') if stale else ''}"
        self._put(names, f"{base}/label", ("label", label), lambda n: sc.add_label(
            n, label, position=(0, 0, 8 * MM)))
        if cam2tool is not None:
            wxyz = (result.get("quaternion_wxyz") if isinstance(result, dict) else None)
            if wxyz is None:
                import viser.transforms as vtf

                wxyz = vtf.SO3.from_matrix(cam2tool[:3, :3]).wxyz
            cam_pose = (tuple(np.round(wxyz, 12)), tuple(cam2tool[:3, 3]))
            self._put(names, f"{base}/camera", ("cam", cam_pose), lambda n: sc.add_frame(
                n, wxyz=np.asarray(wxyz, float), position=cam2tool[:3, 3] * MM,
                axes_length=20 * MM, axes_radius=0.8 * MM))
        else:
            # camera frame unknown before the solve: drawn looking straight down from the TCP
            # (a display assumption, labelled as such), so each capture is visible at once
            self._put(names, f"{base}/camera", ("cam", None), lambda n: sc.add_frame(
                n, show_axes=False, wxyz=(0.0, 1.0, 0.0, 0.0)))
        blob = _get(st, "cloud_blob")
        if blob:
            colour = (150, 150, 150) if stale else _colour(index)
            image_blob = _get(st, "image_blob")
            self._put(names, f"{base}/camera/cloud", ("cloud", blob, image_blob, colour),
                      lambda n: self._add_cloud(n, blob, colour, image_blob))
        centres = _station_centres(st)
        if centres is not None and len(centres):
            key = ("centres", centres.tobytes())
            self._put(names, f"{base}/camera/centres", key, lambda n: sc.add_point_cloud(
                n, (centres * MM).astype(np.float32), CENTRE_COLOUR, point_size=2.5 * MM,
                point_shape="circle", precision="float32"))

    def _add_cloud(self, name: str, blob: str, colour, image_blob: str | None = None) -> None:
        cloud = self._load_cloud(blob)
        idx = decimate_indices(cloud)
        pts = np.asarray(cloud, dtype=np.float32).reshape(-1, 3)[idx] * MM
        image = None
        if image_blob:
            try:
                image = np.load(io.BytesIO(self.store.read_blob(image_blob)), allow_pickle=False)
            except Exception:  # colouring is cosmetic: fall back to the flat station colour
                log.warning("viewer: image %s unreadable, cloud drawn flat", image_blob)
        n_pixels = int(np.prod(np.shape(cloud)[:-1]))
        colours = cloud_colours(image, idx, colour, n_pixels)
        self.server.scene.add_point_cloud(
            name, pts.astype(np.float32), colours, point_size=1.2 * MM, point_shape="square",
            precision="float32", point_shading="flat")

    def _load_cloud(self, blob: str) -> np.ndarray:
        data = self.store.read_blob(blob)
        try:
            return np.load(io.BytesIO(data), allow_pickle=False)
        except ValueError:
            from calib_core.formats import load_cloud

            return load_cloud(data, name=blob).xyz

    def _draw_verification(self, names, verification: dict, v_touches,
                           note_mm: np.ndarray | None = None) -> None:
        sc = self.server.scene
        points = verification.get("points") or []
        tol = float(verification.get("tolerance_mm") or DEFAULT_TOLERANCE_MM)
        if not points:
            return
        norms = np.array([float(p.get("norm_mm", 0.0)) for p in points])
        scale = vector_scale(float(norms.max()))
        # label the worst few, one per corner (labels of one corner would overlap)
        worst, corners_labelled = set(), set()
        for i in np.argsort(-norms).tolist():
            corner = points[i].get("corner")
            if corner in corners_labelled:
                continue
            worst.add(i)
            corners_labelled.add(corner)
            if len(worst) == WORST_LABELLED:
                break
        for i, p in enumerate(points):
            corner = p.get("corner") or p.get("label")
            t = v_touches.get(corner) if isinstance(v_touches, dict) else None
            if t is None:
                continue
            touch = np.asarray(_get(t, "base"), float)
            e = np.asarray(p.get("error_mm", [0, 0, 0]), float)
            # eq. 21: e = touched − camera's estimate, so the camera saw the circle at touch − e
            seen = touch - e
            colour = error_colour(float(norms[i]), tol)
            n = f"/verification/p{i}"
            key = ("vp", tuple(seen), colour)
            self._put(names, n, key, lambda nm, s=seen, c=colour: sc.add_icosphere(
                nm, radius=2.5 * MM, color=c, position=s * MM, subdivisions=2))
            seg = np.array([[seen * MM, (seen + scale * e) * MM]], np.float32)
            self._put(names, f"{n}_vec", ("vv", seg.tobytes(), colour), lambda nm, s=seg, c=colour:
                      sc.add_line_segments(nm, s, np.array([[c, c]], np.uint8), thickness=3,
                                           thickness_units="screen"))
            if i in worst:
                txt = f"{p.get('station', '')} {corner}: {norms[i]:.3f} mm"
                self._put(names, f"{n}_label", ("vl", txt), lambda nm, tx=txt, s=seen:
                          sc.add_label(nm, tx, position=(s + [0, 0, 15]) * MM))
        first = next(iter(v_touches.values()), None) if isinstance(v_touches, dict) else None
        pos = (np.asarray(_get(first, "base"), float) + [0, 0, 40]) if first is not None else (
            np.zeros(3))
        if note_mm is not None:  # stacked above the solved note, clear of the clouds
            pos = np.asarray(note_mm, float)
        txt = self._txt("verification", scale=f"{scale:g}", half=f"{tol / 2:g}", tol=f"{tol:g}")
        # anchored at its bottom: its lines grow upwards, clear of the solved note below it
        self._put(names, "/verification/scale", ("vs", txt, tuple(pos)), lambda nm: sc.add_label(
            nm, txt, position=pos * MM, anchor="bottom-left"))


def _station_centres(st) -> np.ndarray | None:
    """Detected centres (camera mm) from the station's detection summary, NaN rows dropped."""
    summary = _get(st, "summary") or {}
    c = summary.get("centres_cam") if isinstance(summary, dict) else None
    if not c:
        return None
    arr = np.array([[np.nan if v is None else v for v in p] for p in c], dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        return None
    return arr[np.isfinite(arr).all(axis=1)]


def create_viewer(app, settings) -> Viewer:
    """The app's hook (called in its lifespan): start the viewer and put its relay on the app.

    The viewer reads the store (``app.state.store``) and follows ``app.state.events``. The
    relay routes (``/viser/``, the ``/viser`` websocket, ``PUT /viser/focus``) are put in front
    of the app's routes so the static wizard mounted at ``/`` does not shadow them, unless the
    app already includes them (see frontend/INTEGRATION.md).
    """
    from .viser_relay import install

    port = int(getattr(settings, "viewer_port", 0) or 0)
    viewer = Viewer(app.state.store, app.state.events, host="127.0.0.1", port=port).start()
    app.state.viewer = viewer  # the relay reads the port from here
    install(app, lambda: viewer.port, viewer.focus)
    return viewer
