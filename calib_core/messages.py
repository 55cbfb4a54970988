"""Sentences for the operator as data: a stable ``code``, the ``params`` in it, the English text.

The wizard renders a sentence from its own template for ``code`` (English and 简体中文, in
frontend/i18n/) filled with ``params``, and falls back to ``message`` when it has no template, so
a new sentence is never lost, only left in English. Params are display-ready strings (numbers
already rounded as in the English text) or lists of names; a param may itself be a sentence.
"""

from __future__ import annotations

from typing import Any


def sentence(code: str, message: str, **params: Any) -> dict[str, Any]:
    """``{"code", "params", "message"}`` for one sentence (see the module docstring)."""
    return {"code": code, "params": params, "message": message}


def mm(value: float, digits: int = 2) -> str:
    """A length as the English text shows it (``0.25``)."""
    return f"{float(value):.{digits}f}"
