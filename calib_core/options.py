"""Solve options: one type for the CLI, the API and the store.

The choices are the core ``Literal`` types (:data:`calib_core.solve.Method`,
:data:`calib_core.lift.LiftMethod`); argparse takes :data:`METHODS` / :data:`LIFTS` as its
``choices`` and the pydantic models of the API use the same ``Literal`` types, so a method or a
lift is listed once. A solve stores ``SolveOptions.to_dict()`` beside its result; exports and
reports read them back with :meth:`SolveOptions.from_dict` instead of guessing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, get_args

from .errors import InvalidInputError
from .lift import LiftMethod
from .plan import PLANS, PlanKind
from .solve import Method
from .verify import DEFAULT_TOLERANCE_MM

#: the solver methods, the default first (the ``Literal``'s own list)
METHODS: tuple[str, ...] = get_args(Method)
#: the lift methods, the default first
LIFTS: tuple[str, ...] = get_args(LiftMethod)
#: every choice a client offers (``GET /options``, the wizard's buttons): name → the core
#: ``Literal``'s values, the default first; display names are catalog codes (choice_label_code)
CHOICES: dict[str, tuple[str, ...]] = {"method": METHODS, "lift": LIFTS, "plan": PLANS}

__all__ = ["CHOICES", "DEFAULT_TOLERANCE_MM", "FLAGS", "LIFTS", "METHODS", "PLANS",
           "LiftMethod", "Method", "PlanKind", "SolveOptions", "check_choice",
           "choice_label_code", "defaults", "flag_label_code"]


def choice_label_code(name: str, value: str) -> str:
    """The catalog code of a choice's display name: ``choice_method_lsq``."""
    return f"choice_{name}_{value}"


def flag_label_code(name: str) -> str:
    """The catalog code of an on/off solve option's display name: ``choice_flag_fit_board``."""
    return f"choice_flag_{name}"


def defaults() -> dict[str, Any]:
    """The defaults and choices a client shows (``GET /health``: the wizard reads them)."""
    return {"tolerance_mm": DEFAULT_TOLERANCE_MM, "method": METHODS[0], "lift": LIFTS[0],
            "methods": list(METHODS), "lifts": list(LIFTS)}


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of ``choices``, else :class:`InvalidInputError` (coded)."""
    if value not in choices:
        raise InvalidInputError(field=name, message_code="err_unknown_choice",
                                params={"name": name, "value": repr(value)},
                                hint_code="hint_use_one_of",
                                hint_params={"choices": str(list(choices))})
    return value


@dataclass(frozen=True)
class SolveOptions:
    """How a session is solved (see :func:`calib_core.pipeline.calibrate`).

    ``correct_sensor_scale`` / ``correct_axes``: the systematic-error corrections
    (docs/systematics.md); ``fit_board``: each station's centres replaced by the rigid board
    model fitted to them.
    """

    method: Method = METHODS[0]  # type: ignore[assignment]  # the Literal's first value
    lift: LiftMethod = LIFTS[0]  # type: ignore[assignment]
    correct_sensor_scale: bool = False
    correct_axes: bool = False
    fit_board: bool = False

    def __post_init__(self) -> None:
        check_choice("method", self.method, METHODS)
        check_choice("lift", self.lift, LIFTS)
        for f in ("correct_sensor_scale", "correct_axes", "fit_board"):
            if type(getattr(self, f)) is not bool:
                raise InvalidInputError(message_code="err_option_bool",
                                        params={"name": f, "value": repr(getattr(self, f))},
                                        field=f)

    @property
    def corrections(self) -> bool:
        """Whether any systematic-error correction is requested."""
        return self.correct_sensor_scale or self.correct_axes

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None, **defaults: Any) -> SolveOptions:
        """Options from a stored dict (unknown keys ignored; ``None`` values take ``defaults``
        then the class defaults).

        Raises
        ------
        InvalidInputError
            An unknown method or lift, or a flag that is not a bool.
        """
        names = {f.name for f in fields(cls)}
        merged = {k: v for k, v in defaults.items() if k in names and v is not None}
        merged.update({k: v for k, v in (d or {}).items() if k in names and v is not None})
        return cls(**merged)



#: the solve's on/off options (the bool fields of :class:`SolveOptions`, all off by default)
FLAGS: tuple[str, ...] = tuple(f.name for f in fields(SolveOptions) if f.type in (bool, "bool"))
