"""Simulated sessions for the move-sign check, and the check as a plain per-station refit.

:func:`cases` builds the inputs of tests/core/signs_reference.json from fixed seeds (exact-model
stations of tests/core/synthetic.py: 44 circles, camera and robot noise, some circles unseen):
3…200 stations, clean, one / two / a quarter / all moves sign-flipped, a mirrored camera, a
mirrored X axis in the TCPs, PX and PY named the wrong way round, X and Y swapped in the TCPs,
noise from 0 to 2 mm, partial and missing views, a station that did not move, moves along one
line, no moves at all, a session 5 m from the origin.

:func:`refit_flipped_rms` and :func:`check_move_signs_refit` are the straightforward method the
fast one replaces (calib_core/systematics.py before issue 10's follow-up, its loop copied
verbatim): one Procrustes refit per station with that station's move reversed.
"""

from __future__ import annotations

import hashlib

import numpy as np

from calib_core.errors import DegenerateDataError
from calib_core.move_signs import displacement_fit_rms, reversed_move
from calib_core.solve import StationObservation

from .synthetic import P0, PAPER_TCPS, observe, random_rig

# the exact refit and the reversal are the library's own (calib_core.move_signs): the oracle
# below differs from the fast path only in refitting every station
_rms = displacement_fit_rms
flipped = reversed_move


def refit_flipped_rms(stations: list[StationObservation]):
    """(base rms mm, [rms mm with station i's move reversed, or the error code] for i ≥ 1),
    each by its own Procrustes refit; raises as the base fit does."""
    base = _rms(stations)
    per = []
    for i in range(1, len(stations)):
        try:
            per.append(_rms(flipped(stations, i)))
        except DegenerateDataError as e:
            per.append(e.message_code)
    return base, per


def check_move_signs_refit(stations: list[StationObservation]) -> None:
    """The move-sign check as it was: one refit per station (quadratic in stations)."""
    base = _rms(stations)
    if base < 0.5:
        return
    best, best_name = base, None
    for i in range(1, len(stations)):
        r = _rms(flipped(stations, i))
        if r < best:
            best, best_name = r, stations[i].name
    if best_name is not None and best < 0.1 * base:
        raise DegenerateDataError(
            message_code="err_move_sign_recorded",
            params={"station": best_name, "factor": f"{base / best:.0f}"},
            hint_code="hint_move_sign_recorded", hint_params={"station": best_name},
            station=best_name,
        )


def digest(stations: list[StationObservation]) -> str:
    """sha256 of names, TCPs and centres (NaN canonical): the inputs a case was pinned on."""
    h = hashlib.sha256()
    for s in stations:
        h.update(s.name.encode())
        h.update(np.ascontiguousarray(s.tcp, dtype="<f8").tobytes())
        c = np.where(np.isfinite(s.centres_cam), s.centres_cam, np.nan)
        h.update(np.ascontiguousarray(c, dtype="<f8").tobytes())
    return h.hexdigest()


def _tcps(rng, n: int, *, step=60.0) -> list[np.ndarray]:
    """P0, PX, PY (40 mm) then random moves (±step in X/Y, ±step/2 in Z, ≥ 15 mm)."""
    out = [np.array(t, float) for t in PAPER_TCPS[:n]]
    while len(out) < n:
        m = rng.uniform(-step, step, 3) * [1, 1, 0.5]
        if np.linalg.norm(m) >= 15:
            out.append(P0 + m)
    return out


def _session(seed: int, tcps, *, cam=0.01, rob=0.005, hide=0.0, names=None):
    rng = np.random.default_rng(seed)
    board, R, T, b = random_rig(rng)
    st, _ = observe(rng, board, R, T, b, tcps, cam_sigma=cam, rob_sigma=rob)
    if hide:
        for s in st[1:]:  # P0 sees the whole board
            s.centres_cam[rng.random(len(s.centres_cam)) < hide] = np.nan
    if names:
        for s, name in zip(st, names, strict=False):
            s.name = name
    return st


def _flip(stations, idx):
    out = list(stations)
    for i in idx:
        out = flipped(out, i)
    return out


