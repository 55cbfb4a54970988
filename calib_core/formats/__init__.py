"""File formats: organized clouds, images and session bundles in (and out).

Bytes or paths in, numpy arrays out; nothing here knows about the web layer.

- :func:`load_cloud` — ``.npy``, ``.npz``, ``.pcd`` (ascii / binary / binary_compressed),
  ``.ply`` (ascii / binary LE / BE), ``.tif(f)`` (depth map + intrinsics, or 3-channel XYZ)
  → :class:`CloudData` (xyz (H, W, 3) float32 camera mm, NaN = invalid).
- :func:`load_image` — PNG, BMP, JPEG, TIFF; :func:`image_from_intensity`.
- :func:`read_bundle` / :func:`write_bundle` / :func:`bundle_to_zip_bytes` — session bundles.
- :func:`inspect_file` — a summary of one file (``gantrycal inspect``).
"""

from .bundle import (
    bundle_to_zip_bytes,
    read_bundle,
    read_ground_truth,
    session_differences,
    write_bundle,
)
from .clouds import CloudData, load_cloud, write_npy, write_npz
from .images import image_from_intensity, load_image
from .inspect import inspect_file
from .intrinsics import Intrinsics, intrinsics_from, read_param_txt
from .pcd import read_pcd, write_pcd
from .ply import read_ply, write_ply
from .tiff import depth_to_xyz, read_tiff_cloud, write_tiff_depth, write_tiff_xyz

__all__ = [
    "CloudData",
    "Intrinsics",
    "bundle_to_zip_bytes",
    "depth_to_xyz",
    "image_from_intensity",
    "inspect_file",
    "intrinsics_from",
    "load_cloud",
    "load_image",
    "read_bundle",
    "read_ground_truth",
    "read_param_txt",
    "read_pcd",
    "read_ply",
    "read_tiff_cloud",
    "session_differences",
    "write_bundle",
    "write_npy",
    "write_npz",
    "write_pcd",
    "write_ply",
    "write_tiff_depth",
    "write_tiff_xyz",
]
