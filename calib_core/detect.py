"""Find an asymmetric circle grid in an image → sub-pixel centres ordered by board point index.

Pixel frame: ``(u, v)`` = (column, row) in pixels, the centre of pixel ``img[v, u]`` at the integer
``(u, v)`` (OpenCV's convention). Centres are returned as ``(board.count, 2)`` float64 in the
order of :meth:`Board.points_mm`, i.e. index ``r·cols + c`` for circle (row r, col c).

Pipeline
--------
1. The input (8/16-bit, gray/BGR/BGRA) becomes a uint8 gray image for OpenCV and a float gray
   image (full bit depth) for the sub-pixel step.
2. ``cv2.findCirclesGrid`` finds *which* blobs form the grid. Strategies are tried in order
   (``strategy`` names the one that worked, ``"<dark|light>/<default|sized>-blob/<flags>"``):
   the board's polarity then the opposite one with OpenCV's default blob detector, then a
   SimpleBlobDetector with area and threshold limits from ``expected_diameter_px`` or from the
   image's blob-size histogram, then the same with ``CALIB_CB_CLUSTERING``.
3. The labelling (which blob is which (row, col)) is checked, not trusted: OpenCV's order is
   mirrored with respect to our board frame on every image, and for boards with an even number
   of rows it is often plainly wrong (homography residuals of 28–75 px on synthetic images while
   ``findCirclesGrid`` reports success). OpenCV's order composed with each symmetry of the
   board's point set is fitted with a homography; when none fits, the points are labelled on
   their own lattice (grown from the centre blob with homography refits) and every labelling
   that maps that lattice onto the board model is a candidate.
4. Handedness: the board frame of :mod:`calib_core.board` has z *out of the printed face*. A
   camera can only see the printed face, so the board→image homography must have a negative
   Jacobian determinant in (u, v) (A→B then A→C turn counter-clockwise on screen). Candidates of
   the other sign are mirror images and are rejected: a mirrored ordering is a bug.
5. Each centre is refined by a coverage-weighted centroid on the float gray image (full bit
   depth, never the thresholded one), in a window shaped like the circle's image (the circle
   mapped through the fitted homography, dilated by 2.5 px) so that board edges, clutter and
   neighbours stay out. The patch is first flat-fielded: divided by the local illumination (a
   quadric in log brightness fitted to the ring of pixels around the circle and the circle's
   inner part together; illumination multiplies paper and print alike), so that
   an illumination gradient or vignetting leaves every pixel's weight equal to its coverage (one
   background level per window gave the darker side weight and clipped the brighter one: centres
   moved outward by ~70 ppm of their distance from the image centre under 25 % vignetting). A
   noise-adaptive ramp keeps background noise from getting weight. The centroid is then
   corrected for the centroid bias (the area centroid of a circle's image is not the image of
   its centre: perspective makes the far side smaller, a barrel lens shrinks the outer side),
   by quadrature of the board→image map: the fitted homography plus a polynomial of what it
   misses (lens distortion), no camera model needed. Returned: the image of each circle's
   centre. Measured (benchmarks/detector_bias.py, docs/benchmarks.md): on clean renders with
   25 % vignetting + 5 % gradient, blur 0.7 px, tilt 35°: 0.0025 px mean error (uint8
   quantisation), +0.4 ppm radial, apparent sensor scale +1 ppm; OpenCV's blob centres: 0.07 px
   at 35° tilt. Light *added* to print and paper alike (a specular highlight) is not a
   multiplication: it pulls a circle's print/background ratio towards 1, so circles whose ratio
   is off the grid's are refitted with an additive model (background a quadric, contrast a
   plane, in grey levels), and clipped (saturated) pixels are left out of the fit. On the
   ``real`` rig's captures this brings the circles under the spot from 0.10–0.16 px to
   < 0.03 px (tests/core/test_detect_bias.py).

Orientation ambiguity (read this before using point 0 as corner A)
------------------------------------------------------------------
The grid's point set ``((2c + r mod 2)·s, r·s)`` has these symmetries:

* ``rows`` odd (4×11, 7×11, 7×13): only the mirror ``r → rows−1−r``. With the handedness rule
  above the labelling is therefore **unique**: point 0 is the physical circle A at any in-plane
  rotation (0/90/180/270° and anything between), provided the printed labels follow board.py's
  frame (seen from the front, A→B then A→C turn counter-clockwise). There is no 180° ambiguity
  for these boards.
* ``rows`` even (4×10, 5×8): the 180° rotation about the board centre maps the pattern onto
  itself, so 0° and 180° are indistinguishable in the image. The rule is deterministic and
  image-based: of the two labellings, point 0 is the one nearer the image's top-left corner
  (smallest ``u + v``). The solver must resolve it with the touches (which name the physical
  corner); :func:`rotated_180_order` gives the index permutation of the other labelling.

Raises :class:`InvalidInputError` for malformed input only; "no grid in this image" is a
:class:`Detection` with ``found=False``, a ``reason`` and a ``hint``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import cv2
import numpy as np

from .board import Board
from .errors import InvalidInputError
from .messages import english, sentence
from .session import check_image

__all__ = ["Detection", "detect_grid", "rotated_180_order", "to_gray"]

# Sign of det(d(u,v)/d(x,y)) for a physically possible view of the printed face: board z (out of
# the face) points towards the camera, i.e. along -z_cam, so board y maps to image "up" when x
# maps to "right" (image v grows downwards). OpenCV's own order always has the opposite sign.
_PROPER_DET_SIGN = -1.0
# A labelling is accepted when its board→image homography fits to this fraction of the
# neighbour distance; a wrong labelling misses by about a neighbour distance. Lens distortion
# of real photos stays far below it (0.03–0.6 px at 20–60 px neighbour distance).
_MAX_RMS_FRACTION = 0.15
_MIN_IMAGE_SIDE = 8
# Sub-pixel window: the circle's image dilated by this much, enough for anti-aliasing and the
# blur of a focused lens, small enough to keep board edges and noise out.
_EDGE_MARGIN_PX = 2.5
_RAMP_SIGMAS = 3.0
# ... and never narrower than this (contrast units): on the Xema eye-in-hand photos of the test
# data a ramp of 3σ alone (≈ 0.04) gives 0.028 px median PnP RMS, 0.1 gives 0.023 px; neutral
# on renders (a ramp symmetric about ½ keeps a symmetric edge profile's centroid)
_RAMP_FLOOR = 0.1
# A circle's print/background ratio this far (in log) from the grid's median, and beyond 5
# robust σ of the grid's spread, means light was *added* there (a specular highlight): on the
# renders 5–60 grey levels added to 200 (paper) / 40 (print) move the ratio by 0.05–0.5 in log.
_ADDED_LIGHT_LOG_RATIO = 0.04
# An image whose 2nd..98th percentile span is below this many noise σ holds no circles, only
# noise (pure Gaussian noise spans ~4.1 σ): thresholds inside that span find thousands of specks.
_MIN_CONTRAST_SIGMAS = 8.0
# findCirclesGrid's grid search grows faster than quadratically with the number of blobs
# (measured here, OpenCV 5.1: 400 blobs 0.11 s, 800 0.7 s, 1500 2.9 s, 12 000 > 60 s; with
# CLUSTERING 0.03, 0.14, 1.1 s). Above this many blobs per grid circle (and at least
# _MIN_BLOB_LIMIT) a strategy is skipped rather than left to spin.
_BLOBS_PER_CIRCLE_LIMIT = 10
_MIN_BLOB_LIMIT = 500


@dataclass
class Detection:
    """Result of :func:`detect_grid`.

    Attributes
    ----------
    found : bool
        True when all ``board.count`` circles were found and labelled.
    centres_px : ndarray or None
        ``(board.count, 2)`` float64, columns ``(u, v)`` in px (image frame), in board point index
        order ``r·cols + c``. None when not found.
    reason : str
        When not found: why, in one sentence (how many blobs seen, of what size).
    hint : str
        When not found: what to try (lighting, polarity, board size setting, distance).
    strategy : str
        Which retry found it, ``"<dark|light>/<default|sized>-blob/<default|clustering>"``.
    blob_count : int
        Blobs of the dominant size seen by the blob counter (best polarity) when not found; the
        number of grid circles when found.
    blob_diameter_px : tuple of float or None
        ``(min, median, max)`` diameter in px of those blobs.
    diameter_px : float or None
        Median diameter of the found circles in px (equivalent-area diameter).
    rms_px : float or None
        RMS residual in px of the refined centres against the board model mapped by a fitted
        homography (includes lens distortion: it is not a pure detection error).
    image_size : tuple of int
        ``(W, H)`` in px.
    reason_code, reason_params : str, dict
        ``reason`` as a sentence code and its params (calib_core.messages), for translation.
    hint_parts : list of dict
        ``hint`` as sentences ``{"code", "params"}``, in the order they are joined by "; ".
    """

    found: bool
    centres_px: np.ndarray | None
    reason: str = ""
    hint: str = ""
    strategy: str = ""
    blob_count: int = 0
    blob_diameter_px: tuple[float, float, float] | None = None
    diameter_px: float | None = None
    rms_px: float | None = None
    image_size: tuple[int, int] = (0, 0)
    reason_code: str = ""
    reason_params: dict[str, Any] = field(default_factory=dict)
    hint_parts: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict: arrays become lists of ``[u, v]``, numbers plain floats/ints."""
        return {
            "found": bool(self.found),
            "centres_px": None
            if self.centres_px is None
            else [[float(u), float(v)] for u, v in self.centres_px],
            "reason": self.reason,
            "hint": self.hint,
            "strategy": self.strategy,
            "blob_count": int(self.blob_count),
            "blob_diameter_px": None
            if self.blob_diameter_px is None
            else [float(x) for x in self.blob_diameter_px],
            "diameter_px": None if self.diameter_px is None else float(self.diameter_px),
            "rms_px": None if self.rms_px is None else float(self.rms_px),
            "image_size": [int(self.image_size[0]), int(self.image_size[1])],
            "reason_code": self.reason_code,
            "reason_params": self.reason_params,
            "hint_parts": self.hint_parts,
        }


