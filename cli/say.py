"""What the CLI says, in the operator's language: every sentence from the one catalog.

The language is ``--lang`` (any command: ``gantrycal --lang zh-CN solve …`` or
``gantrycal solve … --lang zh``), else ``$GANTRYCAL_LANG``, else English; both go through
:func:`calib_core.catalog.normalize_lang` (``zh``, ``zh_CN``, ``zh-cn`` → ``zh-CN``).
:func:`cli.main.main` sets it for one run (:func:`use_lang`); :func:`say` renders a catalog code
in it. What stays English: argparse's help texts and usage errors, ``--json`` output (machine
readable; its ``message`` fields are the English text beside their codes), and texts from
outside (OS errors, the database driver's reasons).
"""

from __future__ import annotations

import argparse
import contextvars
import os
import unicodedata
from contextlib import contextmanager
from typing import Any

from calib_core import catalog

LANG_ENV = "GANTRYCAL_LANG"
_LANG: contextvars.ContextVar[str] = contextvars.ContextVar("cli_lang",
                                                            default=catalog.DEFAULT_LANG)


def lang() -> str:
    """The language of this run (``en`` or ``zh-CN``)."""
    return _LANG.get()


@contextmanager
def use_lang(value: str | None):
    """Speak ``value`` (normalised) inside the block."""
    token = _LANG.set(catalog.normalize_lang(value))
    try:
        yield
    finally:
        _LANG.reset(token)


def resolve_lang(flag: str | None) -> str:
    """``--lang`` if given, else ``$GANTRYCAL_LANG``, else en; normalised."""
    return catalog.normalize_lang(flag if flag else os.environ.get(LANG_ENV))


def lang_arg(value: str) -> str:
    """argparse ``type`` of ``--lang``: a language the catalog has (``en*``, ``zh*``), normalised.

    Raises
    ------
    argparse.ArgumentTypeError
        Any other language (argparse prints it as a usage error, exit 2).
    """
    low = value.strip().replace("_", "-").lower()
    if not (low.startswith("zh") or low == "en" or low.startswith("en-")):
        raise argparse.ArgumentTypeError(
            say("cli_lang_unknown", value=repr(value), langs=list(catalog.LANGS)))
    return catalog.normalize_lang(value)


def say(code: str, **params: Any) -> str:
    """The catalog sentence ``code`` in this run's language, filled with ``params``."""
    return catalog.render(code, params, lang())


def say_item(item: dict | str | None) -> str:
    """A sentence ``{code | message_code, params, message}`` in this run's language (its
    English ``message`` when the catalog lacks the code or a param)."""
    return catalog.render_item(item, lang())


def width(text: str) -> int:
    """Columns ``text`` takes in a terminal (a CJK character takes two)."""
    return sum(2 if unicodedata.east_asian_width(ch) in "WF" else 1 for ch in text)


def pad(text: str, columns: int, align: str = "<") -> str:
    """``text`` padded with spaces to ``columns`` terminal columns (``<`` left, ``>`` right)."""
    fill = " " * max(0, columns - width(text))
    return fill + text if align == ">" else text + fill
