"""Hypothesis fuzzing of every reader: mutated valid files and random bytes in, and out only
the documented outcome — a result, or a ``CalibError`` (InvalidInputError / TooLargeError) —
with bounded memory (peak allocation per case ≤ ``MEMORY_BOUND(len(data))``).

Seeds are small valid files made by our own writers; mutations flip, insert, delete and
truncate bytes, rewrite header numbers (sizes, counts, offsets) and splice chunks. The number
of cases per parser: ``GANTRYCAL_FUZZ_EXAMPLES`` (CI: 2 000 in all; ``make soak`` 10 000 each).
"""

from __future__ import annotations

import io
import json
import os
import re
import tracemalloc
import zipfile

import cv2
import numpy as np
import tifffile
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from calib_core.errors import CalibError
from calib_core.formats import (
    bundle_to_zip_bytes,
    load_cloud,
    load_image,
    read_bundle,
    write_npy,
    write_npz,
    write_pcd,
    write_ply,
    write_tiff_depth,
    write_tiff_xyz,
)
from calib_core.formats.images import encode_png

#: cases per fuzzer: CI's slice (2 000 in all; the bundle ones read whole bundles, slower), or
#: GANTRYCAL_FUZZ_EXAMPLES for every fuzzer (``make soak``: 10 000)
#: the cloud formats, each its own fuzzer (seeds by name; splices may take any cloud seed)
CLOUD_FORMATS = {"npy": ("c.npy",), "npz": ("c.npz",), "pcd_ascii": ("ascii.pcd",),
                 "pcd_binary": ("binary.pcd",), "pcd_compressed": ("compressed.pcd",),
                 "ply": ("ascii.ply", "binary.ply"),
                 "tiff": ("depth.tif", "depthz.tif", "xyz.tif")}
_CI = {**{f: 110 for f in CLOUD_FORMATS}, "images": 600, "session_json": 300,
       "bundle_zip": 300}
EXAMPLES = int(os.environ.get("GANTRYCAL_FUZZ_EXAMPLES", "0"))


def _n(name: str) -> int:
    return EXAMPLES or _CI[name]
INTR = {"fx": 500.0, "fy": 500.0, "cx": 4.0, "cy": 3.0}


def MEMORY_BOUND(n_bytes: int) -> int:  # noqa: N802 - a documented constant-like bound
    """Largest peak allocation (bytes) a reader may make for an input of ``n_bytes``: the
    decoded cloud of a header that the data backs (≤ 64× the input: ascii → float32 ×3,
    deflate) plus a fixed 32 MB. A reader that trusts a header's size before checking the
    data is there fails it."""
    return 64 * n_bytes + 32 * 1024 * 1024


def _cloud(h=6, w=8, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xyz = np.dstack(np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)))
    z = 600 + rng.normal(0, 1, (h, w)).astype(np.float32)
    c = np.concatenate([xyz, z[..., None]], axis=2).astype(np.float32)
    c[0, 0] = np.nan
    return c


def _gray(h=6, w=8) -> np.ndarray:
    return (np.arange(h * w) * 5 % 256).astype(np.uint8).reshape(h, w)


def _tiff_image(compression=None) -> bytes:
    buf = io.BytesIO()
    tifffile.imwrite(buf, _gray(), compression=compression)
    return buf.getvalue()


def cloud_seeds() -> dict[str, bytes]:
    c, i = _cloud(), _gray().astype(np.float32)
    return {
        "c.npy": write_npy(c),
        "c.npz": write_npz(c, i, compressed=True),
        "ascii.pcd": write_pcd(c, intensity=i, data="ascii"),
        "binary.pcd": write_pcd(c, intensity=i, data="binary"),
        "compressed.pcd": write_pcd(c, intensity=i, data="binary_compressed"),
        "ascii.ply": write_ply(c, intensity=i, fmt="ascii"),
        "binary.ply": write_ply(c, fmt="binary_little_endian"),
        "depth.tif": write_tiff_depth(c[..., 2]),
        "depthz.tif": write_tiff_depth(c[..., 2], compression="zlib"),
        "xyz.tif": write_tiff_xyz(c),
    }


def image_seeds() -> dict[str, bytes]:
    g = _gray()
    return {
        "i.png": encode_png(g),
        "i.bmp": cv2.imencode(".bmp", g)[1].tobytes(),
        "i.jpg": cv2.imencode(".jpg", g)[1].tobytes(),
        "i.tif": _tiff_image(),
        "lzw.tif": _tiff_image("lzw"),
    }


def bundle_seed() -> bytes:
    from calib_core.board import Board
    from calib_core.session import Session, Station, Touch

    s = Session(board=Board(), meta={"robot_id": "r"})
    s.touches = [Touch(np.array([0.0, 0, 0]), (0, 0), "A")]
    s.stations = [Station(n, np.array([x, y, 0.0]), _cloud(seed=k), _gray())
                  for k, (n, x, y) in enumerate([("P0", 0, 0), ("PX", 40, 0), ("PY", 0, 40)])]
    return bundle_to_zip_bytes(s)


# --------------------------------------------------------------------------- mutations
_NUMBER = re.compile(rb"\d+")