# ----------------------------------------------------------------------------- input conversion


def to_gray(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convert a camera image to OpenCV-ready uint8 gray and a float gray of full bit depth.

    Parameters
    ----------
    image : ndarray
        ``(H, W)``, ``(H, W, 1)``, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA; uint8 or uint16.

    Returns
    -------
    gray_u8 : ndarray
        ``(H, W)`` uint8. 16-bit input is stretched from its 0.5th to its 99.5th percentile to
        0..255, because 16-bit camera images often carry 10- or 12-bit data (``>> 8`` would
        leave them nearly black).
    gray_f : ndarray
        ``(H, W)`` float32 gray in the input's own units (no stretch, no quantisation).

    Raises
    ------
    InvalidInputError
        Wrong number of dimensions or channels, float/bool dtype, or an empty/tiny image.
    """
    if isinstance(image, np.ndarray) and image.size == 0:
        raise InvalidInputError(
            message_code="err_image_empty", params={"shape": str(image.shape)},
            hint_code="hint_image_array",
            actual_shape=list(image.shape),
        )
    im = check_image(image)
    h, w = im.shape[:2]
    if h < _MIN_IMAGE_SIDE or w < _MIN_IMAGE_SIDE:
        raise InvalidInputError(
            message_code="err_image_too_small", params={"w": str(w), "h": str(h)},
            hint_code="hint_image_min_size", hint_params={"min": str(_MIN_IMAGE_SIDE)},
            actual_shape=list(im.shape),
        )
    im = np.ascontiguousarray(im)
    if im.ndim == 3:
        code = cv2.COLOR_BGR2GRAY if im.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        im = cv2.cvtColor(im, code)  # keeps uint16 as uint16
    gray_f = im.astype(np.float32)
    if im.dtype == np.uint8:
        return im, gray_f
    # histogram percentiles: exact for integers and O(pixels), unlike a sort
    hist = np.bincount(im.ravel(), minlength=65536)
    cdf = np.cumsum(hist)
    lo = float(np.searchsorted(cdf, 0.005 * cdf[-1]))
    hi = float(np.searchsorted(cdf, 0.995 * cdf[-1]))
    if hi <= lo:
        hi = lo + 1.0
    gray_u8 = np.clip((gray_f - lo) * (255.0 / (hi - lo)) + 0.5, 0, 255).astype(np.uint8)
    return gray_u8, gray_f


# ----------------------------------------------------------------------------- blob detectors


def _sized_params(
    gray_u8: np.ndarray, diameter_px: float | None, *, permissive: bool = False
) -> cv2.SimpleBlobDetector_Params:
    """SimpleBlobDetector parameters with thresholds spanning this image's intensity range.

    OpenCV's default thresholds (50..220) miss low-contrast or dark images; spanning the
    2nd..98th percentile keeps the detector useful for any exposure.
    """
    p = cv2.SimpleBlobDetector_Params()
    lo, hi = np.percentile(gray_u8[::4, ::4], [2.0, 98.0])
    lo, hi = float(lo), float(hi)
    if hi - lo < 8.0:  # flat image: nothing to find, but keep the parameters valid
        lo, hi = max(0.0, lo - 4.0), min(255.0, hi + 4.0)
    p.minThreshold = lo + 0.05 * (hi - lo)
    p.maxThreshold = hi - 0.05 * (hi - lo)
    p.thresholdStep = max(1.0, (p.maxThreshold - p.minThreshold) / 16.0)
    p.filterByColor = True
    p.blobColor = 0
    p.filterByInertia = True
    p.minInertiaRatio = 0.05 if permissive else 0.1
    p.filterByConvexity = True
    p.minConvexity = 0.8 if permissive else 0.9
    p.filterByCircularity = False
    p.filterByArea = True
    h, w = gray_u8.shape
    if diameter_px is None:
        p.minArea = 7.0  # ~3 px diameter: smaller blobs cannot be located to sub-pixel anyway
        p.maxArea = float(max(50.0, 0.05 * h * w))
        p.minDistBetweenBlobs = 3.0
    else:
        # perspective changes sizes across the board: allow half to twice the diameter
        area = np.pi / 4.0 * diameter_px**2
        p.minArea = float(max(4.0, area / 4.0))
        p.maxArea = float(area * 4.0)
        p.minDistBetweenBlobs = float(max(2.0, 0.5 * diameter_px))
    return p


def _noise_sigma(gray_u8: np.ndarray) -> float:
    """Robust pixel noise σ in grey levels, from the MAD of horizontal neighbour differences.

    Edges are a small fraction of the pixels, so the median ignores them; differencing removes
    smooth shading. Quantised to about 0.7 grey levels (integer differences); 0 on clean renders.
    """
    d = np.diff(gray_u8[::2].astype(np.int16), axis=1).ravel()
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def _has_contrast(gray_u8: np.ndarray) -> bool:
    """False when the image's intensity spread is no more than its noise (nothing to find)."""
    lo, hi = np.percentile(gray_u8[::4, ::4], [2.0, 98.0])
    return float(hi - lo) >= max(8.0, _MIN_CONTRAST_SIGMAS * _noise_sigma(gray_u8))


def _blob_sizes(gray_u8: np.ndarray) -> np.ndarray:
    """Diameters (px) of the dark blobs a permissive SimpleBlobDetector sees, sorted.

    Empty for an image without contrast above its noise (board out of view, lens cap): its
    thresholds would sit inside the noise band and count thousands of specks as blobs.
    """
    if not _has_contrast(gray_u8):
        return np.empty(0)
    det = cv2.SimpleBlobDetector_create(_sized_params(gray_u8, None, permissive=True))
    return np.sort(np.array([kp.size for kp in det.detect(gray_u8)], dtype=float))


def _dominant_group(sizes: np.ndarray, ratio: float = 1.8) -> np.ndarray:
    """The largest group of blobs whose diameters lie within a factor ``ratio`` of each other.

    Grid circles have similar sizes (perspective changes them by well under 2×), while clutter
    (text, screws, noise) spreads over all sizes; the densest size window is the grid's.
    """
    if sizes.size == 0:
        return sizes
    hi_idx = np.searchsorted(sizes, sizes * ratio, side="right")
    counts = hi_idx - np.arange(sizes.size)
    # ties: prefer the larger blobs (noise specks are small)
    best = int(np.flatnonzero(counts == counts.max())[-1])
    return sizes[best : hi_idx[best]]


# ----------------------------------------------------------------------------- labelling


def _board_lattice(board: Board) -> np.ndarray:
    """Board circles as integer lattice coordinates ``(2c + r mod 2, r)``, (count, 2) int."""
    r, c = np.divmod(np.arange(board.count), board.cols)
    return np.stack([2 * c + r % 2, r], axis=1)


def _lattice_key(xy: np.ndarray) -> np.ndarray:
    return xy[:, 0].astype(np.int64) * 100003 + xy[:, 1].astype(np.int64)


def rotated_180_order(board: Board) -> np.ndarray | None:
    """Index permutation of the other valid labelling of a 180°-symmetric board.

    Parameters
    ----------
    board : Board

    Returns
    -------
    ndarray or None
        ``(board.count,)`` int: ``centres_px[perm]`` is the labelling rotated by 180° (point 0
        becomes the circle that was labelled last). None when ``board.rows`` is odd: those
        boards have no such symmetry and :func:`detect_grid`'s labelling is unique.
    """
    if board.rows % 2:
        return None
    lat = _board_lattice(board)
    rot = lat.max(axis=0) - lat
    order = np.argsort(_lattice_key(lat))
    pos = np.searchsorted(_lattice_key(lat)[order], _lattice_key(rot))
    return order[pos]


def _homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """Least-squares homography src→dst ((N, 2) each) or None when degenerate."""
    hm, _ = cv2.findHomography(src.astype(np.float64), dst.astype(np.float64), 0)
    if hm is None or not np.all(np.isfinite(hm)):
        return None
    return hm


def _apply_h(hm: np.ndarray, pts: np.ndarray) -> np.ndarray:
    q = np.column_stack([pts, np.ones(len(pts))]) @ hm.T
    return q[:, :2] / q[:, 2:3]


def _jacobian(hm: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """d(u,v)/d(x,y) of the homography at each point, (N, 2, 2)."""
    q = np.column_stack([pts, np.ones(len(pts))]) @ hm.T
    w = q[:, 2]
    uv = q[:, :2] / w[:, None]
    # d(q_i/w)/dx_j = (H[i, j] - uv_i · H[2, j]) / w
    return (hm[None, :2, :2] - uv[:, :, None] * hm[None, 2:3, :2]) / w[:, None, None]


def _rms(hm: np.ndarray, src: np.ndarray, dst: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((_apply_h(hm, src) - dst) ** 2, axis=1))))