def cases() -> list[tuple[str, list[StationObservation]]]:
    """(name, stations) of every pinned case, built from fixed seeds."""
    out = []
    for n in (3, 4, 5, 8, 14, 25, 50, 100, 200):
        rng = np.random.default_rng(100 + n)
        tcps = _tcps(rng, n)
        last, mid = n - 1, n // 2
        out.append((f"{n} clean", _session(n, tcps)))
        out.append((f"{n} flipped last", _flip(_session(n, tcps), [last])))
        out.append((f"{n} flipped PX", _flip(_session(n, tcps), [1])))
        out.append((f"{n} flipped middle, noise 0.3 mm", _flip(
            _session(n, tcps, cam=0.3, rob=0.05), [max(mid, 1)])))
        out.append((f"{n} flipped, noiseless", _flip(_session(n, tcps, cam=0, rob=0), [last])))
        out.append((f"{n} flipped, noise 2 mm", _flip(_session(n, tcps, cam=2.0), [last])))
        out.append((f"{n} flipped, 40 % unseen", _flip(_session(n, tcps, hide=0.4), [mid])))
        if n >= 4:
            out.append((f"{n} two flipped", _flip(_session(n, tcps), [1, last])))
        if n >= 8:
            out.append((f"{n} a quarter flipped", _flip(_session(n, tcps), range(1, n, 4))))
        out.append((f"{n} all flipped", _flip(_session(n, tcps), range(1, n))))
        mirrored = _session(n, tcps)
        for s in mirrored:
            s.centres_cam = s.centres_cam * [-1.0, 1.0, 1.0]
        out.append((f"{n} mirrored camera", mirrored))
        out.append((f"{n} mirrored camera, flipped last", _flip(mirrored, [last])))
        xm = _session(n, tcps)
        for s in xm:
            s.tcp = P0 + (s.tcp - P0) * [-1.0, 1.0, 1.0]
        out.append((f"{n} X mirrored in the TCPs", xm))
        # names mirrored: the TCPs of PX and PY recorded under each other's name; X and Y
        # swapped in every TCP (axes named the wrong way round: a mirror image of the moves)
        sw = _session(n, tcps)
        if n >= 3:
            sw[1].tcp, sw[2].tcp = sw[2].tcp.copy(), sw[1].tcp.copy()
            out.append((f"{n} PX and PY names swapped", sw))
        xy = _session(n, tcps)
        for s in xy:
            s.tcp = P0 + (s.tcp - P0)[[1, 0, 2]]
        out.append((f"{n} X and Y swapped in the TCPs", xy))
        out.append((f"{n} X and Y swapped, flipped last", _flip(xy, [last])))
    # names as an operator types them (the sentence names the station)
    names = ["P0", "PX", "PY", "站点 4", "PX−", "move 6"]
    rng = np.random.default_rng(7)
    st = _session(7, _tcps(rng, 6), names=names)
    out.append(("named, 站点 4 flipped", _flip(st, [3])))
    out.append(("named, PX− flipped", _flip(st, [4])))
    # degenerate inputs
    line = [P0 + [d, 0, 0] for d in (0, 40, -30, 20, 55)]
    out.append(("5 moves along X", _session(11, line)))
    out.append(("5 moves along X, flipped", _flip(_session(11, line), [2])))
    out.append(("50 moves along X", _session(12, [P0 + [d, 0, 0]
                                                   for d in np.linspace(-60, 60, 50)])))
    out.append(("4 stations, no move", _session(13, [P0] * 4)))
    rng = np.random.default_rng(14)
    tc = _tcps(rng, 10)
    tc[4] = P0.copy()  # a station that did not move
    out.append(("10, one did not move, flipped 6", _flip(_session(14, tc), [6])))
    tc = _tcps(np.random.default_rng(15), 10)
    tc[7] = tc[6].copy()
    out.append(("10, 6 and 7 the same move, both flipped", _flip(_session(15, tc), [6, 7])))
    out.append(("10, 6 and 7 the same move, 7 flipped", _flip(_session(15, tc), [7])))
    st = _session(16, _tcps(np.random.default_rng(16), 10))
    st[5].centres_cam[:] = np.nan  # saw nothing
    out.append(("10, 5 saw nothing, flipped 8", _flip(st, [8])))
    out.append(("10, 5 saw nothing, flipped 5", _flip(st, [5])))
    st = _session(17, _tcps(np.random.default_rng(17), 8), hide=0.9)
    out.append(("8, 90 % unseen, flipped 3", _flip(st, [3])))
    tc = [t + [5000.0, -3000.0, 2000.0] for t in _tcps(np.random.default_rng(18), 25)]
    out.append(("25, 5 m from the origin, flipped 9", _flip(_session(18, tc), [9])))
    small = [P0 + (t - P0) * 0.05 for t in _tcps(np.random.default_rng(19), 12)]
    out.append(("12, 2 mm moves, flipped 5", _flip(_session(19, small, cam=0.001), [5])))
    out.append(("12, 2 mm moves, noise 0.3 mm, flipped 5",
                _flip(_session(19, small, cam=0.3), [5])))
    # reversing S3's move leaves the moves between co-seen stations along one line: that
    # refit refuses (one direction), the base fit does not
    x, y = np.array([30.0, 0, 0]), np.array([0, 25.0, 0])
    tc = [P0, P0 + y, P0 + y + x, P0 - y + 0.5 * x]
    rng = np.random.default_rng(20)
    st = [StationObservation(f"S{i}", t, np.full((2, 3), np.nan)) for i, t in enumerate(tc)]
    for i, k in ((1, 0), (2, 0), (1, 1), (3, 1)):  # circle 0 seen by S1, S2; 1 by S1, S3
        st[i].centres_cam[k] = rng.normal(size=3) * 20 + [0, 0, 400]
    out.append(("4, circles seen in pairs, S3 reversed is one-directional", st))
    return out
