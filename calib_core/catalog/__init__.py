"""The one sentence catalog: every sentence the server says, one template per code and language.

``en.json`` and ``zh-CN.json`` beside this module map a sentence ``code`` to a template with
``{name}`` placeholders. The core renders its English ``message`` fields from it
(:func:`calib_core.messages.sentence`, :class:`calib_core.errors.CalibError`), the report
renders it in the operator's language, and the wizard fetches the same files
(``GET /api/v1/catalog/{lang}``) to show a sentence ``{code, params}`` in its language. A test
checks that both languages have the same codes with the same placeholders and that every code
the code base uses is here.

Params are display-ready strings (numbers rounded as the sentence shows them), lists of names
(joined per language) or sentences ``{"code", "params"}`` (rendered in the same language).
"""

from __future__ import annotations

import json
import re
from functools import cache
from pathlib import Path
from typing import Any

LANGS: tuple[str, ...] = ("en", "zh-CN")
DEFAULT_LANG = "en"
_DIR = Path(__file__).resolve().parent
_PLACEHOLDER = re.compile(r"\{(\w+)\}")
_LIST_SEP = {"en": ", ", "zh-CN": "、"}
_JOIN = {"en": "; ", "zh-CN": "；"}


@cache
def templates(lang: str = DEFAULT_LANG) -> dict[str, str]:
    """``{code: template}`` of ``lang`` (``en`` or ``zh-CN``; anything else falls back to en)."""
    lang = lang if lang in LANGS else DEFAULT_LANG
    with open(_DIR / f"{lang}.json", encoding="utf-8") as f:
        return json.load(f)


def normalize_lang(lang: str | None) -> str:
    """``zh``, ``zh-cn``, ``zh_CN`` → ``zh-CN``; anything unknown or empty → ``en``."""
    low = (lang or "").strip().replace("_", "-").lower()
    if low.startswith("zh"):
        return "zh-CN"
    return DEFAULT_LANG


def placeholders(template: str) -> set[str]:
    """The ``{name}`` placeholders of ``template``."""
    return set(_PLACEHOLDER.findall(template))


def has(code: str) -> bool:
    return code in templates(DEFAULT_LANG)


def _param_text(value: Any, lang: str) -> str:
    if value is None:
        return ""
    if isinstance(value, (list, tuple)):
        return _LIST_SEP[lang].join(_param_text(v, lang) for v in value)
    if isinstance(value, dict):
        return render_item(value, lang)
    return str(value)


def list_text(items: list[str], lang: str = DEFAULT_LANG) -> str:
    """Names joined as one list (``, `` in English, ``、`` in Chinese)."""
    return _LIST_SEP[lang if lang in LANGS else DEFAULT_LANG].join(items)


def render(code: str, params: dict[str, Any] | None = None, lang: str = DEFAULT_LANG) -> str:
    """The sentence ``code`` in ``lang`` filled with ``params``.

    Raises
    ------
    KeyError
        ``code`` is not in the catalog (a programming error: the catalog test catches it).
    """
    lang = lang if lang in LANGS else DEFAULT_LANG
    tpl = templates(lang).get(code)
    if tpl is None:
        tpl = templates(DEFAULT_LANG)[code]
    p = params or {}
    return _PLACEHOLDER.sub(lambda m: _param_text(p[m[1]], lang) if m[1] in p else m[0], tpl)


def render_item(item: dict[str, Any] | str | None, lang: str = DEFAULT_LANG) -> str:
    """A sentence dict ``{code | message_code, params, message}`` in ``lang``.

    Falls back to its stored English ``message`` when the code is unknown or a placeholder has
    no param (records written before the param existed), as the wizard does."""
    if item is None:
        return ""
    if isinstance(item, str):
        return item
    code = item.get("message_code") or item.get("code")
    params = item.get("params") or {}
    tpl = templates(lang if lang in LANGS else DEFAULT_LANG).get(code or "")
    if tpl is None or not placeholders(tpl) <= set(params):
        return str(item.get("message") or "")
    return render(code, params, lang)


def render_all(items: list | None, lang: str = DEFAULT_LANG) -> str:
    """Sentences joined as one text (``; `` in English, ``；`` in Chinese)."""
    texts = [render_item(x, lang) for x in (items or [])]
    return _JOIN[lang if lang in LANGS else DEFAULT_LANG].join(t for t in texts if t)


def wizard_keys(lang: str = DEFAULT_LANG) -> dict[str, str]:
    """The catalog as the wizard reads it (frontend/i18n.js): ``msg.<code>`` and ``na.<code>``
    (next actions) for every code."""
    t = templates(lang)
    return {**{f"msg.{c}": v for c, v in t.items()}, **{f"na.{c}": v for c, v in t.items()}}
