"""Request bodies (pydantic): they document the API in OpenAPI and refuse unknown fields."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    SerializationInfo,
    ValidationInfo,
)

from calib_core import values
from calib_core.board import Polarity
from calib_core.options import DEFAULT_TOLERANCE_MM, LiftMethod, Method, PlanKind
from calib_core.values import MAX_COORD_MM

#: a coordinate, mm: a real JSON number (not true/false, not "1"), finite, within ±10⁶ mm
Coord = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-MAX_COORD_MM,
                               le=MAX_COORD_MM)]
#: any other real number of a body (a JSON number, finite)
Number = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Count = Annotated[int, Field(strict=True)]
#: three coordinates, mm, as sent (camera points of /transform, a jog's delta)
Coords3 = list[Coord]


def _checked_point3(value: list[float], info: ValidationInfo) -> values.Point3:
    return values.check_point3(value, name=info.field_name or "point")


def _point3_out(p: values.Point3, info: SerializationInfo) -> Any:
    return p.to_list() if info.mode_is_json() else p  # model_dump() keeps the checked value


#: a touch's base or a TCP, mm: made here into the checked ``calib_core.values.Point3`` (its
#: one validation; the service takes it as it is). The element type gives the OpenAPI schema;
#: a wrong length is the core's coded ``err_point3_finite`` (invalid_input).
Point3 = Annotated[Coords3, AfterValidator(_checked_point3), PlainSerializer(_point3_out)]


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class BoardIn(_Body):
    cols: Count = 4
    rows: Count = 11
    spacing_mm: Number = 12.0
    diameter_mm: Number = 9.0
    polarity: Polarity = "dark_on_light"
    pattern: Literal["asymmetric_circles"] = "asymmetric_circles"


class SessionIn(_Body):
    board: BoardIn | None = Field(None, description="default: the simulated rig's board (sim) "
                                  "or the 4×11 default board")
    tolerance_mm: Number | None = Field(
        None, description=f"verification tolerance, mm, default {DEFAULT_TOLERANCE_MM:g}")
    method: Method | None = None
    lift: LiftMethod | None = None
    robot_id: str | None = Field(None, max_length=64)
    camera_id: str | None = Field(None, max_length=64)
    operator: str | None = Field(None, max_length=128)
    notes: str | None = Field(None, max_length=2000)
    robot_repeatability_mm: float | None = Field(
        None, ge=1e-4, le=5.0, description="robot repeatability, 1σ per axis mm (solver prior, "
        "default 0.01; estimated from the data where the stations allow)")
    touch_sigma_mm: float | None = Field(
        None, ge=1e-4, le=5.0, description="touch accuracy, 1σ per axis mm (solver prior, "
        "default 0.02; estimated from the data where the touches allow)")
    plan: PlanKind | None = Field(
        None, description="the stations the wizard and next_move walk; default recommended")


class TouchIn(_Body):
    base: Point3 | None = Field(None, description="touched circle centre, base frame mm")
    from_robot: Annotated[bool, Field(strict=True)] = Field(
        False, description="use the TCP last pushed by the gateway (or the simulated rig's "
        "touch)")


class CaptureIn(_Body):
    capture: Literal[True] = Field(description="take the station from the configured source")
    tcp: Point3 | None = Field(None, description="TCP (base mm); sim: jog there first")
    file: str | None = Field(None, description="folder source: the stem of the pair to take")


class SolveIn(_Body):
    """The solve options (calib_core.options.SolveOptions); unset ones: the session's."""

    method: Method | None = None
    lift: LiftMethod | None = None
    correct_sensor_scale: bool | None = Field(
        None, description="divide the clouds by the sensor scale measured against the board")
    correct_axes: bool | None = Field(
        None, description="map TCPs and touches through the estimated gantry axis matrix")
    fit_board: bool | None = Field(
        None, description="replace each station's centres by the rigid board model fitted to them")


class VerifyIn(_Body):
    tolerance_mm: Number | None = None


class AcceptIn(_Body):
    name: str | None = Field(None, max_length=128, description="unique name for /transform")
    accepted_by: str | None = Field(None, max_length=128)


class ActivateIn(_Body):
    activated_by: str | None = Field(None, max_length=128, description="who rolls back (the "
                                     "audit's actor)")


class RobotTcpIn(_Body):
    tcp: Point3
    robot_id: str = Field("default", max_length=64)


class TransformIn(_Body):
    points: list[Coords3] = Field(description="camera-frame points, mm")
    tcp: Point3 | None = Field(None, description="TCP at capture time (base mm); default: the "
                               "last pushed TCP of the robot")
    robot_id: str | None = None
    camera_id: str | None = None
    calibration_id: int | None = None
    calibration_name: str | None = None


class JogIn(_Body):
    tcp: Point3 | None = Field(None, description="absolute commanded TCP, base mm")
    delta: Coords3 | None = Field(None, description="relative move, base mm")


class BoardPoseIn(_Body):
    board2base: list[list[Coord]] | None = Field(None, description="4×4; omit for a random "
                                                 "plausible new pose")


class ErrorOut(BaseModel):
    """Every error body (backend/errors.py); further fields depend on the error."""

    model_config = ConfigDict(extra="allow")
    code: str
    message: str
    hint: str = ""


#: the error answers of every API route, for OpenAPI (clients and schemathesis read them)
ERROR_RESPONSES = {
    status: {"model": ErrorOut, "description": text} for status, text in (
        (401, "no token (the server has one)"), (403, "wrong token"),
        (404, "no such session, station, calibration or route"),
        (405, "method not allowed"), (408, "the request was not sent in time"),
        (409, "the session is not in a state to do this"),
        (412, "If-Match revision is stale"), (413, "too large"),
        (422, "bad or unusable data (the message says what and where)"),
        (429, "too many large uploads, or too much bundle-import time, from this client "
              "(header Retry-After)"),
        (507, "the server's data folder is full (nothing was saved)"),
        (503, "busy with uploads, a read-only data folder, or a part (viewer, PDF "
               "renderer) is unavailable"))
}