def _nearest_distances(pts: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices and distances of the k nearest other points, (N, k) each, chunked for memory."""
    n = len(pts)
    k = min(k, n - 1)
    idx = np.empty((n, k), dtype=np.int64)
    dist = np.empty((n, k))
    for s in range(0, n, 512):
        d2 = np.sum((pts[s : s + 512, None, :] - pts[None, :, :]) ** 2, axis=2)
        d2[np.arange(d2.shape[0]), np.arange(s, s + d2.shape[0])] = np.inf
        part = np.argpartition(d2, k - 1, axis=1)[:, :k] if k < n else np.argsort(d2, axis=1)
        dd = np.take_along_axis(d2, part, axis=1)
        o = np.argsort(dd, axis=1)
        idx[s : s + 512] = np.take_along_axis(part, o, axis=1)
        dist[s : s + 512] = np.sqrt(np.take_along_axis(dd, o, axis=1))
    return idx, dist


def _lattice_coords(pts: np.ndarray) -> np.ndarray | None:
    """Integer lattice coordinates of detected grid points, independent of any given order.

    The asymmetric grid is a square lattice turned by 45°: each inner circle has its four
    nearest neighbours on the diagonals. Starting from a blob near the centre and its four
    diagonal neighbours (basis e1, e2), the labelled set grows one ring at a time, refitting a
    lattice→image homography after each ring so that perspective is followed.

    Returns ``(N, 2)`` int lattice coordinates ``(x, y)`` with ``x + y`` even (one unit = the
    board's ``spacing``), in an unknown one of the 8 lattice orientations, or None.
    """
    n = len(pts)
    if n < 5:
        return None
    nn_idx, nn_dist = _nearest_distances(pts, 4)
    order = np.argsort(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1))
    for seed in order[: min(n, 12)]:
        nb = nn_idx[seed]
        vec = pts[nb] - pts[seed]
        # the four nearest must form two opposite pairs: (a, a') with a + a' ≈ 0
        pair_of = {}
        for i in range(4):
            j = int(np.argmin(np.linalg.norm(vec + vec[i], axis=1)))
            if j != i and np.linalg.norm(vec[i] + vec[j]) < 0.3 * nn_dist[seed].mean():
                pair_of[i] = j
        if len(pair_of) != 4:
            continue
        i1 = 0
        i2 = next(i for i in range(1, 4) if i != pair_of[0])
        e1, e2 = vec[i1], vec[i2]
        if abs(e1[0] * e2[1] - e1[1] * e2[0]) < 0.3 * np.linalg.norm(e1) * np.linalg.norm(e2):
            continue  # nearly collinear: not a lattice basis
        coords = _grow_lattice(pts, seed, nb, vec, e1, e2, nn_dist[:, 0])
        if coords is not None:
            return coords
    return None


def _grow_lattice(pts, seed, nb, vec, e1, e2, nn_dist) -> np.ndarray | None:
    n = len(pts)
    ab = np.full((n, 2), np.iinfo(np.int64).min, dtype=np.int64)  # (a, b) along (e1, e2)
    basis = np.column_stack([e1, e2])
    ab[seed] = (0, 0)
    for j in range(4):
        a, b = np.linalg.solve(basis, vec[j])
        ab[nb[j]] = (round(a), round(b))
    labelled = ab[:, 0] != np.iinfo(np.int64).min
    tol = 0.3 * float(np.median(nn_dist))
    for _ in range(4 * int(np.sqrt(n)) + 8):
        src = ab[labelled].astype(float)
        hm = _homography(src, pts[labelled])
        if hm is None:
            return None
        # candidate lattice sites: the 4 diagonal neighbours of every labelled site
        cand = (ab[labelled][:, None, :] + np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])).reshape(
            -1, 2
        )
        cand = np.unique(cand, axis=0)
        known = set(map(tuple, ab[labelled]))
        cand = np.array([c for c in map(tuple, cand) if c not in known], dtype=np.int64)
        if cand.size == 0:
            break
        pred = _apply_h(hm, cand.astype(float))
        d2 = np.sum((pred[:, None, :] - pts[None, :, :]) ** 2, axis=2)
        best = np.argmin(d2, axis=1)
        ok = np.sqrt(d2[np.arange(len(cand)), best]) < tol
        added = False
        for c, p in zip(cand[ok], best[ok], strict=True):
            if labelled[p]:
                if tuple(ab[p]) != tuple(c):
                    return None  # one blob claimed by two lattice sites: not a lattice
                continue
            ab[p] = c
            labelled[p] = True
            added = True
        if not added:
            break
    if not labelled.all():
        return None
    # (a, b) on the diagonal basis → (x, y) on the board lattice (x + y even)
    return np.stack([ab[:, 0] + ab[:, 1], ab[:, 0] - ab[:, 1]], axis=1)


_D4 = [np.array(m) for m in ([[1, 0], [0, 1]], [[0, -1], [1, 0]], [[-1, 0], [0, -1]],
                              [[0, 1], [-1, 0]], [[1, 0], [0, -1]], [[-1, 0], [0, 1]],
                              [[0, 1], [1, 0]], [[0, -1], [-1, 0]])]  # fmt: skip


def _labellings(board: Board, xy: np.ndarray) -> list[np.ndarray]:
    """All board labellings of lattice points: lists of ``perm`` with ``pts[perm]`` in index order.

    A labelling is a lattice symmetry (one of the 8 turns/flips) plus a shift that maps the
    detected lattice coordinates exactly onto the board's ``(2c + r mod 2, r)`` set.
    """
    lat = _board_lattice(board)
    key_board = _lattice_key(lat)
    out = []
    for m in _D4:
        t = xy @ m.T
        t = t - t.min(axis=0)
        key = _lattice_key(t)
        order = np.argsort(key)
        pos = np.searchsorted(key[order], key_board)
        pos = np.clip(pos, 0, len(key) - 1)
        if np.array_equal(key[order][pos], key_board):
            out.append(order[pos])
    return out


@lru_cache(maxsize=64)
def _symmetries(cols: int, rows: int) -> tuple[np.ndarray, ...]:
    """Index permutations that map the board's point set onto itself (identity first)."""
    board = Board(cols=cols, rows=rows, spacing_mm=1.0, diameter_mm=0.5)
    return tuple(_labellings(board, _board_lattice(board)))


def _pick_labelling(board: Board, pts: np.ndarray, cands) -> tuple[np.ndarray | None, str]:
    """The proper-handed candidate labelling that fits the board model; (perm, why-not code
    ``detect_fail_*`` of the catalog, "" when found)."""
    model = board.points_mm()[:, :2]
    centre = model.mean(axis=0, keepdims=True)
    _, nn = _nearest_distances(pts, 1)
    max_rms = _MAX_RMS_FRACTION * float(np.median(nn))
    fitting, proper = 0, []
    for perm in cands:
        hm = _homography(model, pts[perm])
        if hm is None or _rms(hm, model, pts[perm]) > max_rms:
            continue
        fitting += 1
        if np.sign(np.linalg.det(_jacobian(hm, centre)[0])) == _PROPER_DET_SIGN:
            proper.append(perm)
    if not proper:
        return None, "detect_fail_mirrored" if fitting else "detect_fail_model"
    # 180°-symmetric boards (even rows): point 0 nearest the image's top-left corner
    return min(proper, key=lambda p: float(pts[p[0]].sum())), ""


def _order_points(board: Board, pts: np.ndarray) -> tuple[np.ndarray | None, str]:
    """Order detected grid points by board index with the handedness rule; (perm, why-not
    code ``detect_fail_*`` of the catalog).

    Fast path: OpenCV's order composed with each board symmetry (its mirror, for odd rows).
    When none fits (OpenCV's order on even-row boards is often wrong), the points are labelled
    from their own lattice.
    """
    perm, why = _pick_labelling(board, pts, _symmetries(board.cols, board.rows))
    if perm is not None or why == "detect_fail_mirrored":
        return perm, why
    xy = _lattice_coords(pts)
    if xy is None:
        return None, "detect_fail_not_lattice"
    cands = _labellings(board, xy)
    if not cands:
        return None, "detect_fail_lattice_shape"
    return _pick_labelling(board, pts, cands)


# ----------------------------------------------------------------------------- sub-pixel


def _masked_quantile(vals: np.ndarray, mask: np.ndarray, q: float) -> np.ndarray:
    """Per-row quantile of ``vals`` over ``mask`` ((N, M) each); NaN for empty rows."""
    v = np.where(mask, vals, np.inf)
    v.sort(axis=1)
    cnt = mask.sum(axis=1)
    k = np.clip(np.floor(q * (cnt - 1)).astype(int), 0, vals.shape[1] - 1)
    out = v[np.arange(len(v)), k]
    return np.where(cnt > 0, out, np.nan)


def _patches(gray: np.ndarray, centres: np.ndarray, half: int):
    """Square patches of side ``2·half + 1`` around each centre, flattened to (N, M).

    Returns pixel values (float32), their u and v coordinates (px, float32) and an "inside the
    image" mask, all (N, M).
    """
    h_img, w_img = gray.shape
    n = len(centres)
    off = np.arange(-half, half + 1)
    base = np.round(centres).astype(int)
    uu = (base[:, 0, None, None] + off[None, None, :]).repeat(len(off), axis=1).reshape(n, -1)
    vv = (base[:, 1, None, None] + off[None, :, None]).repeat(len(off), axis=2).reshape(n, -1)
    inside = (uu >= 0) & (uu < w_img) & (vv >= 0) & (vv < h_img)
    vals = gray[np.clip(vv, 0, h_img - 1), np.clip(uu, 0, w_img - 1)]
    return vals, uu.astype(np.float32), vv.astype(np.float32), inside


def _weighted_centroid(cover, uu, vv, win, ramp):
    """Centroid of coverage weights inside ``win``; returns centres (N, 2) px and weight sums.

    ``cover`` (N, M) is each pixel's darkness on the flat-fielded patch, 0 on the background
    and 1 on the circle (see :func:`_flat_field`). On an area-sampled image it is proportional
    to how much of the pixel the circle covers, so its centroid is the area centroid of the
    imaged circle; the clip to [0, 1] keeps texture inside the circle from pulling it. ``ramp``
    (per circle, 0..0.2) narrows the linear part to ``[ramp, 1 − ramp]`` so that background
    noise, which is one-sided after the clip and has the largest lever arm, gets no weight.
    """
    span = np.maximum(1.0 - 2.0 * ramp, 1e-6).astype(np.float32)
    wgt = np.clip((cover - ramp[:, None].astype(np.float32)) / span[:, None], 0, 1)
    wgt *= win
    s = wgt.sum(axis=1, dtype=np.float64)
    safe = np.where(s > 0, s, 1.0)
    u = np.sum(wgt * uu, axis=1, dtype=np.float64) / safe
    v = np.sum(wgt * vv, axis=1, dtype=np.float64) / safe
    return np.column_stack([u, v]), s


def _illumination_fit(vals, x, y, ring, inner):
    """Local illumination of each patch from its ring and its circle's inner part together.

    Model: ``I = L(x, y) · a`` on the ring and ``I = L(x, y) · a · f`` on the inner part, with
    ``log L`` a quadric and ``f`` the print/background ratio, fitted in ``log I`` with weights
    ``I²`` (a grey level is a smaller relative error on the brighter side), one robust pass
    dropping pixels beyond 3 MAD-σ. Using both sides of the edge pins the illumination under
    the edge itself, whichever side is darker. Returns the background level ``L·a`` (N, M),
    ``f`` (N,), the residual σ in grey levels (N,) and a success flag (N,).
    """
    ind = inner.astype(np.float32)
    A = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y, ind], axis=-1).astype(np.float32)
    v = np.maximum(vals.astype(np.float32), 0.5)
    logv = np.log(v)
    m = (ring | inner).astype(np.float32) * v * v
    m /= np.maximum(m.max(axis=1, keepdims=True), 1e-12)
    n_par = A.shape[-1]
    ok = np.zeros(len(v), dtype=bool)
    coef = np.zeros((len(v), n_par))
    sigma = np.zeros(len(v))
    for _ in range(2):
        Am = (A * m[..., None]).transpose(0, 2, 1)
        ata = np.matmul(Am, A).astype(np.float64)
        atb = np.matmul(Am, logv[..., None])[..., 0].astype(np.float64)
        ok = ((m > 0) & (ring > 0)).sum(axis=1) >= 18
        ok &= ((m > 0) & (inner > 0)).sum(axis=1) >= 3
        ok &= np.linalg.cond(ata) < 1e10
        coef = np.zeros((len(v), n_par))
        if ok.any():
            coef[ok] = np.linalg.solve(ata[ok], atb[ok][..., None])[..., 0]
        fit = np.exp(np.matmul(A, coef[..., None].astype(np.float32))[..., 0])
        res = np.abs(v - fit)
        used = m > 0
        sigma = 1.4826 * _masked_quantile(res, used, 0.5)
        sigma = np.where(np.isfinite(sigma), sigma, 0.0)
        m = m * (res <= 3.0 * sigma[:, None] + 1e-3 * fit)
    bg = np.exp(np.matmul(A[..., :6], coef[:, :6, None].astype(np.float32))[..., 0])
    return bg.astype(np.float64), np.exp(coef[:, 6]), sigma, ok


