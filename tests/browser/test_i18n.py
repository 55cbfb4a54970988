"""Every string of the wizard is in both dictionaries (no browser needed)."""

from __future__ import annotations

import json
import re
from pathlib import Path

from backend.workflow import STEP_REASONS
from calib_core.catalog import wizard_keys
from calib_core.exports import EXPORT_FORMATS
from calib_core.options import CHOICES, FLAGS, choice_label_code, flag_label_code
from calib_core.plan import PLANS

FRONTEND = Path(__file__).resolve().parents[2] / "frontend"


def load(lang: str) -> dict:
    """The wizard's strings: its own file plus the server's sentence catalog (msg./na. keys)."""
    ui = json.loads((FRONTEND / "i18n" / f"{lang}.json").read_text(encoding="utf-8"))
    return {**ui, **wizard_keys(lang)}


def test_the_wizard_files_hold_no_server_sentences():
    """Server sentences live once, in calib_core/catalog/; the wizard's files keep UI strings."""
    for lang in ("en", "zh-CN"):
        ui = json.loads((FRONTEND / "i18n" / f"{lang}.json").read_text(encoding="utf-8"))
        assert not [k for k in ui if k.startswith(("msg.", "na."))], lang


def test_both_languages_have_the_same_keys():
    en, zh = load("en"), load("zh-CN")
    assert set(en) == set(zh), set(en) ^ set(zh)
    assert all(isinstance(v, str) and v for v in zh.values())


def test_placeholders_match():
    en, zh = load("en"), load("zh-CN")
    for k, v in en.items():
        assert set(re.findall(r"\{(\w+)\}", v)) == set(re.findall(r"\{(\w+)\}", zh[k])), k


def test_every_literal_key_used_exists():
    src = (FRONTEND / "app.js").read_text() + (FRONTEND / "index.html").read_text()
    used = set(re.findall(r'\bt\("([a-z_]+\.[a-zA-Z_.0-9]+)"', src))
    used |= set(re.findall(r'data-i18n="([^"]+)"', src))
    used |= set(re.findall(r'field\("\w+", "([a-z_.]+)"', src))
    missing = sorted(k for k in used if k not in load("en"))
    assert not missing, missing


def test_dynamic_key_families_are_complete():
    en = load("en")
    families = {
        "step": ["setup", "touch", "capture", "solve", "vtouch", "vcapture", "verify", "accept"],
        "status": ["done", "current", "stale", "warn", "blocked", "failed", "todo"],
        "state": ["touching", "capturing", "ready_to_solve", "solved", "ready_to_verify",
                  "verified", "verification_failed", "accepted"],
        "mark": ["ok", "warn", "stale", "todo"],
        "source": ["typed", "robot", "sim", "bundle", "folder"],
        "live": ["on", "off", "down"],
        # the plan kinds the step bar names (the core Literal: calib_core.plan.PlanKind)
        "plan": [f"kind_{p}" for p in PLANS],
        "stale": ["result", "verification_result", "verification_data"],
        # the step reasons the server gives (backend/workflow.py steps_view)
        "reason": list(STEP_REASONS),
    }
    missing = [f"{f}.{k}" for f, ks in families.items() for k in ks if f"{f}.{k}" not in en]
    assert not missing, missing


def test_every_choice_the_server_offers_has_a_catalog_label():
    """GET /options names each method/lift/plan choice and solve flag by a catalog code; the
    wizard renders it as ``msg.<code>`` (its own files hold no copy of the choices)."""
    for lang in ("en", "zh-CN"):
        d = load(lang)
        codes = [choice_label_code(n, v) for n, vs in CHOICES.items() for v in vs]
        codes += [flag_label_code(f) for f in FLAGS]
        assert all(d.get(f"msg.{c}") for c in codes), lang
        assert all(d.get(f"export.{f}") for f in EXPORT_FORMATS), lang  # the export buttons
    ui = json.loads((FRONTEND / "i18n" / "en.json").read_text(encoding="utf-8"))
    assert not [k for k in ui if k.split(".")[0] in ("method", "lift")], "copies of the choices"


def test_no_outside_url_in_the_static_files():
    for p in FRONTEND.rglob("*"):
        if p.suffix in (".html", ".js", ".css"):
            text = p.read_text(encoding="utf-8")
            urls = [u for u in re.findall(r"https?://[^\s\"'`)]+", text)
                    if not u.startswith("http://www.w3.org/")]
            assert not urls, (p.name, urls)
