"""PLY clouds (ascii, binary_little_endian, binary_big_endian): organized reader and writer.

PLY has no notion of an image grid, so the vertex list (row-major, index = v·W + u) is
organized by this rule, first match wins:

1. header lines ``obj_info width W`` + ``obj_info height H`` (or ``comment width W`` +
   ``comment height H``), with W × H = vertex count;
2. the paired image's size (``image_shape``), with W × H = vertex count;
3. otherwise the file is refused, saying how to provide the size.

Vertex properties ``x y z`` (float/double) are required; ``intensity`` (or
``scalar_intensity``) is kept; ``red green blue`` become a BGR image; others are skipped.
Elements after ``vertex`` (faces) are ignored.
"""

from __future__ import annotations

import io
import re

import numpy as np

from ..errors import InvalidInputError
from ._io import plain_detail
from .cloud import CloudData, finish_cloud
from .limits import MAX_HEADER_BYTES, check_pixels

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_FORMATS = {"ascii": "", "binary_little_endian": "<", "binary_big_endian": ">"}
_SIZE_RE = re.compile(r"^(width|height)\s*[:=]?\s*(\d+)\s*$", re.IGNORECASE)
INTENSITY_NAMES = ("intensity", "scalar_intensity", "scalar_Intensity", "gray", "grey")


def _bad(name: str, what: str | None = None, hint: str = "", *, code: str | None = None,
         params: dict | None = None, hint_code: str | None = None, **fields) -> InvalidInputError:
    """``code``/``params``/``hint_code``: the sentence codes (calib_core/catalog/), rendered from
    the catalog; ``what``/``hint`` only for a message without a code yet."""
    return InvalidInputError(None if code else f"{name}: {what}",
                             hint=hint or ("export the cloud again as PLY "
                             "with one vertex per image pixel"), file=name,
                             message_code=code, params={"name": name, **(params or {})},
                             hint_code=hint_code
                             or (None if hint else "hint_ply_export"), **fields)


def parse_header(data: bytes, *, name: str) -> tuple[dict, int]:
    """``({"format", "elements": [(name, count, [(prop, type | None for lists)])],
    "width", "height"}, data offset)``."""
    if not data.startswith(b"ply"):
        raise _bad(name, code="err_ply_not_ply")
    end = data.find(b"end_header", 0, MAX_HEADER_BYTES)
    if end < 0:
        raise _bad(name, code="err_ply_no_end_header")
    nl = data.find(b"\n", end)
    offset = nl + 1 if nl >= 0 else len(data)
    lines = data[:end].decode("ascii", "replace").splitlines()[1:]
    fmt, elements, size = None, [], {}
    for raw in lines:
        parts = raw.split()
        if not parts:
            continue
        key = parts[0]
        if key == "format":
            if len(parts) < 2 or parts[1] not in _FORMATS:
                raise _bad(name, code="err_ply_format_line", params={"line": repr(raw.strip())},
                           hint_code="hint_ply_formats")
            fmt = parts[1]
        elif key in ("comment", "obj_info"):
            m = _SIZE_RE.match(raw.split(None, 1)[1] if len(parts) > 1 else "")
            if m:
                size[m.group(1).lower()] = int(m.group(2))
        elif key == "element":
            try:
                elements.append((parts[1], int(parts[2]), []))
            except (IndexError, ValueError):
                raise _bad(name, code="err_ply_element_line",
                           params={"line": repr(raw.strip())}) from None
        elif key == "property":
            if not elements:
                raise _bad(name, code="err_ply_property_first")
            if len(parts) >= 5 and parts[1] == "list":
                elements[-1][2].append((parts[4], None))
            elif len(parts) >= 3 and parts[1] in _TYPES:
                elements[-1][2].append((parts[2], _TYPES[parts[1]]))
            else:
                raise _bad(name, code="err_ply_property_line", params={"line": repr(raw.strip())})
    if fmt is None:
        raise _bad(name, code="err_ply_no_format")
    return {"format": fmt, "elements": elements, "width": size.get("width"),
            "height": size.get("height")}, offset