def _flat_field(vals, uu, vv, centres, ring, inner, half, light: bool,
                saturation: float = np.inf):
    """Darkness (N, M) of each pixel, 0 on the local background and 1 on the circle's print.

    Illumination (a projector's falloff, a gradient, vignetting) multiplies both the paper and
    the print, so each patch is divided by its local background level ``bg(u, v)``, the
    illumination fitted to the ring of pixels around the circle (which the circle's blur does
    not reach) and the circle's inner part together (:func:`_illumination_fit`). ``n = I / bg``
    is then 1 on the background and ``f`` (the print/background ratio) on the circle, at every
    position in the window, and the darkness is ``(1 − n) / (1 − f)``, for either polarity
    (``light``: circles brighter than the board).
    A single background level per window instead gives the darker side of the ring weight and
    clips the brighter side, moving centres towards the dark (outwards under vignetting).

    Circles lit by *added* light (:func:`_added_light`: a specular highlight, which adds to
    paper and print alike) take their darkness from :func:`_additive_fit` instead. Pixels at or
    above ``saturation`` are left out of both fits and count as print inside the circle's inner
    part, background elsewhere.

    Returns darkness (N, M) float32, the ramp's noise level in darkness units (N,), a
    validity flag per circle (N,) and the added-light flag (N,).
    """
    x = (uu - centres[:, 0:1]) / half
    y = (vv - centres[:, 1:2]) / half
    unsat = vals < saturation  # a clipped pixel says nothing of light or coverage
    ring, inner = ring & unsat, inner & unsat
    bg, f, sigma, bg_ok = _illumination_fit(vals, x, y, ring, inner)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = vals / np.where(bg > 0, bg, np.nan)
        dark = (1.0 - n) / (1.0 - f)[:, None]
        noise = sigma / np.abs(_masked_quantile(bg, ring, 0.5) * (1.0 - f))
    contrast_ok = (f > 1.0) if light else (f < 1.0)
    good = bg_ok & np.isfinite(f) & contrast_ok & (np.abs(1.0 - f) > 1e-3)
    lit = _added_light(f, good)
    if lit.any():  # a specular spot adds light to print and paper alike: a model of its own
        b, k, sig_a, ok_a = _additive_fit(vals[lit], x[lit], y[lit], ring[lit], inner[lit])
        with np.errstate(divide="ignore", invalid="ignore"):
            dark_a = (b - vals[lit]) / k
            noise_a = sig_a / np.abs(_masked_quantile(k, ring[lit], 0.5))
        ok_a &= ((k > 0) if not light else (k < 0)).all(axis=1)
        dark[lit] = np.where(ok_a[:, None], dark_a, 0.0)
        noise[lit] = noise_a
        good[lit] = ok_a
    # saturated pixels: full weight inside the circle (the print saturates last), none outside
    dark = np.where(unsat, dark, np.where(inner, 1.0, 0.0))
    dark = np.where(good[:, None] & np.isfinite(dark), dark, 0.0).astype(np.float32)
    return dark, np.where(np.isfinite(noise), noise, 0.0), good, lit


