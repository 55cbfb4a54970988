"""Load time of one 728×544 organized cloud in each supported format (median of 5 runs).

Run: ``python benchmarks/formats_load.py`` (prints a Markdown table; quoted in
docs/session-format.md). The cloud is synthetic (seeded): a tilted plane at ~600 mm with
0.05 mm noise, 10 % NaN, an 8-bit intensity channel, like a structured-light frame.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib_core.formats import Intrinsics, load_cloud, write_npy, write_npz  # noqa: E402
from calib_core.formats.pcd import write_pcd  # noqa: E402
from calib_core.formats.ply import write_ply  # noqa: E402
from calib_core.formats.tiff import depth_to_xyz, write_tiff_depth, write_tiff_xyz  # noqa: E402

H, W, RUNS = 544, 728, 5


def main() -> None:
    rng = np.random.default_rng(0)
    k = Intrinsics(900.0, 900.0, W / 2, H / 2, (-0.05, 0.01, 0.0, 0.0, 0.0))
    v, u = np.mgrid[0:H, 0:W]
    depth = (600 + 0.05 * u + 0.02 * v + rng.normal(0, 0.05, (H, W))).astype(np.float32)
    depth[rng.random((H, W)) < 0.1] = 0
    xyz = depth_to_xyz(depth, k)
    gray = rng.integers(0, 256, (H, W)).astype(np.float32)
    cases = {
        "npy": (write_npy(xyz), "c.npy", {}),
        "npz (uncompressed)": (write_npz(xyz, gray.astype(np.uint8)), "c.npz", {}),
        "npz (compressed)": (write_npz(xyz, gray.astype(np.uint8), compressed=True), "c.npz",
                             {}),
        "pcd ascii": (write_pcd(xyz, intensity=gray, data="ascii"), "c.pcd", {}),
        "pcd binary": (write_pcd(xyz, intensity=gray, data="binary"), "c.pcd", {}),
        "pcd binary_compressed": (write_pcd(xyz, intensity=gray), "c.pcd", {}),
        "ply ascii": (write_ply(xyz, intensity=gray, fmt="ascii"), "c.ply", {}),
        "ply binary LE": (write_ply(xyz, intensity=gray), "c.ply", {}),
        "tiff depth + intrinsics": (write_tiff_depth(depth), "d.tiff", {"intrinsics": k}),
        "tiff xyz (3 channels)": (write_tiff_xyz(xyz), "x.tiff", {}),
    }
    print(f"Load time of a {W}×{H} organized cloud (median of {RUNS} runs, "
          f"numpy {np.__version__})\n")
    print("| format | file size (MB) | load (ms) |")
    print("|---|---:|---:|")
    for label, (data, name, kw) in cases.items():
        times = []
        for _ in range(RUNS):
            t = time.perf_counter()
            c = load_cloud(data, name=name, **kw)
            times.append(time.perf_counter() - t)
        assert c.xyz.shape == (H, W, 3)
        print(f"| {label} | {len(data) / 1e6:.2f} | {1000 * statistics.median(times):.1f} |")


if __name__ == "__main__":
    main()
