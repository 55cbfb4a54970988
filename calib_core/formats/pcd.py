"""PCL ``.pcd`` v0.7 clouds: ``DATA ascii``, ``binary``, ``binary_compressed`` (LZF); reader
and writer.

Layout as PCL writes it. ``binary`` is point-major (one packed record per point);
``binary_compressed`` is ``uint32 compressed size``, ``uint32 uncompressed size``, then LZF
data that decompresses to *field-major* arrays (all x, then all y, …). Any extra fields
(rgb/rgba, intensity, normals, curvature, multi-COUNT descriptors) are parsed and skipped;
``intensity`` is kept, ``rgb``/``rgba`` become a BGR image.

``VIEWPOINT`` (sensor pose) is parsed into ``CloudData.meta["viewpoint"]`` and otherwise
ignored: gantrycal requires clouds in the camera frame, as the camera exported them.
Only organized clouds (HEIGHT > 1, one point per image pixel) are accepted: an image centre
(u, v) is lifted to 3-D by looking up ``cloud[v, u]``, which an unorganized list of points
cannot answer.
"""

from __future__ import annotations

import io
import struct

import lzf
import numpy as np

from ..errors import InvalidInputError
from ._io import plain_detail
from .cloud import CloudData, finish_cloud
from .limits import MAX_HEADER_BYTES, check_pixels

_TYPES = {
    ("F", 4): "<f4", ("F", 8): "<f8",
    ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8",
    ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8",
}
INTENSITY_NAMES = ("intensity", "i", "gray", "grey")


def _bad(name: str, what: str | None = None, hint: str = "", *, code: str | None = None,
         params: dict | None = None, hint_code: str | None = None, **fields) -> InvalidInputError:
    """``code``/``params``/``hint_code``: the sentence codes (calib_core/catalog/), rendered from
    the catalog; ``what``/``hint`` only for a message without a code yet."""
    return InvalidInputError(None if code else f"{name}: {what}",
                             hint=hint or ("export the cloud again from the "
                             "camera software as PCD v0.7 (organized)"), file=name,
                             message_code=code, params={"name": name, **(params or {})},
                             hint_code=hint_code
                             or (None if hint else "hint_pcd_export"), **fields)


