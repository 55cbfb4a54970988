"""Invariant: every writer's output reads back to the same organized cloud (hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core.formats import load_cloud, write_npy, write_npz, write_pcd, write_ply
from calib_core.formats.tiff import write_tiff_xyz

WRITERS = {
    "npy": (lambda a: write_npy(a), "c.npy"),
    "npz": (lambda a: write_npz(a, compressed=True), "c.npz"),
    "pcd-ascii": (lambda a: write_pcd(a, data="ascii"), "c.pcd"),
    "pcd-binary": (lambda a: write_pcd(a, data="binary"), "c.pcd"),
    "pcd-binary_compressed": (lambda a: write_pcd(a), "c.pcd"),
    "ply-ascii": (lambda a: write_ply(a, fmt="ascii"), "c.ply"),
    "ply-binary_little_endian": (lambda a: write_ply(a), "c.ply"),
    "ply-binary_big_endian": (lambda a: write_ply(a, fmt="binary_big_endian"), "c.ply"),
    "tiff-xyz": (lambda a: write_tiff_xyz(a), "c.tiff"),
}


@settings(max_examples=40, deadline=None)
@given(h=st.integers(2, 12), w=st.integers(1, 12), seed=st.integers(0, 2**31),
       nan_fraction=st.floats(0, 0.9), writer=st.sampled_from(sorted(WRITERS)))
def test_writer_reader_roundtrip(h, w, seed, nan_fraction, writer):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-500, 500, (h, w, 3)).astype(np.float32)
    xyz[..., 2] = rng.uniform(100, 3000, (h, w))
    xyz[rng.random((h, w)) < nan_fraction] = np.nan
    xyz[0, 0, 2] = 800.0  # at least one valid point
    xyz[0, 0, :2] = 1.0
    write, name = WRITERS[writer]
    c = load_cloud(write(xyz), name=name)
    assert c.format.split("-")[0] == writer.split("-")[0]
    assert c.xyz.tobytes() == xyz.tobytes()
