"""Typed errors of the core. Each carries fields (not just text) so callers can act on them.

``message`` says what was wrong and where; ``hint`` says what to do.
"""

from __future__ import annotations

from typing import Any


class CalibError(Exception):
    """Base class of every error the core raises on purpose."""

    code = "calib_error"

    def __init__(self, message: str, *, hint: str = "", **fields: Any) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint
        self.fields = fields

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly body: ``{"code", "message", "hint", ...fields}``."""
        return {"code": self.code, "message": self.message, "hint": self.hint, **self.fields}

    def __str__(self) -> str:
        return f"{self.message} ({self.hint})" if self.hint else self.message


class InvalidInputError(CalibError):
    """Input that is malformed: wrong shape, dtype, unit, missing field, unreadable file."""

    code = "invalid_input"


class DegenerateDataError(CalibError):
    """Well-formed input from which the quantity cannot be determined (parallel moves, ...)."""

    code = "degenerate_data"


class TooLargeError(InvalidInputError):
    """Input larger than a configured limit (refused before allocating)."""

    code = "too_large"
