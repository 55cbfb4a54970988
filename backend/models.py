"""Request bodies (pydantic): they document the API in OpenAPI and refuse unknown fields."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from calib_core.options import LiftMethod, Method

Point3 = list[float]


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class BoardIn(_Body):
    cols: int = 4
    rows: int = 11
    spacing_mm: float = 12.0
    diameter_mm: float = 9.0
    polarity: Literal["dark_on_light", "light_on_dark"] = "dark_on_light"
    pattern: Literal["asymmetric_circles"] = "asymmetric_circles"


class SessionIn(_Body):
    board: BoardIn | None = Field(None, description="default: the simulated rig's board (sim) "
                                  "or the 4×11 default board")
    tolerance_mm: float | None = Field(None, description="verification tolerance, default 0.2")
    method: Method | None = None
    lift: LiftMethod | None = None
    robot_id: str | None = Field(None, max_length=64)
    camera_id: str | None = Field(None, max_length=64)
    operator: str | None = Field(None, max_length=128)
    notes: str | None = Field(None, max_length=2000)


class TouchIn(_Body):
    base: Point3 | None = Field(None, description="touched circle centre, base frame mm")
    from_robot: bool = Field(False, description="use the TCP last pushed by the gateway "
                             "(or the simulated rig's touch)")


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
    tolerance_mm: float | None = None


class AcceptIn(_Body):
    name: str | None = Field(None, max_length=128, description="unique name for /transform")
    accepted_by: str | None = Field(None, max_length=128)


class RobotTcpIn(_Body):
    tcp: Point3
    robot_id: str = Field("default", max_length=64)


class TransformIn(_Body):
    points: list[Point3] = Field(description="camera-frame points, mm")
    tcp: Point3 | None = Field(None, description="TCP at capture time (base mm); default: the "
                               "last pushed TCP of the robot")
    robot_id: str | None = None
    camera_id: str | None = None
    calibration_id: int | None = None
    calibration_name: str | None = None


class JogIn(_Body):
    tcp: Point3 | None = Field(None, description="absolute commanded TCP, base mm")
    delta: Point3 | None = Field(None, description="relative move, base mm")


class BoardPoseIn(_Body):
    board2base: list[list[float]] | None = Field(None, description="4×4; omit for a random "
                                                 "plausible new pose")