def _added_light(f: np.ndarray, good: np.ndarray) -> np.ndarray:
    """Circles whose print/background ratio ``f`` is off the grid's: light *added* there.

    Illumination multiplies paper and print alike, so ``f`` is the same for every circle of a
    grid (the print's reflectance over the paper's); light added to both (a specular
    highlight) pulls ``f`` towards 1. Flagged: ``|log f − median|`` above
    ``_ADDED_LIGHT_LOG_RATIO`` and 5 robust σ of the grid's spread (N,) bool.
    """
    out = np.zeros(len(f), dtype=bool)
    if good.sum() < 8:
        return out
    with np.errstate(divide="ignore", invalid="ignore"):
        lf = np.log(np.abs(f))
    d = np.abs(lf - np.median(lf[good]))
    spread = 1.4826 * np.median(d[good])
    return good & (d > max(_ADDED_LIGHT_LOG_RATIO, 5.0 * spread))


def _additive_fit(vals, x, y, ring, inner):
    """Background ``B`` and print contrast ``K`` of patches lit by added light, (N, M) each.

    Model (grey levels): ``I = B(x, y)`` on the ring, ``I = B(x, y) − K(x, y)`` on the inner
    part, ``B`` a quadric (illumination plus the added light, which may be peaked), ``K`` a
    plane (the contrast only carries the multiplicative illumination, which varies slowly).
    Linear least squares, one robust pass beyond 3 MAD-σ. Returns B, K, the residual σ (N,)
    and a success flag (N,).
    """
    one = np.ones_like(x)
    quad = [one, x, y, x * x, x * y, y * y]
    ind = inner.astype(np.float32)
    A = np.stack(quad + [-ind, -ind * x, -ind * y], axis=-1).astype(np.float64)
    v = vals.astype(np.float64)
    m = (ring | inner).astype(np.float64)
    coef = np.zeros((len(v), A.shape[-1]))
    ok = np.zeros(len(v), dtype=bool)
    sigma = np.zeros(len(v))
    for _ in range(2):
        Am = (A * m[..., None]).transpose(0, 2, 1)
        ata = np.matmul(Am, A)
        atb = np.matmul(Am, v[..., None])[..., 0]
        ok = (((m > 0) & ring).sum(axis=1) >= 18) & (((m > 0) & inner).sum(axis=1) >= 6)
        ok &= np.linalg.cond(ata) < 1e10
        coef[:] = 0.0
        if ok.any():
            coef[ok] = np.linalg.solve(ata[ok], atb[ok][..., None])[..., 0]
        res = np.abs(v - np.matmul(A, coef[..., None])[..., 0])
        sigma = 1.4826 * _masked_quantile(res, m > 0, 0.5)
        sigma = np.where(np.isfinite(sigma), sigma, 0.0)
        m = m * (res <= 3.0 * sigma[:, None] + 1e-6)
    b = np.matmul(np.stack(quad, axis=-1), coef[:, :6, None])[..., 0]
    k = coef[:, 6:7] + coef[:, 7:8] * x + coef[:, 8:9] * y
    return b, k, sigma, ok


