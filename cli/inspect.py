"""``gantrycal inspect FILE``: what a cloud, image or bundle file holds, as a table or JSON.

The reading is :func:`calib_core.formats.inspect.inspect_file`; here only the arguments and
the table. A file that cannot be read exits 1 (``cli/errors.py``).
"""

from __future__ import annotations

import json

from .errors import EXIT_NEGATIVE


def add_parser(sub) -> None:
    ap = sub.add_parser("inspect", help="describe a cloud or image file",
                        description="Describe a point cloud, image or session bundle.")
    ap.add_argument("file")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--units", choices=["mm", "m"], help="declared units (default: detected)")
    ap.add_argument("--intrinsics", help="param.txt or camera JSON, for depth-map TIFFs")
    ap.set_defaults(run=run, refused_exit=EXIT_NEGATIVE)


_LABELS = [
    ("kind", "kind"), ("format", "format"), ("size", "size (W×H)"),
    ("valid_fraction", "valid points"), ("depth_range_mm", "depth range"),
    ("depth_range_file_units", "depth range"), ("units_detected", "units detected"),
    ("units_read_as", "read as"), ("fields", "fields"), ("dtype", "dtype"),
    ("channels", "channels"), ("viewpoint", "VIEWPOINT"), ("touches", "touches"),
    ("stations", "stations"), ("verification_stations", "verification stations"),
    ("note", "note"),
]


def format_table(info: dict) -> str:
    """The readable two-column table printed by ``gantrycal inspect``."""
    rows = [("file", info["file"])]
    for key, label in _LABELS:
        if key not in info:
            continue
        v = info[key]
        if key == "valid_fraction":
            v = f"{100 * v:.1f} %"
        elif key == "depth_range_mm":
            v = f"{v[0]:.1f}–{v[1]:.1f} mm (1st–99th percentile)"
        elif key == "depth_range_file_units":
            v = f"{v[0]:g}–{v[1]:g} (file units, 1st–99th percentile)"
        elif key == "fields":
            v = " ".join(v)
        elif key == "stations":
            v = ", ".join(f"{s['name']} {s['size']}" for s in v)
        elif key == "viewpoint":
            v = " ".join(f"{x:g}" for x in v) + " (ignored: clouds must be in the camera frame)"
        rows.append((label, str(v)))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)




def run(args) -> int:
    """``gantrycal inspect FILE [--json] [--units mm|m] [--intrinsics param.txt|camera.json]``."""
    from calib_core.formats.inspect import inspect_file

    info = inspect_file(args.file, units=args.units, intrinsics=args.intrinsics)
    print(json.dumps(info, indent=2, ensure_ascii=False) if args.json else format_table(info))
    return 0
