"""The solve choices and the verification tolerance default are defined once (issue 13).

``calib_core.options`` derives the method and lift lists from the core ``Literal`` types; the
server answers them (and the 0.2 mm tolerance default of ``calib_core.verify``) at ``/health``,
where the wizard reads them; a session created without a tolerance stores that constant.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import get_args

import pytest

from backend.models import SessionIn, SolveIn
from calib_core.errors import InvalidInputError
from calib_core.lift import LiftMethod
from calib_core.options import LIFTS, METHODS
from calib_core.solve import Method
from calib_core.verify import DEFAULT_TOLERANCE_MM, MAX_TOLERANCE_MM, check_tolerance_mm

from .conftest import API, new_session

ROOT = Path(__file__).resolve().parents[2]


def test_choices_are_the_core_literals_everywhere():
    assert METHODS == get_args(Method) and LIFTS == get_args(LiftMethod)
    for model in (SessionIn, SolveIn):
        schema = model.model_json_schema()["properties"]
        assert [x for x in schema["method"]["anyOf"] if "enum" in x][0]["enum"] == list(METHODS)
        assert [x for x in schema["lift"]["anyOf"] if "enum" in x][0]["enum"] == list(LIFTS)


def test_health_serves_the_defaults_and_a_session_stores_them(upload_client):
    d = upload_client.get(f"{API}/health").json()["defaults"]
    assert d == {"tolerance_mm": DEFAULT_TOLERANCE_MM, "method": METHODS[0], "lift": LIFTS[0],
                 "methods": list(METHODS), "lifts": list(LIFTS)}
    setup = new_session(upload_client)["setup"]
    assert (setup["tolerance_mm"], setup["method"], setup["lift"]) == (
        DEFAULT_TOLERANCE_MM, METHODS[0], LIFTS[0])


def test_the_docs_state_the_default_the_code_has():
    text = (ROOT / "docs" / "conventions.md").read_text("utf-8")
    stated = re.search(r"tolerance \(default ([\d.]+) mm\)", text)
    assert stated and float(stated.group(1)) == DEFAULT_TOLERANCE_MM
    assert "0.2" not in (ROOT / "frontend" / "app.js").read_text("utf-8").split(
        '"setup.tolerance"')[1].split("\n")[0]  # the wizard's field: the server's default


@pytest.mark.parametrize("bad", [0, -1, 100.5, "x", float("nan"), None])
def test_the_one_tolerance_check(bad):
    assert check_tolerance_mm(DEFAULT_TOLERANCE_MM) == DEFAULT_TOLERANCE_MM
    assert check_tolerance_mm(MAX_TOLERANCE_MM) == MAX_TOLERANCE_MM
    with pytest.raises(InvalidInputError, match="more than 0 and at most 100 mm") as e:
        check_tolerance_mm(bad)
    assert e.value.fields["message_code"] == "err_tolerance_range"