def parse_header(data: bytes, *, name: str) -> tuple[dict, int]:
    """Parse a PCD header; returns ``(header, offset of the first data byte)``.

    ``header`` has ``fields, size, type, count, width, height, points, viewpoint, data``.
    """
    pos, hdr = 0, {}
    while True:
        end = data.find(b"\n", pos, MAX_HEADER_BYTES)
        if end < 0:
            raise _bad(name, code="err_pcd_not_pcd",
                       params={"n": f"{min(len(data), MAX_HEADER_BYTES):,}"})
        line = data[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, _, rest = line.partition(" ")
        key = key.upper()
        hdr[key] = rest.split()
        if key == "DATA":
            break
    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT"):
        if key not in hdr and not (key == "FIELDS" and "COLUMNS" in hdr):
            raise _bad(name, code="err_pcd_no_line",
                       params={"key": key})
    fields = hdr.get("FIELDS", hdr.get("COLUMNS"))
    n = len(fields)
    count = hdr.get("COUNT", ["1"] * n)
    for key, vals in (("SIZE", hdr["SIZE"]), ("TYPE", hdr["TYPE"]), ("COUNT", count)):
        if len(vals) != n:
            raise _bad(name, code="err_pcd_field_count",
                       params={"n": str(n), "count": str(len(vals)), "key": key})
    try:
        size = [int(v) for v in hdr["SIZE"]]
        count = [int(v) for v in count]
        width, height = int(hdr["WIDTH"][0]), int(hdr["HEIGHT"][0])
        points = int(hdr["POINTS"][0]) if "POINTS" in hdr else width * height
        viewpoint = [float(v) for v in hdr.get("VIEWPOINT", [0, 0, 0, 1, 0, 0, 0])]
    except (ValueError, IndexError) as e:
        raise _bad(name, code="err_pcd_header_malformed",
                   params={"detail": plain_detail(e)}) from None
    types = [t.upper() for t in hdr["TYPE"]]
    for f, s, t, c in zip(fields, size, types, count, strict=True):
        if (t, s) not in _TYPES or not 1 <= c <= MAX_FIELD_COUNT:
            raise _bad(name, code="err_pcd_field_type",
                       params={"field": repr(f), "type": t, "size": str(s), "count": str(c)},
                       hint_code="hint_pcd_types")
    if width < 1 or height < 1:
        raise _bad(name, code="err_pcd_empty", params={"w": str(width), "h": str(height)})
    check_pixels(width, height, name=name)
    if points != width * height:
        raise _bad(name, code="err_pcd_points", params={"n": str(points), "w": str(width),
                                                  "h": str(height)})
    kind = (hdr["DATA"] or [""])[0].lower()
    if kind not in ("ascii", "binary", "binary_compressed"):
        raise _bad(name, code="err_pcd_data_kind", params={"kind": repr(kind)},
                   hint_code="hint_pcd_data_kinds")
    return {"fields": fields, "size": size, "type": types, "count": count, "width": width,
            "height": height, "points": points, "viewpoint": viewpoint, "data": kind}, pos


#: largest COUNT of one field (PCL's widest descriptors, VFH, have 308)
MAX_FIELD_COUNT = 4096


def _dtype(hdr: dict) -> np.dtype:
    names, seen = [], {}
    for f in hdr["fields"]:
        k = seen.get(f, 0)
        seen[f] = k + 1
        names.append(f if k == 0 else f"{f}_{k}")  # PCL pads with repeated "_" fields
    return np.dtype([
        (nm, _TYPES[(t, s)], (c,)) if c > 1 else (nm, _TYPES[(t, s)])
        for nm, s, t, c in zip(names, hdr["size"], hdr["type"], hdr["count"], strict=True)
    ])


def _decode(data: bytes, offset: int, hdr: dict, dt: np.dtype, name: str) -> dict:
    """Field name → array of shape (points,) or (points, count)."""
    n = hdr["points"]
    kind = hdr["data"]
    if kind == "binary":
        need = n * dt.itemsize
        have = len(data) - offset
        if have < need:
            raise _bad(name, code="err_pcd_truncated",
                       params={"w": str(hdr["width"]), "h": str(hdr["height"]),
                               "size": str(dt.itemsize), "expected": f"{need:,}",
                               "actual": f"{have:,}"},
                       hint_code="hint_cut_short", expected_bytes=need, actual_bytes=have)
        rec = np.frombuffer(data, dtype=dt, count=n, offset=offset)
        return {f: rec[f] for f in dt.names}
    if kind == "binary_compressed":
        if len(data) - offset < 8:
            raise _bad(name, code="err_pcd_truncated_sizes")
        csize, usize = struct.unpack_from("<II", data, offset)
        need = n * dt.itemsize
        if usize != need:
            raise _bad(name, code="err_pcd_lzf_size",
                       params={"n": f"{usize:,}", "w": str(hdr["width"]), "h": str(hdr["height"]),
                               "item": str(dt.itemsize), "need": f"{need:,}"},
                       expected_bytes=need, actual_bytes=usize)
        have = len(data) - offset - 8
        if csize > have:
            raise _bad(name, code="err_pcd_truncated_block",
                       params={"expected": f"{csize:,}", "actual": f"{have:,}"},
                       hint_code="hint_cut_short", expected_bytes=csize, actual_bytes=have)
        if usize > 100 * csize + 64:  # LZF expands at most ~88×: refuse before allocating
            raise _bad(name, code="err_pcd_lzf_truncated",
                       params={"csize": f"{csize:,}", "n": f"{usize:,}"},
                       expected_bytes=need, actual_bytes=csize)
        try:
            raw = lzf.decompress(data[offset + 8 : offset + 8 + csize], usize) if csize else b""
        except ValueError:
            raw = None
        if raw is None or len(raw) != usize:
            raise _bad(name, code="err_pcd_lzf_corrupt", params={"n": f"{usize:,}"})
        out, pos = {}, 0
        for f in dt.names:
            base, shape = dt.fields[f][0].base, dt.fields[f][0].shape
            k = int(np.prod(shape)) if shape else 1
            a = np.frombuffer(raw, dtype=base, count=n * k, offset=pos)
            out[f] = a.reshape(n, k) if shape else a
            pos += n * k * base.itemsize
        return out
    # ascii: one line per point, COUNT values per field
    text = data[offset:].decode("ascii", "replace")
    ncols = sum(hdr["count"])
    try:
        table = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2, comments=None)
    except ValueError as e:
        raise _bad(name, code="err_pcd_ascii", params={"detail": plain_detail(e)},
                   hint_code="hint_pcd_ascii", hint_params={"n": str(ncols)}) from None
    if table.size == 0:
        table = table.reshape(0, ncols)
    if table.shape[1] != ncols or table.shape[0] != n:
        raise _bad(name, code="err_pcd_ascii_count",
                   params={"w": str(hdr["width"]), "h": str(hdr["height"]), "n": f"{n:,}",
                           "cols": str(ncols), "lines": f"{table.shape[0]:,}",
                           "values": str(table.shape[1])},
                   hint_code="hint_cut_short_header", expected_points=n,
                   actual_points=int(table.shape[0]))
    out, col = {}, 0
    for f in dt.names:
        base, shape = dt.fields[f][0].base, dt.fields[f][0].shape
        k = int(np.prod(shape)) if shape else 1
        block = table[:, col : col + k]
        out[f] = block.astype(base) if shape else block[:, 0].astype(base)
        col += k
    return out


