"""Sentences for the operator as data: a stable ``code``, the ``params`` in it, the English text.

The text of every code lives once, in the catalog (calib_core/catalog/en.json, zh-CN.json):
:func:`sentence` renders the English ``message`` from it (kept in API bodies for clients that do
not translate), the wizard and the report render the same template in the operator's language.
Params are display-ready strings (numbers already rounded as the text shows them), lists of names
or sentences.
"""

from __future__ import annotations

import json
import os
from typing import Any

from . import catalog


def english(code: str, params: dict[str, Any] | None = None, given: str | None = None) -> str:
    """The English text of ``code`` from the catalog (``given`` only for a code the catalog
    lacks, i.e. ``text``-style free sentences)."""
    params = params or {}
    if catalog.has(code):
        missing = catalog.placeholders(catalog.templates()[code]) - set(params)
        if missing and given:
            _audit(code, params, given, f"<missing params {sorted(missing)}>")
            return given
        text = catalog.render(code, params)
        _audit(code, params, given, text)
        return text
    return given or ""


def _audit(code: str, params: dict, given: str | None, text: str) -> None:
    # GANTRYCAL_CATALOG_AUDIT=<file>: log call sites whose English differs from the catalog
    path = os.environ.get("GANTRYCAL_CATALOG_AUDIT")
    if path and given and given != text:
        with open(path, "a", encoding="utf-8") as f:
            f.write(json.dumps({"code": code, "given": given, "catalog": text,
                                "params": {k: str(v) for k, v in params.items()}},
                               ensure_ascii=False) + "\n")


def sentence(code: str, message: str | None = None, **params: Any) -> dict[str, Any]:
    """``{"code", "params", "message"}`` for one sentence, ``message`` rendered from the catalog."""
    return {"code": code, "params": params, "message": english(code, params, message)}


def untranslated(text: str) -> dict[str, Any]:
    """A free English text as a sentence (code ``text``): only for texts from outside (old records,
    third-party messages) that no catalog code describes."""
    return {"code": "text", "params": {"text": text}, "message": text}


def mm(value: float, digits: int = 2) -> str:
    """A length as the English text shows it (``0.25``)."""
    return f"{float(value):.{digits}f}"
