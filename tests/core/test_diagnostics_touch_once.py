"""One bad touch is one finding: the solve's touch_outlier (weight, retouch action), not also
the board-geometry touch check beside it (sample_sessions/gross_touch: D is 1 mm off along +Y).
"""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import pytest

from calib_core.formats import read_bundle
from calib_core.jsonable import jsonable
from calib_core.outcome import stored_outcome
from calib_core.pipeline import calibrate
from calib_core.report import build_report_html

GROSS = Path(__file__).resolve().parents[2] / "sample_sessions" / "gross_touch"


@pytest.fixture(scope="module")
def solved():
    session = read_bundle(GROSS)
    return session, calibrate(session)


def _findings_naming(outcome, corner: str) -> list[str]:
    """Codes of every listed finding that names ``corner`` (solve diagnostics + touch checks)."""
    said = [d.extra.get("message_code", d.code) for d in outcome.result.diagnostics
            if d.extra.get("corner") == corner]
    return said + [c["code"] for c in outcome.touch_check_findings() if c["corner"] == corner]


def test_the_d_outlier_is_one_finding_with_its_fix(solved):
    _, outcome = solved
    assert _findings_naming(outcome, "D") == ["touch_outlier_axis"]
    (d,) = [d for d in outcome.result.diagnostics if d.code == "touch_outlier"]
    assert d.extra["action"] == "retouch:D" and "touch D again" in d.message
    # the touch check still says D is off (the report's "vs board" column), marked as said
    (chk,) = [c for c in outcome.touch_checks if not c["ok"]]
    assert chk["corner"] == "D" and chk["reported_as"] == "touch_outlier"


def test_the_report_names_d_once_also_from_a_stored_record(solved):
    session, outcome = solved
    stored = json.loads(json.dumps(jsonable(outcome.to_dict())))
    for chk in stored["touch_checks"]:  # a record written before reported_as existed
        chk.pop("reported_as", None)
    for oc in (outcome, stored_outcome(stored, stored["verification"])):
        html = build_report_html(oc, session)
        diag = html[html.index("class='diag'"):]
        diag = diag[:diag.index("</ul>")]
        assert len(re.findall(r"corner D is", diag)) == 1, diag
        assert _findings_naming(oc, "D") == ["touch_outlier_axis"]


def test_a_touch_the_solve_does_not_flag_is_still_listed(solved):
    """Only a corner the solve names is dropped from the touch-check findings."""
    _, outcome = solved
    checks = [{**c, "ok": False} if c["corner"] == "A" else c for c in outcome.touch_checks]
    assert [c["corner"] for c in replace(outcome, touch_checks=checks).touch_check_findings()] \
        == ["A"]
