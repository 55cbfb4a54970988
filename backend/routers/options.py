"""The choices and defaults a client offers (method, lift, plan, the solve's on/off options),
derived from the core ``Literal`` types (calib_core.options) with catalog display names."""

from __future__ import annotations

from fastapi import APIRouter, Query
from pydantic import BaseModel, Field

from calib_core import catalog
from calib_core.board import CORNER_NAMES, Board
from calib_core.exports import EXPORT_FORMATS, RIGID_ONLY_FORMATS
from calib_core.options import (
    CHOICES,
    DEFAULT_TOLERANCE_MM,
    FLAGS,
    SolveOptions,
    choice_label_code,
    flag_label_code,
)
from calib_core.plan import DEFAULT_STEP_MM, PAPER_STATIONS
from calib_core.verify import VERIFICATION_STATIONS

from ..workflow import STEPS

router = APIRouter(tags=["options"])


class ChoiceOut(BaseModel):
    value: str = Field(description="what the API, the CLI flag and the store take")
    label_code: str = Field(description="catalog code of the display name (GET /catalog/{lang})")
    label: str = Field(description="the display name in the asked language")


class ChoiceSetOut(BaseModel):
    default: str = Field(description="the value a session or solve takes when none is given")
    choices: list[ChoiceOut] = Field(description="every allowed value, the default first")


class FlagOut(BaseModel):
    name: str = Field(description="the POST /solve field")
    default: bool
    label_code: str
    label: str


class OptionsOut(BaseModel):
    """What a client offers; the wizard builds its buttons from it."""

    lang: str = Field(description="the language of the labels (en, zh-CN)")
    choices: dict[str, ChoiceSetOut] = Field(
        description="method, lift (POST /sessions, POST /solve), plan (POST /sessions)")
    flags: list[FlagOut] = Field(description="the solve's on/off options (POST /solve)")
    tolerance_mm: float = Field(description="the default verification tolerance, mm")
    export_formats: list[str] = Field(description="GET /sessions/{id}/export?format=")
    rigid_only_formats: list[str] = Field(
        description="the formats that refuse a solve with corrections (affine map)")
    corners: list[str] = Field(description="the board corners touched, in order (calib_core.board)")
    required_stations: list[str] = Field(
        description="the calibration stations a solve needs: P0, PX (moved along base X), PY")
    verification_stations: list[str] = Field(
        description="the verification stations a session normally captures")
    suggested_move_mm: float = Field(description="the paper's PX/PY move from P0, mm")
    steps: list[str] = Field(
        description="the wizard's steps in order (status per session: GET /sessions/{id} steps)")
    board: dict = Field(description="the board a session takes when none is given and no "
                        "simulated rig names one (calib_core.board.Board())")


def _label(code: str, lang: str) -> str:
    return catalog.render(code, lang=lang)


@router.get("/options", response_model=OptionsOut)
def options(lang: str = Query("en", description="en or zh-CN (others: en)")) -> OptionsOut:
    """The method, lift and plan choices and the solve's on/off options, with their defaults."""
    lang = catalog.normalize_lang(lang)
    flag_defaults = SolveOptions()
    return OptionsOut(
        lang=lang,
        choices={name: ChoiceSetOut(default=values[0], choices=[
            ChoiceOut(value=v, label_code=choice_label_code(name, v),
                      label=_label(choice_label_code(name, v), lang)) for v in values])
            for name, values in CHOICES.items()},
        flags=[FlagOut(name=f, default=getattr(flag_defaults, f), label_code=flag_label_code(f),
                       label=_label(flag_label_code(f), lang)) for f in FLAGS],
        tolerance_mm=DEFAULT_TOLERANCE_MM,
        export_formats=list(EXPORT_FORMATS), rigid_only_formats=list(RIGID_ONLY_FORMATS),
        corners=list(CORNER_NAMES), required_stations=list(PAPER_STATIONS),
        verification_stations=list(VERIFICATION_STATIONS), suggested_move_mm=DEFAULT_STEP_MM,
        steps=list(STEPS), board=Board().to_dict(),
    )
