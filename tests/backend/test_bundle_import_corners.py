"""A bundle the wizard cannot import because corners are missing is refused up front (422 with
what is missing and where), not by a misleading 409 halfway through, and leaves nothing."""

from __future__ import annotations

from dataclasses import replace

import pytest

from calib_core.formats import bundle_to_zip_bytes

from .conftest import API


@pytest.mark.parametrize("phase", ["calibration", "verification"])
def test_a_bundle_without_all_four_corners_is_refused_before_anything_is_stored(
        client, sim_files, phase):
    s = sim_files.session
    if phase == "calibration":
        s = replace(s, touches=s.touches[:2])
    else:
        s = replace(s, verification_touches=s.verification_touches[1:])
    r = client.post(f"{API}/bundles", params={"filename": "cell7.zip"},
                    content=bundle_to_zip_bytes(s), headers={"content-type": "application/zip"})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["message_code"] == "bundle_import_corners"
    if phase == "calibration":
        assert body["params"] == {"field": "calibration.touches", "have": "A, B",
                                  "missing": "C, D"}
    else:
        assert body["params"]["field"] == "verification.touches"
        assert body["params"]["missing"] == "A"
    assert "gantrycal solve" in body["hint"]
    assert client.get(f"{API}/sessions").json() == []
