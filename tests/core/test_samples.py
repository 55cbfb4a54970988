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
    """Within the solver's own 1σ (3σ bound) and the shop-floor tolerance, not pinned figures.

    README (at the time of writing): 0.0045°, 0.019 mm, verification mean 0.038 / max 0.067 mm.
    The physical bounds: the error against ground truth within 3 × the stated 1σ (rotation
    1σ ≈ 0.016°, translation ≈ 0.12 mm, root-sum-square over the axes) — a better solver only
    shrinks it — and the verification within the session's 0.2 mm tolerance.
    """
    out, rot, t = solved("nominal")
    r = out.result
    assert rot <= 3 * float(np.linalg.norm(r.rotation_sigma_deg))
    assert t <= 3 * float(np.linalg.norm(r.translation_sigma_mm))
    assert 0.005 < float(np.linalg.norm(r.translation_sigma_mm)) < 0.5  # a real uncertainty
    assert out.verification.passed and out.verification.max_mm <= 0.2


def test_gross_touch_names_d():
    out, rot, t = solved("gross_touch")
    d = next(r for r in out.result.touch_residuals if r.label == "D")
    assert d.weight < 0.05 and d.residual_mm[1] == pytest.approx(1.0, abs=0.05)
    assert t < 0.1 and out.verification.passed


def test_hard():
    out, rot, t = solved("hard")
    assert rot < 0.04 and t < 0.3 and out.verification is None
