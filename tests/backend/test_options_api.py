"""GET /options: the choices and defaults the wizard offers, from the core Literals (issue 13).

The method, lift and plan values are the ``Literal`` types of calib_core (solve.Method,
lift.LiftMethod, plan.PlanKind), the default first; the display names are catalog texts in
the asked language; the on/off options are SolveOptions' bool fields; the same Literals are what
the request models accept.
"""

from __future__ import annotations

from typing import get_args

from backend.models import SessionIn, SolveIn
from calib_core import catalog
from calib_core.exports import EXPORT_FORMATS, RIGID_ONLY_FORMATS, ExportFormat
from calib_core.lift import LiftMethod
from calib_core.options import SolveOptions
from calib_core.plan import PlanKind
from calib_core.solve import Method
from calib_core.verify import DEFAULT_TOLERANCE_MM

from .conftest import API

LITERALS = {"method": Method, "lift": LiftMethod, "plan": PlanKind}


def test_options_are_the_core_literals_with_catalog_labels(upload_client):
    for lang in ("en", "zh-CN"):
        r = upload_client.get(f"{API}/options", params={"lang": lang})
        assert r.status_code == 200
        body = r.json()
        assert body["lang"] == lang and body["tolerance_mm"] == DEFAULT_TOLERANCE_MM
        assert set(body["choices"]) == set(LITERALS)
        for name, literal in LITERALS.items():
            got = body["choices"][name]
            assert [c["value"] for c in got["choices"]] == list(get_args(literal))
            assert got["default"] == get_args(literal)[0]
            for c in got["choices"]:
                assert c["label"] == catalog.render(c["label_code"], lang=lang)
                assert c["label_code"] == f"choice_{name}_{c['value']}"
        flags = {f["name"]: f for f in body["flags"]}
        assert set(flags) == {"correct_sensor_scale", "correct_axes", "fit_board"}
        for name, f in flags.items():
            assert f["default"] is getattr(SolveOptions(), name) is False
            assert f["label"] == catalog.render(f["label_code"], lang=lang)
    assert body["export_formats"] == list(get_args(ExportFormat)) == list(EXPORT_FORMATS)
    assert body["rigid_only_formats"] == list(RIGID_ONLY_FORMATS)
    zh = upload_client.get(f"{API}/options", params={"lang": "zh"}).json()
    assert zh["lang"] == "zh-CN"
    assert zh["choices"]["method"]["choices"][0]["label"] == "最小二乘（推荐）"


def test_the_request_models_take_the_same_values_and_openapi_documents_the_answer(
        upload_client):
    for model, names in ((SessionIn, ("method", "lift", "plan")), (SolveIn, ("method", "lift"))):
        props = model.model_json_schema()["properties"]
        for name in names:
            enum = [x for x in props[name]["anyOf"] if "enum" in x][0]["enum"]
            assert enum == list(get_args(LITERALS[name])), (model, name)
    assert {f for f in SolveIn.model_fields if f not in ("method", "lift")} == {
        f["name"] for f in upload_client.get(f"{API}/options").json()["flags"]}
    spec = upload_client.get("/openapi.json").json()
    op = spec["paths"][f"{API}/options"]["get"]
    ref = op["responses"]["200"]["content"]["application/json"]["schema"]["$ref"]
    assert ref.endswith("/OptionsOut")
    assert "choices" in spec["components"]["schemas"]["OptionsOut"]["properties"]
