"""Server sentences (code + params + English message) and the wizard's catalogs agree.

The wizard renders a server sentence from ``frontend/i18n/<lang>.json`` (key ``msg.<code>`` or
``na.<code>`` for next_action) filled with its params, falling back to ``message``. These
tests hold the two sides together: the same templates and placeholders in English and
简体中文, and the English template, filled the way the wizard fills it, giving back exactly the
server's English message for every sentence a whole sim flow produces.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from .conftest import API, new_session

I18N = Path(__file__).resolve().parents[2] / "frontend" / "i18n"
PLACEHOLDER = re.compile(r"\{(\w+)\}")


def catalog(lang: str) -> dict[str, str]:
    return json.loads((I18N / f"{lang}.json").read_text(encoding="utf-8"))


def test_en_and_zh_have_the_same_sentence_templates_and_placeholders():
    en, zh = catalog("en"), catalog("zh-CN")
    codes_en = {k for k in en if k.startswith(("msg.", "na."))}
    codes_zh = {k for k in zh if k.startswith(("msg.", "na."))}
    assert codes_en == codes_zh, codes_en ^ codes_zh
    for k in codes_en:
        assert set(PLACEHOLDER.findall(en[k])) == set(PLACEHOLDER.findall(zh[k])), k
        assert not re.search(r"[A-Za-z]{3,}\s+[A-Za-z]{3,}\s+[A-Za-z]{3,}",
                             PLACEHOLDER.sub("", zh[k]).replace("--source", "")
                             .replace("POST /api/v1/robot/tcp", "")), (k, zh[k])


ROOT = Path(__file__).resolve().parents[2]
_CODE_ARG = re.compile(r'\b(?:message_code|hint_code|code)=f?"((?:err|hint|bundle)_[\w{}]+)"')
#: f-string codes and the values their placeholder takes
_VARIANTS = {"detected": ("m", "mm"), "label": ("intensity", "image")}


def test_every_input_check_code_has_both_templates():
    """Each sentence code the core's input checks (and the capture folder) raise with is in
    both catalogs, with the same placeholders (checked above)."""
    en, zh = catalog("en"), catalog("zh-CN")
    files = [*sorted((ROOT / "calib_core" / "formats").glob("*.py")),
             ROOT / "calib_core" / "session.py", ROOT / "calib_core" / "board.py",
             ROOT / "backend" / "sources.py",
             *(ROOT / "backend" / f"{m}.py" for m in ("service", "records", "analyzer",
                                                       "session_data", "calibration",
                                                       "registry", "bundles", "deps"))]
    codes = set()
    for f in files:
        for code in _CODE_ARG.findall(f.read_text(encoding="utf-8")):
            m = re.search(r"\{(\w+)\}", code)
            codes |= ({code.replace(m.group(0), v) for v in _VARIANTS[m.group(1)]} if m
                      else {code})
    assert len(codes) >= 60, sorted(codes)
    missing = sorted(c for c in codes if f"msg.{c}" not in en or f"msg.{c}" not in zh)
    assert not missing, missing


def render(o: dict, cat: dict, prefix: str = "msg") -> str | None:
    """What the wizard's I18n.say shows (None: it would fall back to ``message``)."""
    key = f"{prefix}.{o.get('message_code') or o.get('code')}"
    if key not in cat:
        return None
    params = {}
    for k, v in (o.get("params") or {}).items():
        if isinstance(v, list):
            v = ", ".join(v)
        elif isinstance(v, dict):
            v = render(v, cat)
            v = v if v is not None else (v or "")
        params[k] = "" if v is None else str(v)
    if any(p not in params for p in PLACEHOLDER.findall(cat[key])):
        return None
    return PLACEHOLDER.sub(lambda m: params[m.group(1)], cat[key])


def sentences(j: dict):
    """Every sentence object in a session view / reply."""
    yield "na", j["next_action"]
    for c in j.get("touch_checks") or []:
        yield "msg", c
    for w in j.get("warning_items") or []:
        yield "msg", w
    for t in (j.get("touches") or {}).values():
        for w in t.get("warning_items") or []:
            yield "msg", w
    for st in (j.get("stations") or {}).values() if isinstance(j.get("stations"), dict) else []:
        for w in st.get("warning_items") or []:
            yield "msg", w
    for d in (j.get("result") or {}).get("diagnostics") or []:
        if "params" in d:
            yield "msg", d


def test_english_templates_reproduce_the_server_messages(client):
    en = catalog("en")
    c = client
    seen: list[tuple[str, dict]] = []
    sid = new_session(c, operator="ada")["id"]
    for k in "ABCD":
        j = c.put(f"{API}/sessions/{sid}/touches/{k}", json={"from_robot": True}).json()
        seen += sentences(j)
    p0 = np.array(c.get(f"{API}/sim").json()["tcp"])
    for name, d in (("P0", [0, 0, 0]), ("PX", [40, 0, 12]), ("PY", [0, 40, 0])):
        j = c.put(f"{API}/sessions/{sid}/stations/{name}",
                  json={"capture": True, "tcp": list(map(float, p0 + d))}).json()
        seen += sentences(j)
    j = c.post(f"{API}/sessions/{sid}/solve", json={"method": "lsq"}).json()
    seen += sentences(j)
    # a bad touch: the checks and the touch warnings name it
    j = c.put(f"{API}/sessions/{sid}/touches/B",
              json={"base": (np.array(j["touches"]["B"]["base"]) + [0, 0.8, 0]).tolist()}).json()
    seen += sentences(j)
    # a capture with the board out of view: the error's message and hint as sentences
    r = c.put(f"{API}/sessions/{sid}/stations/PX",
              json={"capture": True, "tcp": list(map(float, p0 + [400, 0, 0]))})
    body = r.json()
    codes = {(p, o.get("message_code") or o.get("code")) for p, o in seen}
    assert ("na", "capture_axis") in codes and ("msg", "move_off_axis") in codes
    assert ("msg", "touch_corner_off_axis") in codes or ("msg", "touch_corner_off_vec") in codes
    assert ("msg", "move_angle") in codes and ("msg", "board_rigidity_info") in codes
    checked = 0
    for prefix, o in seen:
        text = render(o, en, prefix)
        if text is not None:
            assert text == o["message"], (o, text)
            checked += 1
    assert checked >= 15
    if r.status_code == 422 and body.get("message_code"):
        assert render(body, en) == body["message"]
        assert all(render(h, en) for h in body.get("hint_items", []))


def test_every_refusal_renders_from_the_templates():
    """Each (state, event) refusal: message and hint rebuilt from the English templates."""
    from backend import workflow as wf

    en, zh = catalog("en"), catalog("zh-CN")
    for state in wf.State:
        for event in wf.Event:
            if (state, event) in wf.TRANSITIONS:
                continue
            body = wf.InvalidTransition(state, event).to_dict()
            assert render(body, en) == body["message"], (state, event)
            assert [render(h, en) for h in body["hint_items"]] == [body["hint"]], (state, event)
            assert render(body, zh) and all(render(h, zh) for h in body["hint_items"])
