"""``gantrycal inspect FILE``: what a cloud, image or bundle file holds, as a table or JSON.

The reading is :func:`calib_core.formats.inspect.inspect_file`; here only the arguments and
the table. A file that cannot be read exits 1 (``cli/errors.py``).
"""

from __future__ import annotations

import json

from .errors import EXIT_NEGATIVE
from .say import pad, say, width


def add_parser(sub) -> None:
    ap = sub.add_parser("inspect", help="describe a cloud or image file",
                        description="Describe a point cloud, image or session bundle.")
    ap.add_argument("file")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--units", choices=["mm", "m"], help="declared units (default: detected)")
    ap.add_argument("--intrinsics", help="param.txt or camera JSON, for depth-map TIFFs")
    ap.set_defaults(run=run, refused_exit=EXIT_NEGATIVE)


#: the table's rows: (key of inspect_file's dict, catalog code of its label)
_LABELS = [
    ("kind", "cli_inspect_kind"), ("format", "cli_inspect_format"),
    ("size", "cli_inspect_size"), ("valid_fraction", "cli_inspect_valid"),
    ("depth_range_mm", "cli_inspect_depth_range"),
    ("depth_range_file_units", "cli_inspect_depth_range"),
    ("units_detected", "cli_inspect_units_detected"), ("units_read_as", "cli_inspect_read_as"),
    ("fields", "cli_inspect_fields"), ("dtype", "cli_inspect_dtype"),
    ("channels", "cli_inspect_channels"), ("viewpoint", "cli_inspect_viewpoint"),
    ("touches", "cli_inspect_touches"), ("stations", "cli_inspect_stations"),
    ("verification_stations", "cli_inspect_verification_stations"),
    ("note", "cli_inspect_note"),
]


def _value(key: str, v, info: dict) -> str:
    if key == "kind":  # the machine value, shown as a word of the run's language
        return say("cli_inspect_kind_" + str(v).replace(" ", "_"))
    if key == "note" and info.get("note_code"):
        return say(info["note_code"])
    if key == "valid_fraction":
        return say("cli_inspect_percent", value=f"{100 * v:.1f}")
    if key == "depth_range_mm":
        return say("cli_inspect_depth_mm", lo=f"{v[0]:.1f}", hi=f"{v[1]:.1f}")
    if key == "depth_range_file_units":
        return say("cli_inspect_depth_file_units", lo=f"{v[0]:g}", hi=f"{v[1]:g}")
    if key == "fields":
        return " ".join(v)
    if key == "stations":
        return ", ".join(f"{s['name']} {s['size']}" for s in v)
    if key == "viewpoint":
        return say("cli_inspect_viewpoint_ignored", values=" ".join(f"{x:g}" for x in v))
    return str(v)


def format_table(info: dict) -> str:
    """The readable two-column table printed by ``gantrycal inspect``: labels, the kind and
    the note in the run's language; formats, units and field names as the file has them."""
    rows = [(say("cli_inspect_file"), info["file"])]
    rows += [(say(code), _value(key, info[key], info)) for key, code in _LABELS if key in info]
    columns = max(width(k) for k, _ in rows)
    return "\n".join(f"{pad(k, columns)}  {v}" for k, v in rows)


def run(args) -> int:
    """``gantrycal inspect FILE [--json] [--units mm|m] [--intrinsics param.txt|camera.json]``."""
    from calib_core.formats.inspect import inspect_file

    info = inspect_file(args.file, units=args.units, intrinsics=args.intrinsics)
    print(json.dumps(info, indent=2, ensure_ascii=False) if args.json else format_table(info))
    return 0
