"""The one sentence catalog (calib_core/catalog/): complete, consistent, and the only English.

Read statically from the source (AST) of calib_core and backend: every sentence code used —
``sentence(code, ...)``, ``message_code=``, ``hint_code=``, a bundle problem's ``code=``, a
next action's code — has an English and a 简体中文 template with the same placeholders; a call
with literal params passes every placeholder of its template; and no call site writes English
text beside a catalog code (the catalog renders it).
"""

from __future__ import annotations

import ast
import builtins
import re
from pathlib import Path

import pytest

from calib_core import catalog
from calib_core.errors import InvalidInputError
from calib_core.messages import sentence

ROOT = Path(__file__).resolve().parents[2]
SOURCES = sorted(p for d in ("calib_core", "backend") for p in (ROOT / d).rglob("*.py"))


def _code_patterns(node: ast.AST) -> list[str] | None:
    """A literal code as itself, an f-string code as a regex; None for a computed code."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [re.escape(node.value)]
    if isinstance(node, ast.JoinedStr):
        return ["".join(re.escape(v.value) if isinstance(v, ast.Constant) else r"\w+"
                        for v in node.values)]
    return None


def _dict_keys(node: ast.AST | None) -> set[str] | None:
    if node is None:
        return set()
    if isinstance(node, ast.Dict) and all(isinstance(k, ast.Constant) for k in node.keys):
        return {k.value for k in node.keys}
    return None  # computed params: not checked statically


def _uses():
    """(file:line, code pattern, literal param names or None, English passed beside it?)."""
    for path in SOURCES:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        rel = path.relative_to(ROOT)
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) \
                else ""
            kw = {k.arg: k.value for k in node.keywords if k.arg}
            splat = any(k.arg is None for k in node.keywords)
            where = f"{rel}:{node.lineno}"
            if name in ("sentence", "_sentence") and node.args:
                params = None if splat else set(kw)
                yield where, _code_patterns(node.args[0]), params, len(node.args) > 1
            if name == "NextAction" and node.args:
                code = kw.get("message_code") or (node.args[2] if len(node.args) > 2 else
                                                  node.args[0])
                params = _dict_keys(node.args[1] if len(node.args) > 1 else kw.get("params"))
                yield where, _code_patterns(code), params, False
            if "message_code" in kw:  # error_body's first argument is the error code
                yield (where, _code_patterns(kw["message_code"]), _dict_keys(kw.get("params")),
                       len(node.args) > (name == "error_body"))
            if "hint_code" in kw:
                yield (where, _code_patterns(kw["hint_code"]), _dict_keys(kw.get("hint_params")),
                       "hint" in kw)
            if name in ("add", "_bad") and "code" in kw:
                yield where, _code_patterns(kw["code"]), None, len(node.args) > 1


USES = list(_uses())


def test_both_languages_have_the_same_codes_and_placeholders():
    en, zh = catalog.templates("en"), catalog.templates("zh-CN")
    assert set(en) == set(zh), set(en) ^ set(zh)
    for code, tpl in en.items():
        assert catalog.placeholders(tpl) == catalog.placeholders(zh[code]), code
        # the Chinese template is Chinese (no English sentence left untranslated)
        assert not re.search(r"[A-Za-z]{3,}\s+[A-Za-z]{3,}\s+[A-Za-z]{3,}",
                             re.sub(r"\{\w+\}|--source|POST /api/v1/robot/tcp", "", zh[code])), \
            (code, zh[code])


def test_every_code_used_has_a_template_and_literal_params_match():
    codes = set(catalog.templates("en"))
    assert len(USES) > 300, len(USES)
    missing, wrong_params = [], []
    for where, patterns, params, _ in USES:
        if patterns is None:
            continue
        matches = [c for c in codes if re.fullmatch(patterns[0], c)]
        if not matches:
            missing.append((where, patterns[0]))
            continue
        if params is not None and patterns[0] == re.escape(matches[0]):
            need = catalog.placeholders(catalog.templates("en")[matches[0]])
            if not need <= params:  # extra params are allowed (machine-readable facts)
                wrong_params.append((where, matches[0], sorted(need), sorted(params)))
    assert not missing, missing
    assert not wrong_params, wrong_params


def test_no_call_site_writes_english_beside_a_catalog_code():
    english_beside = [where for where, patterns, _, english in USES
                      if english and patterns is not None and patterns[0] != "text"]
    assert not english_beside, english_beside


def test_sentences_and_errors_render_from_the_catalog_in_both_languages():
    s = sentence("err_bundle_file_missing", name="P0.png")
    assert s["message"] == "P0.png: file not found in the bundle"
    assert catalog.render_item(s, "zh-CN") == "P0.png：会话包中找不到该文件"
    e = InvalidInputError(message_code="err_bundle_file_missing", params={"name": "P0.png"},
                          hint_code="hint_bundle_paths")
    assert e.message == s["message"]
    assert e.hint == catalog.render("hint_bundle_paths")
    # lists joined per language, nested sentences rendered in the same language
    nested = sentence("err_invalid_transition", verb=sentence("verb_solve"),
                      state=sentence("state_is_touching"))
    assert nested["message"] == ("cannot solve while the session is waiting for the corner "
                                 "touches A–D")
    zh = catalog.render_item(nested, "zh-CN")
    assert "A–D" in zh and "solve" not in zh


@pytest.mark.parametrize("lang", ["zh", "zh_CN", "zh-cn", "ZH-CN"])
def test_lang_names_normalise(lang):
    assert catalog.normalize_lang(lang) == "zh-CN"
    assert catalog.normalize_lang("fr") == catalog.normalize_lang(None) == "en"


def test_no_control_flow_on_our_own_english():
    """Branches test codes, never the text of a sentence (third-party texts aside)."""
    pattern = re.compile(r"""["'][^"']+["']\s+(?:not\s+)?in\s+\w+\.message\b|"""
                         r"""\.message\.startswith\(|\bwhy\.startswith\(|"""
                         r"""\[["']message["']\]\.startswith\(""")
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in SOURCES
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            if pattern.search(line)]
    assert not hits, hits


# ----------------------------------------------------------------- no English error without a code

#: Raise sites allowed to build an error from an English text, each with why (file, class):
#: the text is not ours to translate. ``InternalError`` (calib_core/errors.py) is allowed
#: everywhere, but only under a ``# internal:`` comment saying why no input reaches it.
_ENGLISH_ALLOWED = {
    # the reason is the database driver's own text (psycopg); the HTTP layer and the CLI show
    # it as the {reason} param of err_store_unavailable
    ("backend/store_pg.py", "StoreUnavailable"),
}


def _exception_names() -> set[str]:
    """Builtin exceptions, every class of calib_core/backend deriving from one (by name), and
    third-party names that end in Error/Exception."""
    names = {n for n, v in vars(builtins).items()
             if isinstance(v, type) and issubclass(v, BaseException)}
    bases: dict[str, set[str]] = {}
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                bases.setdefault(node.name, set()).update(
                    b.id if isinstance(b, ast.Name) else b.attr if isinstance(b, ast.Attribute)
                    else "" for b in node.bases)
    grew = True
    while grew:
        new = {c for c, bs in bases.items() if c not in names and bs & names}
        names |= new
        grew = bool(new)
    return names


def _english(node: ast.AST) -> bool:
    """A text written here: a string literal, an f-string, a concatenation or .format of one."""
    if isinstance(node, ast.JoinedStr):
        return True
    if isinstance(node, ast.Constant):
        return isinstance(node.value, str)
    if isinstance(node, ast.BinOp):
        return _english(node.left) or _english(node.right)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
            and node.func.attr in ("format", "join"):
        return _english(node.func.value) or node.func.attr == "join"
    return False


def _english_errors():
    """(file:line, class) of every error built from an English text without a catalog code,
    and (file:line) of each InternalError without its ``# internal:`` reason above it."""
    names = _exception_names() | {"InternalError"}
    english, unexplained = [], []
    for path in SOURCES:
        text = path.read_text(encoding="utf-8")
        lines = text.splitlines()
        rel = path.relative_to(ROOT).as_posix()
        for node in ast.walk(ast.parse(text)):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) \
                else ""
            if not (name in names or name.endswith(("Error", "Exception"))):
                continue
            kw = {k.arg: k.value for k in node.keywords if k.arg}
            texts = [*node.args, *(kw[k] for k in ("message", "detail", "msg") if k in kw)]
            if "message_code" in kw or not any(_english(t) for t in texts):
                continue
            if name == "InternalError":
                above = "\n".join(lines[max(0, node.lineno - 5):node.lineno - 1])
                if "# internal:" not in above:
                    unexplained.append(f"{rel}:{node.lineno}")
            elif (rel, name) not in _ENGLISH_ALLOWED:
                english.append(f"{rel}:{node.lineno} {name}")
    return english, unexplained


def test_no_error_is_built_from_english_without_a_catalog_code():
    """Every error a user can meet carries a code + params (its English from the catalog, its
    Chinese too); a programming error is an InternalError that says why no input reaches it."""
    english, unexplained = _english_errors()
    assert not english, english
    assert not unexplained, unexplained


def test_the_english_error_check_finds_what_it_should():
    tree = ast.parse('raise ValueError(f"port {p} is bad")\n'
                     'raise InvalidInputError("bad" + x, hint="h")\n'
                     'raise InvalidInputError(message_code="err_x", params={})\n'
                     'raise KeyError(name)\n')
    calls = [n.exc for n in tree.body]
    assert [any(_english(a) for a in c.args) for c in calls] == [True, True, False, False]
    assert {"ValueError", "InvalidInputError", "PayloadTooLarge", "SchemaTooNew",
            "StoreUnavailable"} <= _exception_names()


def _refusals():
    """One converted raise site per area, each with the code it must carry."""
    import numpy as np

    from backend.config import Settings
    from calib_core.formats.intrinsics import intrinsics_from, read_param_txt
    from calib_core.options import SolveOptions
    from calib_core.simulate import RigConfig
    from calib_core.transforms import check_transform, euler_from_rotation

    return [
        (lambda: RigConfig(fx=-5.0), "err_sim_range"),
        (lambda: RigConfig.from_dict({"widht": 3}), "err_sim_unknown_fields"),
        (lambda: check_transform(np.eye(3)), "err_matrix_shape"),
        (lambda: euler_from_rotation(np.eye(3), "ZXZ"), "err_euler_convention"),
        (lambda: intrinsics_from({"fx": -1}), "err_camera_invalid"),
        (lambda: read_param_txt("1 2 3\n"), "err_param_txt_count"),
        (lambda: SolveOptions(fit_board=1), "err_option_bool"),
        (lambda: Settings(source="usb"), "err_setting_source"),
        (lambda: Settings(port=70000), "err_setting_port"),
    ]


def test_converted_refusals_carry_a_code_and_read_in_both_languages():
    for make, code in _refusals():
        with pytest.raises(InvalidInputError) as info:
            make()
        e = info.value
        assert e.fields["message_code"] == code, (code, e.message)
        body = e.to_dict()
        en, zh = catalog.render_item(body, "en"), catalog.render_item(body, "zh-CN")
        assert en == e.message and not re.search(r"\{\w+\}", en + zh), (en, zh)
        assert re.search(r"[\u4e00-\u9fff]", zh) and zh != en, zh
    with pytest.raises(ValueError):  # still a ValueError for callers that catch one
        _refusals()[-1][0]()


def _english_hints(tree: ast.AST) -> list[int]:
    """Lines where a call passes ``hint=`` a non-empty string literal or an f-string."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            for k in node.keywords:
                v = k.value
                if k.arg == "hint" and (isinstance(v, ast.JoinedStr) or (
                        isinstance(v, ast.Constant) and isinstance(v.value, str) and v.value)):
                    out.append(node.lineno)
    return out


def test_no_hint_is_written_in_english_beside_the_catalog():
    """A hint is a sentence too: ``hint_items=[sentence(code)]`` or ``hint_code=``, never
    ``hint="…English…"`` (the browser and the zh-CN report could not translate it)."""
    found = [f"{p.relative_to(ROOT)}:{line}" for p in SOURCES
             for line in _english_hints(ast.parse(p.read_text(encoding="utf-8")))]
    assert not found, f"English hints without a code: {found}"
    assert _english_hints(ast.parse('raise X(message_code="a", hint="do this")')) == [1]


def test_no_finding_writes_its_english_beside_the_catalog():
    """A ``Diagnostic`` (a solve finding) is rendered from its code and params: its message
    argument stays empty, so the English is written once, in the catalog."""
    found = []
    for p in SOURCES:
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            f = node.func if isinstance(node, ast.Call) else None
            if getattr(f, "id", getattr(f, "attr", None)) != "Diagnostic":
                continue
            msg = node.args[2] if len(node.args) > 2 else next(
                (k.value for k in node.keywords if k.arg == "message"), None)
            if isinstance(msg, ast.JoinedStr) or (
                    isinstance(msg, ast.Constant) and isinstance(msg.value, str) and msg.value):
                found.append(f"{p.relative_to(ROOT)}:{node.lineno}")
    assert not found, f"findings with their English beside the catalog code: {found}"