def _rgb_image(v: np.ndarray, h: int, w: int) -> np.ndarray:
    packed = np.ascontiguousarray(v).view(np.uint32).reshape(h, w)
    # PCL packs 0x00RRGGBB (rgba: 0xAARRGGBB); OpenCV order is B, G, R
    return np.stack([packed & 255, (packed >> 8) & 255, (packed >> 16) & 255],
                    axis=2).astype(np.uint8)


def read_pcd(data: bytes, *, name: str, units: str = "mm", image_shape=None) -> CloudData:
    """Organized PCD → :class:`CloudData` (see the module docstring).

    Raises
    ------
    InvalidInputError
        Malformed/truncated file, missing x/y/z, unorganized cloud (HEIGHT 1), wrong units.
    TooLargeError
        WIDTH × HEIGHT over the pixel limit (before anything is allocated).
    """
    hdr, offset = parse_header(data, name=name)
    fields = tuple(hdr["fields"])
    for axis in ("x", "y", "z"):
        if axis not in fields:
            raise _bad(name, code="err_pcd_no_axis", params={"axis": repr(axis),
                                                       "fields": " ".join(fields)},
                       hint_code="hint_pcd_xyz")
        i = fields.index(axis)
        if hdr["count"][i] != 1 or hdr["type"][i] != "F":
            raise _bad(name, code="err_pcd_axis_type", params={"axis": repr(axis)})
    w, h = hdr["width"], hdr["height"]
    if h == 1:
        raise _bad(
            name,
            code="err_pcd_unorganized", params={"w": str(w)}, hint_code="hint_pcd_organized",
            width=w, height=h,
        )
    dt = _dtype(hdr)
    cols = _decode(data, offset, hdr, dt, name)
    xyz = np.stack([cols["x"], cols["y"], cols["z"]], axis=-1).reshape(h, w, 3)
    intensity = next((cols[f].reshape(h, w) for f in INTENSITY_NAMES if f in cols
                      and cols[f].ndim == 1), None)
    rgb = next((f for f in ("rgb", "rgba") if f in cols and cols[f].ndim == 1
                and cols[f].dtype.itemsize == 4), None)
    image = _rgb_image(cols[rgb], h, w) if rgb else None
    vp = hdr["viewpoint"]
    return finish_cloud(
        xyz, name=name, fmt=f"pcd-{hdr['data']}", units=units, intensity=intensity,
        image=image, fields=fields, image_shape=image_shape,
        meta={"viewpoint": vp, "viewpoint_identity": vp == [0, 0, 0, 1, 0, 0, 0]},
    )