def read_ply(data: bytes, *, name: str, units: str = "mm", image_shape=None) -> CloudData:
    """Organized PLY → :class:`CloudData` (organization rule in the module docstring).

    Raises
    ------
    InvalidInputError
        Malformed/truncated file, no x/y/z, vertex count not matching the declared or image
        size, no size available.
    TooLargeError
        Vertex count over the pixel limit (before anything is allocated).
    """
    hdr, offset = parse_header(data, name=name)
    names = [e[0] for e in hdr["elements"]]
    if "vertex" not in names:
        raise _bad(name, code="err_ply_no_vertex")
    vi = names.index("vertex")
    _, n, props = hdr["elements"][vi]
    check_pixels(n, 1, name=name)
    pnames = [p for p, _ in props]
    for axis in "xyz":
        if axis not in pnames:
            raise _bad(name, code="err_ply_no_axis", params={"axis": repr(axis)})
    if any(t is None for _, t in props):
        raise _bad(name, code="err_ply_list_property")
    w, h = hdr["width"], hdr["height"]
    if w is not None and h is not None:
        if w * h != n:
            raise _bad(name, code="err_ply_size_count",
                       params={"w": str(w), "h": str(h), "wh": f"{w * h:,}", "n": f"{n:,}"})
    elif image_shape is not None:
        h, w = int(image_shape[0]), int(image_shape[1])
        if w * h != n:
            raise _bad(name, code="err_ply_image_count",
                       params={"w": str(w), "h": str(h), "wh": f"{w * h:,}", "n": f"{n:,}"},
                       hint_code="hint_ply_one_vertex")
    else:
        raise _bad(
            name,
            code="err_ply_no_size", params={"n": f"{n:,}"}, hint_code="hint_ply_size_lines",
            vertices=n,
        )
    check_pixels(w, h, name=name)
    bo = _FORMATS[hdr["format"]]
    if hdr["format"] == "ascii":
        skip = sum(e[1] for e in hdr["elements"][:vi])
        text = data[offset:].decode("ascii", "replace")
        try:
            table = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2, skiprows=skip,
                               max_rows=n, comments=None)
        except ValueError as e:
            raise _bad(name, code="err_ply_ascii", params={"detail": plain_detail(e)}) from None
        if table.shape != (n, len(props)):
            raise _bad(name, code="err_ply_ascii_count",
                       params={"n": f"{n:,}", "cols": str(len(props)),
                               "lines": f"{table.shape[0]:,}",
                               "values": str(table.shape[1] if table.ndim == 2 else 0)},
                       hint_code="hint_cut_short_plain")
        cols = {p: table[:, i].astype(t) for i, (p, t) in enumerate(props)}
    else:
        for ename, count, eprops in hdr["elements"][:vi]:
            if any(t is None for _, t in eprops):
                raise _bad(name, code="err_ply_list_first", params={"element": repr(ename)})
            offset += count * sum(np.dtype(t).itemsize for _, t in eprops)
        dt = np.dtype([(p, bo + t) for p, t in props])
        need, have = n * dt.itemsize, len(data) - offset
        if have < need:
            raise _bad(name, code="err_ply_truncated",
                       params={"n": f"{n:,}", "size": str(dt.itemsize), "expected": f"{need:,}",
                               "actual": f"{have:,}"},
                       hint_code="hint_cut_short", expected_bytes=need, actual_bytes=have)
        rec = np.frombuffer(data, dtype=dt, count=n, offset=offset)
        cols = {p: rec[p] for p in pnames}
    for axis in "xyz":
        if not np.issubdtype(cols[axis].dtype, np.floating):
            raise _bad(name, code="err_ply_axis_type", params={"axis": repr(axis)})
    xyz = np.stack([cols["x"], cols["y"], cols["z"]], axis=-1).reshape(h, w, 3)
    intensity = next((cols[p].reshape(h, w) for p in INTENSITY_NAMES if p in cols), None)
    image = None
    if all(c in cols for c in ("red", "green", "blue")):
        image = np.stack([cols["blue"], cols["green"], cols["red"]], axis=-1).reshape(h, w, 3)
        image = image.astype(np.uint8) if image.dtype.itemsize == 1 else image.astype(np.uint16)
    return finish_cloud(xyz, name=name, fmt=f"ply-{hdr['format']}", units=units,
                        intensity=intensity, image=image, fields=tuple(pnames),
                        image_shape=image_shape)


def write_ply(
    xyz: np.ndarray,
    *,
    intensity: np.ndarray | None = None,
    fmt: str = "binary_little_endian",
    size_lines: str | None = "obj_info",
) -> bytes:
    """PLY bytes of an organized cloud (row-major vertices, float x y z [intensity]).

    ``size_lines`` = "obj_info" | "comment" writes ``<kind> width W`` / ``<kind> height H``;
    None writes no size (the reader then needs ``image_shape``).
    """
    if fmt not in _FORMATS:
        raise InvalidInputError(message_code="err_format_unsupported",
                                params={"what": "PLY format", "value": repr(fmt)},
                                hint_code="hint_use_one_of",
                                hint_params={"choices": "ascii, binary_little_endian, "
                                                        "binary_big_endian"})
    xyz = np.asarray(xyz, np.float32)
    h, w = xyz.shape[:2]
    n = h * w
    cols = [("x", xyz[..., 0]), ("y", xyz[..., 1]), ("z", xyz[..., 2])]
    if intensity is not None:
        cols.append(("intensity", np.asarray(intensity, np.float32)))
    head = ["ply", f"format {fmt} 1.0", "comment written by gantrycal"]
    if size_lines:
        head += [f"{size_lines} width {w}", f"{size_lines} height {h}"]
    head.append(f"element vertex {n}")
    head += [f"property float {c}" for c, _ in cols]
    head.append("end_header")
    header = ("\n".join(head) + "\n").encode("ascii")
    table = np.stack([c.reshape(n) for _, c in cols], axis=1)
    if fmt == "ascii":
        buf = io.StringIO()
        np.savetxt(buf, table, fmt="%.9g", delimiter=" ")
        return header + buf.getvalue().encode("ascii")
    return header + table.astype(_FORMATS[fmt] + "f4").tobytes()
