"""PLY reader and writer: round trips, the organization rule, validation branches."""

from __future__ import annotations

import numpy as np
import pytest

from calib_core.errors import InvalidInputError, TooLargeError
from calib_core.formats import load_cloud
from calib_core.formats.ply import write_ply

from .conftest import synthetic_cloud

FMTS = ["ascii", "binary_little_endian", "binary_big_endian"]


@pytest.fixture
def xyz():
    return synthetic_cloud(np.random.default_rng(40))


@pytest.mark.parametrize("fmt", FMTS)
@pytest.mark.parametrize("size_lines", ["obj_info", "comment"])
def test_roundtrip_bit_identical(xyz, fmt, size_lines):
    gray = np.random.default_rng(1).integers(0, 256, xyz.shape[:2]).astype(np.float32)
    c = load_cloud(write_ply(xyz, intensity=gray, fmt=fmt, size_lines=size_lines), name="c.ply")
    assert c.format == f"ply-{fmt}" and c.shape == (30, 40)
    assert c.xyz.tobytes() == xyz.tobytes() and np.array_equal(c.intensity, gray)


@pytest.mark.parametrize("fmt", FMTS)
def test_organized_by_image_shape(xyz, fmt):
    data = write_ply(xyz, fmt=fmt, size_lines=None)
    c = load_cloud(data, name="c.ply", image_shape=(30, 40))
    assert c.xyz.tobytes() == xyz.tobytes()
    with pytest.raises(InvalidInputError,
                       match=r"cannot organize 1,200 vertices: the PLY header gives no image "
                             r"size.*obj_info width W"):
        load_cloud(data, name="c.ply")
    with pytest.raises(InvalidInputError, match=r"1,200 vertices, which cannot be organized as "
                                                r"the image's 41×30 \(W×H\) = 1,230"):
        load_cloud(data, name="c.ply", image_shape=(30, 41))


def test_header_size_vs_image_and_count(xyz):
    data = write_ply(xyz)
    with pytest.raises(InvalidInputError, match=r"the cloud is 40×30 but the image is 30×40"):
        load_cloud(data, name="c.ply", image_shape=(40, 30))
    bad = data.replace(b"obj_info width 40", b"obj_info width 41")
    with pytest.raises(InvalidInputError, match=r"header says 41×30 \(W×H\) = 1,230 points but "
                                                r"the file has 1,200 vertices"):
        load_cloud(bad, name="c.ply")


def _ply(body_props: str, n: int, data: bytes, fmt="binary_little_endian", pre="",
         post="") -> bytes:
    head = (f"ply\nformat {fmt} 1.0\nobj_info width {n}\nobj_info height 1\n{pre}"
            f"element vertex {n}\n{body_props}{post}end_header\n")
    return head.encode() + data


def test_other_elements_colours_and_doubles():
    rng = np.random.default_rng(5)
    pts = rng.normal(500, 10, (2, 3)).astype(">f8")
    rgb = np.array([[10, 20, 30], [40, 50, 60]], np.uint8)
    rec = np.zeros(2, dtype=[("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("red", "u1"),
                             ("green", "u1"), ("blue", "u1")])
    for i, k in enumerate("xyz"):
        rec[k] = pts[:, i]
    for i, k in enumerate(("red", "green", "blue")):
        rec[k] = rgb[:, i]
    props = ("property double x\nproperty double y\nproperty double z\n"
             "property uchar red\nproperty uchar green\nproperty uchar blue\n")
    pre = "element camera 1\nproperty float a\nproperty int b\n"
    post = "element face 1\nproperty list uchar int vertex_indices\n"
    data = _ply(props, 2, b"\0" * 8 + rec.tobytes() + b"\x03\0\0\0\0", "binary_big_endian",
                pre=pre, post=post)
    data = data.replace(b"obj_info height 1", b"obj_info height 1").replace(
        b"obj_info width 2\nobj_info height 1", b"comment width: 1\ncomment height = 2")
    c = load_cloud(data, name="c.ply")
    assert c.shape == (2, 1)
    assert np.allclose(c.xyz.reshape(2, 3), pts)
    assert c.image.reshape(2, 3).tolist() == [[30, 20, 10], [60, 50, 40]]
    # ascii with an element before the vertices and faces after them
    text = ("ply\nformat ascii 1.0\ncomment width 2\ncomment height 1\nelement camera 1\n"
            "property float a\nelement vertex 2\nproperty float x\nproperty float y\n"
            "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
            "end_header\n7\n1 2 500\nnan nan nan\n3 0 1 2\n")
    c = load_cloud(text.encode(), name="a.ply")
    assert c.xyz[0, 0].tolist() == [1, 2, 500] and np.isnan(c.xyz[0, 1]).all()


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"PLY\n", "does not start with 'ply'"),
        (b"ply\nformat ascii 1.0\n", "no end_header"),
        (b"ply\nformat binary_middle_endian 1.0\nend_header\n", "unsupported PLY format line"),
        (b"ply\nelement vertex 1\nproperty float x\nend_header\n", "has no format line"),
        (b"ply\nformat ascii 1.0\nelement vertex x\nend_header\n", "malformed element line"),
        (b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "before any element"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n",
         "unsupported property line"),
        (b"ply\nformat ascii 1.0\nelement face 1\nend_header\n", "no vertex element"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
         b"end_header\n", "no 'z' property"),
        (_ply("property float x\nproperty float y\nproperty float z\n"
              "property list uchar int idx\n", 1, b""), "list property"),
        (_ply("property int x\nproperty int y\nproperty int z\n", 1, b"\1\0\0\0" * 3),
         "'x' must be float or double"),
        (_ply("property float x\nproperty float y\nproperty float z\n", 2, b"\0" * 20),
         r"truncated — the header promises 2 vertices × 12 bytes = 24 bytes, but the file has 20"),
        (_ply("property float x\nproperty float y\nproperty float z\n", 2, b"1 2 3\n", "ascii"),
         r"promises 2 vertices of 3 values, but the file has 1 lines"),
        (_ply("property float x\nproperty float y\nproperty float z\n", 2, b"1 2 3\n1 2\n",
              "ascii"), "malformed ascii vertex data"),
        (_ply("property float x\nproperty float y\nproperty float z\n", 1, b"\0" * 12,
              pre="element cam 1\nproperty list uchar int a\n"), "precedes the vertices"),
    ],
)
def test_errors(data, match):
    with pytest.raises(InvalidInputError, match=match):
        load_cloud(data, name="e.ply")


def test_huge_vertex_count_refused():
    data = _ply("property float x\nproperty float y\nproperty float z\n", 10**11, b"")
    with pytest.raises(TooLargeError, match="more than the limit"):
        load_cloud(data, name="huge.ply")
    with pytest.raises(InvalidInputError, match="PLY format 'ascii2'"):
        write_ply(np.zeros((2, 2, 3)), fmt="ascii2")