# --------------------------------------------------------------------------- writer


def write_pcd(
    xyz: np.ndarray,
    *,
    intensity: np.ndarray | None = None,
    extra: dict[str, np.ndarray] | None = None,
    data: str = "binary_compressed",
    viewpoint=(0, 0, 0, 1, 0, 0, 0),
) -> bytes:
    """PCD v0.7 bytes of an organized cloud, laid out as PCL writes it.

    Parameters
    ----------
    xyz : (H, W, 3) float32, written as F 4.
    intensity : (H, W), optional; written as F 4 field ``intensity``.
    extra : name → (H, W) or (H, W, k) array, optional; further fields with the array's
        dtype (k > 1 → COUNT k), e.g. ``{"rgb": packed_uint32, "fpfh": (H, W, 33)}``.
    data : "ascii" | "binary" | "binary_compressed"
    """
    xyz = np.asarray(xyz, dtype=np.float32)
    h, w = xyz.shape[:2]
    n = h * w
    cols: list[tuple[str, np.ndarray]] = [("x", xyz[..., 0]), ("y", xyz[..., 1]),
                                          ("z", xyz[..., 2])]
    if intensity is not None:
        cols.append(("intensity", np.asarray(intensity, np.float32)))
    for k, v in (extra or {}).items():
        cols.append((k, np.asarray(v)))
    arrays = [(k, v.reshape(n, -1)) for k, v in cols]
    kinds = {"f": "F", "u": "U", "i": "I"}
    header = [
        "# .PCD v0.7 - Point Cloud Data file format",
        "VERSION 0.7",
        "FIELDS " + " ".join(k for k, _ in arrays),
        "SIZE " + " ".join(str(v.dtype.itemsize) for _, v in arrays),
        "TYPE " + " ".join(kinds[v.dtype.kind] for _, v in arrays),
        "COUNT " + " ".join(str(v.shape[1]) for _, v in arrays),
        f"WIDTH {w}",
        f"HEIGHT {h}",
        "VIEWPOINT " + " ".join(f"{float(v):g}" for v in viewpoint),
        f"POINTS {n}",
        f"DATA {data}",
    ]
    head = ("\n".join(header) + "\n").encode("ascii")
    if data == "binary_compressed":
        raw = b"".join(np.ascontiguousarray(v.astype(v.dtype.newbyteorder("<"))).tobytes(
            order="F") for _, v in arrays)
        comp = lzf.compress(raw, len(raw) + len(raw) // 16 + 64) if raw else b""
        return head + struct.pack("<II", len(comp), len(raw)) + comp
    dt = np.dtype([(k, v.dtype.newbyteorder("<"), (v.shape[1],)) if v.shape[1] > 1 else
                   (k, v.dtype.newbyteorder("<")) for k, v in arrays])
    if data == "binary":
        rec = np.empty(n, dtype=dt)
        for k, v in arrays:
            rec[k] = v if v.shape[1] > 1 else v[:, 0]
        return head + rec.tobytes()
    if data == "ascii":
        lines = io.StringIO()
        fmts = []
        for _, v in arrays:
            f = "%.9g" if v.dtype.kind == "f" else "%d"
            fmts.extend([f] * v.shape[1])
        table = np.concatenate([v.astype(np.float64) for _, v in arrays], axis=1)
        np.savetxt(lines, table, fmt=fmts, delimiter=" ")
        return head + lines.getvalue().encode("ascii")
    raise InvalidInputError(message_code="err_format_unsupported",
                            params={"what": "PCD DATA", "value": repr(data)},
                            hint_code="hint_use_one_of",
                            hint_params={"choices": "ascii, binary, binary_compressed"})
