"""The wizard holds no action handler that no button names (no browser)."""

from __future__ import annotations

import re
from pathlib import Path

FRONTEND = Path(__file__).resolve().parents[2] / "frontend"


def _sources() -> str:
    return "".join(p.read_text(encoding="utf-8")
                   for p in [*sorted(FRONTEND.glob("*.js")), FRONTEND / "index.html"])


def test_every_action_handler_is_named_by_a_button():
    app = (FRONTEND / "app.js").read_text(encoding="utf-8")
    body = app[app.index("const actions = {"):]
    body = body[: body.index("\n};\n")]
    handlers = set(re.findall(r'^  "?([a-z][a-z-]*)"?: ', body, re.M))
    assert {"solve", "accept", "resume"} <= handlers  # the parse found the table
    src = _sources()
    named = set(re.findall(r'data-action="([a-z-]+)"', src))
    named |= set(re.findall(r'\baction: "([a-z-]+)"', src))
    assert not sorted(handlers - named), sorted(handlers - named)

