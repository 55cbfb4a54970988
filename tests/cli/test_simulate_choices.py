"""cli/simulate.py: ``--plan`` takes the core's station plans (calib_core.plan.PlanKind)."""

from __future__ import annotations

from typing import get_args

from calib_core.plan import PLANS, PlanKind
from cli.main import build_parser


def test_simulate_plan_choices_are_the_core_literal():
    sub = next(a for a in build_parser()._actions if a.dest == "command" or hasattr(a, "choices")
               and isinstance(a.choices, dict) and "simulate" in a.choices)
    parser = sub.choices["simulate"]
    plan = next(a for a in parser._actions if a.dest == "plan")
    assert plan.choices is PLANS and set(PLANS) == set(get_args(PlanKind))
    assert plan.default in PLANS
