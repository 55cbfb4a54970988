"""What a cloud, image or bundle file holds, before using it (``gantrycal inspect FILE``).

:func:`inspect_file` returns a JSON-friendly dict; the command line is ``cli/inspect.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InvalidInputError
from ..messages import sentence
from ._io import is_dir, read_source
from .clouds import CLOUD_EXTENSIONS, depth_stats, detect_units, load_cloud
from .images import IMAGE_EXTENSIONS, load_image
from .intrinsics import intrinsics_from, read_param_txt


def _cloud_summary(path: Path, units: str | None, intrinsics) -> dict:
    try:
        c = load_cloud(path, units=units or "mm", intrinsics=intrinsics)
    except InvalidInputError as e:
        detected = e.fields.get("detected")
        if units is None and detected in ("m", "mm"):  # not declared: read as detected
            c = load_cloud(path, units=detected, intrinsics=intrinsics)
        elif units is None and intrinsics is None and (
                e.fields.get("message_code") == "err_tiff_needs_intrinsics"):
            return _depth_only_summary(path)
        else:
            raise
    med, lo, hi = depth_stats(c.xyz[..., 2])
    h, w = c.shape
    out = {
        "file": str(path), "kind": "cloud", "format": c.format, "width": w, "height": h,
        "size": f"{w}×{h}", "points": w * h, "valid_fraction": round(c.valid_fraction, 4),
        "depth_range_mm": [round(lo, 2), round(hi, 2)], "depth_median_mm": round(med, 2),
        "units_detected": c.units_detected,
        "units_read_as": units or (c.units_detected if c.units_detected != "unknown" else "mm"),
        "fields": list(c.fields), "intensity": c.intensity is not None,
        "image": c.image is not None,
    }
    if "viewpoint" in c.meta:
        out["viewpoint"] = c.meta["viewpoint"]
    return out


def _depth_only_summary(path: Path) -> dict:
    from .tiff import read_tiff_array

    a = read_tiff_array(read_source(path, None)[0], name=path.name).astype(np.float64)
    valid = np.isfinite(a) & (a > 0)
    med, lo, hi = depth_stats(np.where(valid, a, np.nan))
    h, w = a.shape[:2]
    return {
        "file": str(path), "kind": "depth map", "format": "tiff-depth", "width": w, "height": h,
        "size": f"{w}×{h}", "points": w * h, "valid_fraction": round(float(valid.mean()), 4),
        "depth_range_file_units": [round(lo, 4), round(hi, 4)],
        "units_detected": detect_units(med), "fields": ["depth"],
        "note": sentence("inspect_depth_needs_intrinsics")["message"],
        "note_code": "inspect_depth_needs_intrinsics",
    }


def inspect_file(path: str | Path, *, units: str | None = None, intrinsics=None) -> dict:
    """Summarize a cloud, image or bundle file.

    Parameters
    ----------
    units : "mm" | "m", optional
        Declared units of a cloud; by default the detected units are used.
    intrinsics : Intrinsics, dict or path to param.txt/JSON, optional
        For depth-map TIFFs.

    Returns
    -------
    dict with ``kind`` ("cloud", "depth map", "image", "bundle"), ``format``, ``size``
    ("W×H"), and for clouds ``valid_fraction``, ``depth_range_mm`` (1st–99th percentile),
    ``units_detected``, ``fields``.

    Raises
    ------
    InvalidInputError
        Unreadable or unsupported file (the message says why).
    """
    p = Path(path)
    if isinstance(intrinsics, str | Path):
        ip = Path(intrinsics)
        intrinsics = (intrinsics_from(json.loads(ip.read_text())) if ip.suffix == ".json"
                      else read_param_txt(ip))
    ext = p.suffix.lower()
    if is_dir(p) or ext == ".zip" or p.name == "session.json":
        from .bundle import read_bundle

        s = read_bundle(p)
        return {
            "file": str(p), "kind": "bundle", "format": "gantrycal.session",
            "board": s.board.to_dict(), "touches": len(s.touches),
            "stations": [{"name": st.name, "size": f"{st.cloud.shape[1]}×{st.cloud.shape[0]}",
                          "valid_fraction": round(float(np.isfinite(st.cloud[..., 2]).mean()), 4)}
                         for st in s.stations],
            "verification_touches": len(s.verification_touches),
            "verification_stations": len(s.verification_stations), "meta": s.meta,
        }
    # a NUL byte, an overlong path, a device (/dev/zero) or a FIFO: refused before reading
    data, _, _ = read_source(p, None)
    if ext in (".tif", ".tiff"):
        from .tiff import read_tiff_array

        a = read_tiff_array(data, name=p.name)
        if a.dtype in (np.uint8,) or (a.ndim == 3 and a.shape[-1] in (3, 4) and
                                      not np.issubdtype(a.dtype, np.floating)):
            ext = ".png"  # an 8-bit / colour TIFF is an image
    if ext in CLOUD_EXTENSIONS and ext not in (".png",):
        return _cloud_summary(p, units, intrinsics)
    if ext in IMAGE_EXTENSIONS:
        img = load_image(p)
        h, w = img.shape[:2]
        return {"file": str(p), "kind": "image", "format": p.suffix.lower().lstrip("."),
                "width": w, "height": h, "size": f"{w}×{h}", "dtype": str(img.dtype),
                "channels": 1 if img.ndim == 2 else img.shape[2]}
    raise InvalidInputError(
        message_code="err_inspect_unknown_type",
        params={"name": p.name, "ext": repr(ext or "(no extension)")},
        hint_code="hint_inspect_types",
        hint_params={"clouds": list(CLOUD_EXTENSIONS), "images": list(IMAGE_EXTENSIONS)},
        file=str(p),
    )
