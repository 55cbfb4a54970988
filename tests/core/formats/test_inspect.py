"""inspect_file and ``gantrycal inspect`` (cli/inspect.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calib_core.errors import InvalidInputError
from calib_core.formats import write_bundle, write_npy
from calib_core.formats.images import encode_png
from calib_core.formats.inspect import inspect_file
from calib_core.formats.pcd import write_pcd
from calib_core.formats.tiff import write_tiff_depth
from cli.main import main

from .conftest import synthetic_cloud, synthetic_session


@pytest.fixture
def files(tmp_path):
    xyz = synthetic_cloud(np.random.default_rng(60))
    (tmp_path / "c.pcd").write_bytes(write_pcd(xyz / 1000, intensity=xyz[..., 2] * 0,
                                               data="binary"))
    (tmp_path / "c.npy").write_bytes(write_npy(xyz))
    (tmp_path / "i.png").write_bytes(encode_png(np.zeros((30, 40), np.uint16)))
    (tmp_path / "d.tif").write_bytes(write_tiff_depth(np.full((30, 40), 0.8, np.float32)))
    (tmp_path / "cam.json").write_text(json.dumps({"fx": 500, "fy": 500, "cx": 20, "cy": 15}))
    (tmp_path / "bad.pcd").write_bytes(b"VERSION 0.7\n")
    (tmp_path / "x.obj").write_bytes(b"v 1 2 3\n")
    write_bundle(synthetic_session(0), tmp_path / "b.zip")
    return tmp_path


def test_inspect_cloud_units_detected(files):
    info = inspect_file(files / "c.pcd")
    assert info["format"] == "pcd-binary" and info["size"] == "40×30"
    assert info["units_detected"] == "m" and info["units_read_as"] == "m"
    assert 590 < info["depth_range_mm"][0] < info["depth_range_mm"][1] < 630
    assert info["fields"] == ["x", "y", "z", "intensity"] and 0.85 < info["valid_fraction"] < 0.95
    with pytest.raises(InvalidInputError, match="suggests metres"):
        inspect_file(files / "c.pcd", units="mm")
    assert inspect_file(files / "c.npy")["units_read_as"] == "mm"


def test_inspect_depth_image_bundle(files):
    d = inspect_file(files / "d.tif")
    assert d["kind"] == "depth map" and d["units_detected"] == "m"
    d = inspect_file(files / "d.tif", intrinsics=files / "cam.json", units="m")
    assert d["kind"] == "cloud" and d["depth_range_mm"] == [800.0, 800.0]
    i = inspect_file(files / "i.png")
    assert (i["kind"], i["dtype"], i["channels"]) == ("image", "uint16", 1)
    b = inspect_file(files / "b.zip")
    assert b["kind"] == "bundle" and [s["name"] for s in b["stations"]] == ["P0", "P1", "P2"]


def test_inspect_command(files, capsys):
    assert main(["inspect", str(files / "c.pcd")]) == 0
    out = capsys.readouterr().out
    assert "size (W×H)      40×30" in out and "units detected  m" in out
    assert main(["inspect", str(files / "c.npy"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["format"] == "npy"
    assert main(["inspect", str(files / "b.zip")]) == 0
    assert "P0 40×30" in capsys.readouterr().out
    for bad, msg in (("bad.pcd", "no DATA line"), ("x.obj", "unknown file type '.obj'"),
                     ("absent.npy", "file not found")):
        assert main(["inspect", str(files / bad)]) == 1
        assert msg in capsys.readouterr().err
