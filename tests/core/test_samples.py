"""The shipped sample sessions solve to the results sample_sessions/README.md states."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calib_core.formats import read_bundle
from calib_core.pipeline import calibrate
from calib_core.transforms import rotation_angle_deg

SAMPLES = Path(__file__).resolve().parents[2] / "sample_sessions"


def solved(name):
    session = read_bundle(SAMPLES / name)
    truth = json.loads((SAMPLES / name / "ground_truth.json").read_text())
    out = calibrate(session)
    X = np.array(truth["cam2tool"])
    return out, rotation_angle_deg(out.result.R, X[:3, :3]), np.linalg.norm(out.result.T - X[:3, 3])


def test_nominal():
    out, rot, t = solved("nominal")
    # README: 0.0096°, 0.083 mm, verification mean 0.040 / max 0.075 mm → PASS
    assert rot == pytest.approx(0.0096, abs=0.001) and t == pytest.approx(0.083, abs=0.005)
    assert out.verification.passed and out.verification.max_mm == pytest.approx(0.075, abs=0.005)


def test_gross_touch_names_d():
    out, rot, t = solved("gross_touch")
    d = next(r for r in out.result.touch_residuals if r.label == "D")
    assert d.weight < 0.05 and d.residual_mm[1] == pytest.approx(1.0, abs=0.05)
    assert t < 0.1 and out.verification.passed


def test_hard():
    out, rot, t = solved("hard")
    assert rot < 0.04 and t < 0.3 and out.verification is None
