"""A bundle's camera block (intrinsics for depth maps) survives read → write → read."""

from __future__ import annotations

import json

import numpy as np
import tifffile

from calib_core.formats import read_bundle, write_bundle
from calib_core.simulate import simulate_session


def test_camera_block_round_trips(tmp_path):
    session, _ = simulate_session(2, verification=False)
    folder = tmp_path / "b"
    write_bundle(session, folder)
    doc = json.loads((folder / "session.json").read_text())
    cam = {"fx": 1400.0, "fy": 1400.0, "cx": 363.5, "cy": 271.5, "distortion": [0, 0, 0, 0, 0]}
    doc["camera"] = cam
    # station P0 as a depth map in metres + the bundle-level intrinsics
    z = session.stations[0].cloud[..., 2] / 1000.0
    tifffile.imwrite(folder / "cal" / "P0_depth.tiff", np.nan_to_num(z, nan=0.0).astype("f4"))
    doc["calibration"]["stations"][0]["cloud"] = "cal/P0_depth.tiff"
    doc["calibration"]["stations"][0]["units"] = "m"
    (folder / "session.json").write_text(json.dumps(doc))
    s1 = read_bundle(folder)
    assert s1.meta["camera"] == cam
    assert np.nanmax(np.abs(s1.stations[0].cloud - session.stations[0].cloud)) < 1e-3
    write_bundle(s1, tmp_path / "c")
    doc2 = json.loads((tmp_path / "c" / "session.json").read_text())
    assert doc2["camera"] == cam and "camera" not in doc2["meta"]
    assert read_bundle(tmp_path / "c").meta["camera"] == cam