def _diameters(gray_dark: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Equivalent-area diameters (N,) px of dark circles around ``pts`` (N, 2) px (u, v).

    Measured in the disc of radius nn/2 around each centre (nn = distance to the nearest other
    centre), which no other circle can enter; the fg/bg levels are its 2nd/98th percentiles.
    """
    return _diameters_of(gray_dark, pts, np.arange(len(pts)))


def _diameters_of(gray_dark: np.ndarray, pts: np.ndarray, which: np.ndarray) -> np.ndarray:
    """:func:`_diameters` of the circles ``which`` only (nearest neighbours from all ``pts``)."""
    _, nn = _nearest_distances(pts, 1)
    nn = nn[which, 0]
    pts = pts[which]
    vals, uu, vv, inside = _patches(gray_dark, pts, int(np.ceil(0.5 * nn.max())) + 1)
    r2 = (uu - pts[:, 0:1]) ** 2 + (vv - pts[:, 1:2]) ** 2
    disc = inside & (r2 <= (0.5 * nn[:, None]) ** 2)
    fg = _masked_quantile(vals, disc, 0.02)
    hi = _masked_quantile(vals, disc, 0.98)
    cover = np.clip((hi[:, None] - vals) / np.maximum(hi - fg, 1e-6)[:, None], 0, 1)
    return 2.0 * np.sqrt(np.sum(cover * disc, axis=1) / np.pi)


def _refine_on_board(
    gray: np.ndarray,
    centres: np.ndarray,
    model: np.ndarray,
    hm: np.ndarray,
    rho: float,
    *,
    light: bool = False,
    iterations: int = 2,
    saturation: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Intensity-weighted centroids in windows shaped like each circle's image.

    Each pixel is mapped to the board plane with the fitted homography (shifted so the window
    follows the measured centre, not the model: lens distortion moves circles by more than the
    edge margin). The window is the circle dilated by ``_EDGE_MARGIN_PX`` in the image; the
    patch is flat-fielded by a quadric fitted to the next few px outside it (the local
    illumination, :func:`_flat_field`), so that neither a gradient nor vignetting moves the
    centre; the print level is the median of the circle's inner part. A window hugging the
    circle keeps out what surrounds it (board edge, clutter, neighbours) and most background
    noise.

    Parameters
    ----------
    gray : ndarray
        ``(H, W)`` float32 image as captured (not inverted: illumination multiplies it).
    centres : ndarray
        ``(N, 2)`` px initial centres (u, v), board index order.
    model : ndarray
        ``(N, 2)`` board-frame mm (x, y) of the circle centres.
    hm : ndarray
        ``(3, 3)`` homography board mm → image px.
    rho : float
        Circle radius in board mm.
    light : bool
        The circles are brighter than the board around them.
    saturation : float
        Grey level from which a pixel is clipped (the dtype's maximum): such pixels carry no
        coverage and are left out of the illumination fit.

    Returns
    -------
    centres : ndarray
        ``(N, 2)`` px (u, v) area centroids (not yet corrected for perspective).
    diameters : ndarray
        ``(N,)`` px equivalent-area diameters.
    """
    jac = _jacobian(hm, model)
    scale = np.sqrt(np.abs(np.linalg.det(jac)))  # px per mm, geometric mean of the two axes
    stretch = np.linalg.norm(jac, ord=2, axis=(1, 2))  # px per mm along the longest axis
    ring_px = np.maximum(3.0, 0.25 * rho * scale)
    reach = rho * stretch + (_EDGE_MARGIN_PX + ring_px) * stretch / scale
    half = int(np.ceil(np.max(reach))) + 2
    vals, uu, vv, inside = _patches(gray, centres, half)
    hinv = np.linalg.inv(hm)
    projected = _apply_h(hm, model)
    out = centres.copy()
    sums = np.zeros(len(centres))
    cover = ramp = valid = None
    for _ in range(iterations):
        du = uu - (out[:, 0:1] - projected[:, 0:1]).astype(np.float32)
        dv = vv - (out[:, 1:2] - projected[:, 1:2]).astype(np.float32)
        w = hinv[2, 0] * du + hinv[2, 1] * dv + hinv[2, 2]
        x = (hinv[0, 0] * du + hinv[0, 1] * dv + hinv[0, 2]) / w - model[:, 0:1]
        y = (hinv[1, 0] * du + hinv[1, 1] * dv + hinv[1, 2]) / w - model[:, 1:2]
        edge_px = (np.sqrt(x * x + y * y) - rho) * scale[:, None]  # signed distance to edge, px
        win = inside & (edge_px <= _EDGE_MARGIN_PX)
        if cover is None:
            inner = inside & (edge_px <= -0.4 * rho * scale[:, None])
            ring = inside & (edge_px > _EDGE_MARGIN_PX)
            ring &= edge_px <= _EDGE_MARGIN_PX + ring_px[:, None]
            cover, noise, valid, lit = _flat_field(vals, uu, vv, centres, ring, inner, half,
                                                   light, saturation)
            # noise-adaptive ramp: a few σ of the background (σ from the fit's MAD)
            ramp = np.clip(_RAMP_SIGMAS * noise, _RAMP_FLOOR, 0.2)
        new, sums = _weighted_centroid(cover, uu, vv, win, ramp)
        good = (sums > 0) & valid
        # a centre that would leave its circle is not trusted: keep the previous one
        good &= np.hypot(*(new - centres).T) < 0.25 * rho * scale + 1.0
        out = np.where(good[:, None], new, out)
    return out, 2.0 * np.sqrt(np.maximum(sums, 0) / np.pi)


def _monomials(xy: np.ndarray, degree: int) -> np.ndarray:
    """All monomials ``x^i y^j`` with ``1 <= i + j <= degree`` of (M, 2) points, (M, K)."""
    x, y = xy[:, 0], xy[:, 1]
    cols, prev = [], [np.ones_like(x)]
    for _ in range(degree):  # degree d from degree d − 1: y·(all), then x·(the pure x power)
        cur = [p * y for p in prev] + [prev[0] * x]
        cols += cur
        prev = cur[-1:] + cur[:-1]  # pure x power first
    return np.stack(cols, axis=1)


def _board_to_image_map(hm: np.ndarray, model: np.ndarray, centres: np.ndarray):
    """Smooth map board mm → image px: the homography plus a polynomial of what it misses.

    A lens's distortion bends the grid's image away from any homography by up to a few px; a
    polynomial (cubic for ≥ 30 circles, quadratic for ≥ 15, none for fewer) in board
    coordinates fitted to the homography's residuals follows it (no camera model, no principal
    point needed). Returns ``f(xy)`` for (M, 2) board points → (M, 2) px.
    """
    n = len(model)
    degree = 3 if n >= 30 else 2 if n >= 15 else 0
    if degree == 0:
        return lambda xy: _apply_h(hm, xy)
    mean = model.mean(axis=0)
    span = max(float(np.abs(model - mean).max()), 1e-9)
    res = centres - _apply_h(hm, model)
    A = _monomials((model - mean) / span, degree)
    coef, *_ = np.linalg.lstsq(A, res - res.mean(axis=0), rcond=None)
    offset = res.mean(axis=0)

    def f(xy: np.ndarray) -> np.ndarray:
        return _apply_h(hm, xy) + _monomials((xy - mean) / span, degree) @ coef + offset

    return f


@lru_cache(maxsize=4)
def _disc_nodes(n_r: int = 6, n_t: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature of the unit disc: nodes (K, 2) and weights (K,) summing to 1.

    Gauss–Legendre in r² (uniform area) times the trapezoid rule in angle (exact for
    trigonometric polynomials of degree < n_t): exact for polynomials of high degree.
    """
    g, w = np.polynomial.legendre.leggauss(n_r)
    r = np.sqrt(0.5 * (g + 1.0))
    t = (np.arange(n_t) + 0.5) * (2.0 * np.pi / n_t)
    rr, tt = np.meshgrid(r, t, indexing="ij")
    nodes = np.stack([rr * np.cos(tt), rr * np.sin(tt)], axis=-1).reshape(-1, 2)
    weights = np.repeat(w / w.sum(), n_t) / n_t
    return nodes, weights


def _centroid_bias(f, model: np.ndarray, radius_mm: float) -> np.ndarray:
    """Area centroid of each circle's image minus the image of its centre, (N, 2) px.

    The image of a circle under perspective and lens distortion is not centred on the image of
    the circle's centre (the far side is smaller, a barrel lens shrinks the outer side): the
    area centroid is ``∫ f(x) |det Df(x)| dx / ∫ |det Df(x)| dx`` over the disc, computed by
    quadrature of the board→image map ``f`` (:func:`_board_to_image_map`).
    """
    nodes, weights = _disc_nodes()
    pts = model[:, None, :] + radius_mm * nodes[None, :, :]  # (N, K, 2) board mm
    flat = pts.reshape(-1, 2)
    h = 1e-3 * radius_mm
    fx = (f(flat + [h, 0.0]) - f(flat - [h, 0.0])) / (2 * h)
    fy = (f(flat + [0.0, h]) - f(flat - [0.0, h])) / (2 * h)
    det = np.abs(fx[:, 0] * fy[:, 1] - fx[:, 1] * fy[:, 0]).reshape(len(model), -1)
    img = f(flat).reshape(len(model), -1, 2)
    wd = det * weights[None, :]
    centroid = np.sum(img * wd[..., None], axis=1) / wd.sum(axis=1)[:, None]
    return centroid - f(model)


def _refine_and_correct(
    gray_dark: np.ndarray, pts: np.ndarray, board: Board, gray: np.ndarray | None = None,
    *, light: bool = False, saturation: float = np.inf,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Refined, bias-corrected centres (N, 2) px, diameters (N,) px and homography RMS px.

    ``gray_dark`` has the circles dark (light circles inverted), for the size estimate; ``gray``
    is the image as captured (default ``gray_dark``), for the flat-fielded centroid.
    """
    gray = gray_dark if gray is None else gray
    model = board.points_mm()[:, :2]
    hm = _homography(model, pts)
    if hm is None:
        return pts, _diameters(gray_dark, pts), float("nan")
    # circle radius in board units from the measured areas of a sample of circles (only the
    # median is needed), so a mistyped diameter_mm does not matter: area_px = π ρ² |det J|
    sample = np.unique(np.linspace(0, len(pts) - 1, min(len(pts), 16)).round().astype(int))
    diam = _diameters_of(gray_dark, pts, sample)
    det_j = np.abs(np.linalg.det(_jacobian(hm, model[sample])))
    rho = float(np.median(0.5 * diam / np.sqrt(np.maximum(det_j, 1e-12))))
    centres, diam = _refine_on_board(gray, pts, model, hm, rho, light=light,
                                     saturation=saturation)
    hm = _homography(model, centres)
    if hm is None:
        return centres, diam, float("nan")
    centres = centres - _centroid_bias(_board_to_image_map(hm, model, centres), model, rho)
    hm = _homography(model, centres)
    rms = _rms(hm, model, centres) if hm is not None else float("nan")
    return centres, diam, rms


# ----------------------------------------------------------------------------- detection


def _check_args(board: Board, expected_diameter_px: float | None) -> None:
    if not isinstance(board, Board):
        raise InvalidInputError(
            message_code="err_wrong_type",
            params={"name": "board", "expected": "calib_core.board.Board",
                    "got": type(board).__name__},
            field="board",
        )
    if expected_diameter_px is not None:
        ok = isinstance(expected_diameter_px, int | float) and not isinstance(
            expected_diameter_px, bool
        )
        if not ok or not np.isfinite(expected_diameter_px) or expected_diameter_px <= 0:
            raise InvalidInputError(
                message_code="err_expected_diameter",
                params={"value": repr(expected_diameter_px)},
                hint_code="hint_expected_diameter",
                field="expected_diameter_px",
            )


def detect_grid(
    image: np.ndarray, board: Board, *, expected_diameter_px: float | None = None
) -> Detection:
    """Find the board's asymmetric circle grid and return ordered sub-pixel centres.

    Parameters
    ----------
    image : ndarray
        ``(H, W)``, ``(H, W, 1)``, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA, uint8 or uint16.
    board : Board
        Pattern size ``(cols, rows)`` and polarity (which is tried first; the other one too).
    expected_diameter_px : float, optional
        Approximate circle diameter in px; sizes the blob detector of the retries. Estimated
        from the image's blob-size histogram when None.

    Returns
    -------
    Detection
        ``centres_px`` ``(board.count, 2)`` float64 (u, v) px in board index order when found;
        otherwise ``found=False`` with ``reason``, ``hint`` and blob statistics. See the module
        docstring for the labelling and orientation rule.

    Raises
    ------
    InvalidInputError
        Malformed image (dimensions, channels, dtype, empty), ``board`` not a Board, or a
        non-positive ``expected_diameter_px``.
    """
    _check_args(board, expected_diameter_px)
    gray_u8, gray_f = to_gray(image)
    saturation = float(np.iinfo(np.asarray(image).dtype).max) - 0.5  # clipped from here on
    h, w = gray_u8.shape
    size = (int(w), int(h))
    first = "dark" if board.polarity == "dark_on_light" else "light"
    polarities = [first, "light" if first == "dark" else "dark"]
    views: dict[str, np.ndarray] = {}
    sizes_cache: dict[str, np.ndarray] = {}

    def view(pol: str) -> np.ndarray:
        # findCirclesGrid only finds dark blobs: light circles are searched on the negative
        if pol not in views:
            views[pol] = gray_u8 if pol == "dark" else cv2.bitwise_not(gray_u8)
        return views[pol]

    def sizes(pol: str) -> np.ndarray:
        if pol not in sizes_cache:
            sizes_cache[pol] = _blob_sizes(view(pol))
        return sizes_cache[pol]

    failures: list[dict[str, Any]] = []  # sentences (calib_core/messages.py)
    blob_limit = max(_MIN_BLOB_LIMIT, _BLOBS_PER_CIRCLE_LIMIT * board.count)
    counts: dict[tuple[str, str], int] = {}
    for detector_kind, flag_kind in (
        ("default", "default"),
        ("sized", "default"),
        ("default", "clustering"),
        ("sized", "clustering"),
    ):
        flags = cv2.CALIB_CB_ASYMMETRIC_GRID
        if flag_kind == "clustering":
            flags |= cv2.CALIB_CB_CLUSTERING
        for pol in polarities:
            img = view(pol)
            if detector_kind == "default":
                detector = cv2.SimpleBlobDetector_create()
            else:
                diam = expected_diameter_px
                if diam is None:
                    group = _dominant_group(sizes(pol))
                    if group.size < board.count:
                        continue  # too few similar blobs: the sized detector cannot succeed
                    diam = float(np.median(group))
                detector = cv2.SimpleBlobDetector_create(_sized_params(img, diam))
            # count first: the grid search cannot succeed on fewer blobs than circles, and on
            # thousands (noise, texture) it runs for minutes; detection itself is linear
            if (detector_kind, pol) not in counts:
                counts[detector_kind, pol] = len(detector.detect(img))
            n_blobs = counts[detector_kind, pol]
            if n_blobs < board.count:
                continue
            if n_blobs > blob_limit:
                failures.append(sentence(
                    "detect_fail_too_many_blobs",
                    n=str(n_blobs), polarity=sentence(f"polarity_{pol}"),
                    detector=sentence(f"blob_detector_{detector_kind}"),
                    limit=str(blob_limit)))
                continue
            ok, found = cv2.findCirclesGrid(
                img, board.pattern_size, flags=flags, blobDetector=detector
            )
            if not ok or found is None:
                continue
            pts = np.asarray(found, dtype=np.float64).reshape(-1, 2)  # 4.x: (N,1,2); 5.x: (N,2)
            if len(pts) != board.count or not np.all(np.isfinite(pts)):
                continue
            perm, why = _order_points(board, pts)
            if perm is None:
                failures.append(sentence(why))
                continue
            pts = pts[perm]
            dark_img = gray_f if pol == "dark" else np.float32(gray_f.max()) - gray_f
            centres, diams, rms = _refine_and_correct(
                dark_img, pts, board, gray_f, light=pol == "light", saturation=saturation
            )
            _, nn = _nearest_distances(centres, 1)
            if not np.isfinite(rms) or rms > _MAX_RMS_FRACTION * float(np.median(nn)):
                failures.append(sentence(
                    "detect_fail_rms",
                    rms=f"{rms:.2f}"))
                continue
            return Detection(
                found=True,
                centres_px=centres,
                strategy=f"{pol}/{detector_kind}-blob/{flag_kind}",
                blob_count=board.count,
                blob_diameter_px=_triple(diams),
                diameter_px=float(np.median(diams)),
                rms_px=rms,
                image_size=size,
            )
    return _not_found(board, polarities, sizes, size, failures)


def _triple(d: np.ndarray) -> tuple[float, float, float]:
    return (float(d.min()), float(np.median(d)), float(d.max()))


def _not_found(board, polarities, sizes, size, failures) -> Detection:
    """Explain a failure from blob statistics of both polarities."""
    expected = board.count
    stats = {}
    for pol in polarities:
        all_sizes = sizes(pol)
        stats[pol] = (all_sizes, _dominant_group(all_sizes))
    # the board's polarity unless the other one comes clearly closer to the expected count
    def misfit(pol: str) -> float:
        return abs(np.log((len(stats[pol][1]) + 1.0) / (expected + 1.0)))

    best = polarities[0]
    if misfit(polarities[1]) + np.log(1.5) < misfit(polarities[0]):
        best = polarities[1]
    all_sizes, group = stats[best]
    n = len(group)
    dims = _triple(group) if n else None
    grid = f"{board.cols}×{board.rows}"
    # params: numbers as shown; polarity, "(and k of other sizes)" and the last retry's
    # failure as sub-sentences (empty when absent), so a template needs no conditionals
    rp: dict[str, Any] = {"expected": str(expected), "grid": grid, "extra": "", "detail": ""}
    parts: list[dict[str, Any]] = []
    if n == 0:
        code = "grid_no_blobs"
        parts.append(sentence("detect_hint_view_focus"))
    else:
        extra = len(all_sizes) - n
        rp.update(n=str(n), polarity=sentence(f"polarity_{best}"),
                  min_px=f"{dims[0]:.0f}", max_px=f"{dims[2]:.0f}")
        if extra:
            rp["extra"] = sentence("detect_other_sizes", n=str(extra))
        code = "grid_too_few_blobs" if n < expected else "grid_not_a_grid"
        parts.append(sentence("detect_hint_in_view" if n < expected else "detect_hint_setting",
                              expected=str(expected), grid=grid))
        if dims[1] < 5.0:
            parts.append(sentence("detect_hint_tiny"))
    if board.polarity == "dark_on_light" and best == "light" or (
        board.polarity == "light_on_dark" and best == "dark"
    ):
        parts.append(sentence(f"detect_hint_polarity_{best}"))
    if failures:
        rp["detail"] = sentence("detect_detail", text=failures[-1])
    # the English reason and hint, rendered from the catalog (the wizard renders the codes)
    reason = english(code, rp)
    hint = "; ".join(english(p["code"], p["params"]) for p in parts)
    return Detection(
        found=False,
        centres_px=None,
        reason=reason,
        hint=hint,
        blob_count=n,
        blob_diameter_px=dims,
        image_size=size,
        reason_code=code,
        reason_params=rp,
        hint_parts=parts,
    )