@st.composite
def mutated(draw, seeds: dict[str, bytes], names=None) -> tuple[str, bytes]:
    """A seed (one of ``names``, default any) mutated 1–4 times; splices take any seed."""
    name = draw(st.sampled_from(sorted(names or seeds)))
    data = bytearray(seeds[name])
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "truncate", "number", "splice",
                                   "random"]))
        n = len(data)
        if op == "flip" and n:
            for _ in range(draw(st.integers(1, 8))):
                k = draw(st.integers(0, n - 1))
                data[k] = draw(st.integers(0, 255))
        elif op == "insert":
            k = draw(st.integers(0, n))
            data[k:k] = draw(st.binary(min_size=1, max_size=64))
        elif op == "delete" and n:
            k = draw(st.integers(0, n - 1))
            del data[k:k + draw(st.integers(1, 64))]
        elif op == "truncate" and n:
            del data[draw(st.integers(0, n - 1)):]
        elif op == "number":  # header numbers: WIDTH, POINTS, element counts, sizes
            hits = list(_NUMBER.finditer(bytes(data[:2048])))
            if hits:
                m = draw(st.sampled_from(hits))
                new = str(draw(st.sampled_from([0, 1, 2, 3, 7, 65535, 2**31 - 1, 2**32,
                                                10**12, -1]))).encode()
                data[m.start():m.end()] = new
        elif op == "splice":
            other = seeds[draw(st.sampled_from(sorted(seeds)))]
            k = draw(st.integers(0, n))
            data[k:] = other[draw(st.integers(0, len(other))):]
        elif op == "random":
            data = bytearray(draw(st.binary(max_size=512)))
    return name, bytes(data)


#: cases run so far per fuzzer name (benchmarks/fuzz_soak.py reports them)
CASES: dict[str, int] = {}


def _bounded(fn, data: bytes) -> None:
    tracemalloc.start()
    try:
        try:
            fn()
        except CalibError:
            pass
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak <= MEMORY_BOUND(len(data)), (peak, len(data))


# long runs do not shrink a failure (the unshrunk case is printed; shrinking a mutated file can
# take longer than the run itself)
_PHASES = (Phase.explicit, Phase.generate) if EXAMPLES > 1000 else tuple(Phase)


def _settings(name: str):
    return settings(max_examples=_n(name), deadline=None, database=None, derandomize=True,
                    suppress_health_check=list(HealthCheck), phases=_PHASES,
                    print_blob=True)
CLOUDS, IMAGES = cloud_seeds(), image_seeds()


def _cloud_fuzzer(fmt: str):
    @_settings(fmt)
    @given(case=mutated(CLOUDS, CLOUD_FORMATS[fmt]))
    def fuzz(case):
        CASES[fmt] = CASES.get(fmt, 0) + 1
        name, data = case
        _bounded(lambda: load_cloud(data, name=name, intrinsics=INTR), data)
        _bounded(lambda: load_cloud(data), data)  # by sniffing, no name
    fuzz.__name__ = f"fuzz_{fmt}"
    return fuzz


@_settings("images")
@given(case=mutated(IMAGES))
def fuzz_images(case):
    CASES["images"] = CASES.get("images", 0) + 1
    name, data = case
    _bounded(lambda: load_image(data, name=name), data)


_JSON = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64),
              st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=12)),
    lambda kids: st.one_of(st.lists(kids, max_size=4),
                           st.dictionaries(st.text(max_size=8), kids, max_size=4)),
    max_leaves=20)


def _edit(doc, path: list, value):
    """Replace the node at ``path`` (indices chosen modulo the container sizes)."""
    node = doc
    for step in path[:-1]:
        if isinstance(node, dict) and node:
            node = node[sorted(node)[step % len(node)]]
        elif isinstance(node, list) and node:
            node = node[step % len(node)]
        else:
            return value
    if isinstance(node, dict) and node:
        node[sorted(node)[path[-1] % len(node)]] = value
    elif isinstance(node, list) and node:
        node[path[-1] % len(node)] = value
    return doc


BUNDLE = bundle_seed()
_SESSION_DOC = json.loads(zipfile.ZipFile(io.BytesIO(BUNDLE)).read("session.json"))


def _rezip(session_json: bytes) -> bytes:
    src = zipfile.ZipFile(io.BytesIO(BUNDLE))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for info in src.infolist():
            z.writestr(info.filename, session_json if info.filename == "session.json"
                       else src.read(info))
    return buf.getvalue()


@_settings("session_json")
@given(path=st.lists(st.integers(0, 50), min_size=1, max_size=5), value=_JSON,
       deep=st.sampled_from([0] * 8 + [1, 2, 3]))
def fuzz_session_json(path, value, deep):
    CASES["session_json"] = CASES.get("session_json", 0) + 1
    doc = _edit(json.loads(json.dumps(_SESSION_DOC)), path, value)
    text = json.dumps(doc).encode()
    if deep:  # nesting far past anything real
        text = b"[" * (1000 * 10 ** deep) + b"]" * (1000 * 10 ** deep)
    data = _rezip(text)
    _bounded(lambda: read_bundle(data), data)


@_settings("bundle_zip")
@given(case=mutated({"b.zip": BUNDLE}))
def fuzz_bundle_zip(case):
    CASES["bundle_zip"] = CASES.get("bundle_zip", 0) + 1
    _, data = case
    _bounded(lambda: read_bundle(data), data)


FUZZERS = {**{f: _cloud_fuzzer(f) for f in CLOUD_FORMATS}, "images": fuzz_images,
           "session_json": fuzz_session_json,
           "bundle_zip": fuzz_bundle_zip}
