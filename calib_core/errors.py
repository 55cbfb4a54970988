"""Typed errors of the core. Each carries fields (not just text) so callers can act on them.

``message`` says what was wrong and where; ``hint`` says what to do. Both are sentences of the
catalog (calib_core/catalog/): ``message_code`` + ``params`` and ``hint_code`` + ``hint_params``;
the English ``message``/``hint`` are rendered from it, the wizard and the report render the same
codes in the operator's language.
"""

from __future__ import annotations

from typing import Any

from .messages import english


class CalibError(Exception):
    """Base class of every error the core raises on purpose."""

    code = "calib_error"

    def __init__(self, message: str | None = None, *, hint: str = "",
                 message_code: str | None = None, params: dict[str, Any] | None = None,
                 hint_code: str | None = None, hint_params: dict[str, Any] | None = None,
                 **fields: Any) -> None:
        if message_code:
            message = english(message_code, params, message)
        if hint_code:
            hint = english(hint_code, hint_params, hint)
        message = message or ""
        super().__init__(message)
        self.message = message
        self.hint = hint
        # for translated UIs (calib_core/messages.py): the message as a sentence code + params
        # and the hint as sentences (``hint_items``); message/hint stay the English text
        if message_code:
            fields["message_code"] = message_code
            fields["params"] = dict(params or {})
        if hint_code:
            fields["hint_items"] = [{"code": hint_code, "params": dict(hint_params or {}),
                                     "message": hint}]
        elif fields.get("hint_items") and not hint:  # sentences given whole: their English
            hint = "; ".join(i.get("message", "") for i in fields["hint_items"]
                             if isinstance(i, dict) and i.get("message"))
        self.hint = hint
        self.fields = fields

    @property
    def message_code(self) -> str | None:
        """The catalog code of ``message`` (None for an error without one)."""
        return self.fields.get("message_code")

    @property
    def params(self) -> dict[str, Any]:
        """The params of ``message_code`` ({} without one)."""
        return self.fields.get("params", {})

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


class InvalidValueError(InvalidInputError, ValueError):
    """An invalid value (a setting, an address, a name) where callers catch ``ValueError``:
    a catalog sentence like every :class:`InvalidInputError`, still a ``ValueError``."""


class InternalError(RuntimeError):
    """A broken invariant of the program itself, never a user's input: no catalog sentence
    (the HTTP layer answers it as ``err_internal``). Each raise says in a comment why no
    input can reach it; tests/core/test_catalog.py allows it only there."""
