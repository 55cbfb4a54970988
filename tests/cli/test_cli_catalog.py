"""cli/ speaks only the catalog: no English sentence written in cli/*.py reaches the operator.

Read statically (AST) from cli/*.py:

- every catalog code the CLI names (``say(code, ...)``, ``message_code=``, ``hint_code=``)
  exists in en and zh-CN, and a call with literal params passes every placeholder;
- no string literal with an English word is printed or raised: the arguments of ``print``,
  ``sys.stdout/stderr.write``, ``parser.error``, ``argparse.ArgumentTypeError`` and of the
  error types (``CommandError``, ``CalibError``, ``InvalidInputError``), and their
  ``message=``/``hint=`` keywords, may hold only punctuation, numbers and layout around
  computed text (f-string parts included);
- no sentence-like literal (two English words) anywhere else in cli/ either (a message
  assembled in a variable first), command lines given as params aside (``"gantrycal db
  upgrade"``, ``"make run PORT=…"``: typed as they are in every language).

Allowed English: argparse's help texts (``help=``, ``description=``, ``metavar=``, the
``add_parser``/``add_argument`` arguments) and docstrings. They stay English, as argparse's
own usage errors do (docs/user-guide.md says so).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from calib_core import catalog

ROOT = Path(__file__).resolve().parents[2]
SOURCES = sorted((ROOT / "cli").glob("*.py"))

SPEAKING = {"print", "write", "error", "ArgumentTypeError", "CommandError", "CalibError",
            "InvalidInputError"}
ARGPARSE = {"add_argument", "add_parser", "add_subparsers", "set_defaults", "ArgumentParser",
            "add_argument_group", "Parser"}
HELP_KEYWORDS = {"help", "description", "metavar", "epilog", "usage", "prog"}
WORD = re.compile(r"[A-Za-z]{3,}")
SENTENCE = re.compile(r"[A-Za-z]{3,}[ ,:]+[A-Za-z]{3,}")
COMMAND = re.compile(r"(gantrycal|make) ")


def _name(call: ast.Call) -> str:
    f = call.func
    return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""


def _literal_parts(node: ast.AST) -> list[str]:
    """The literal text of a str constant, an f-string's constant parts, a concatenation or a
    conditional of them; computed parts (names, calls, subscripts) are not literal."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, ast.JoinedStr):
        return [v.value for v in node.values if isinstance(v, ast.Constant)]
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return _literal_parts(node.left) + _literal_parts(node.right)
    if isinstance(node, ast.IfExp):
        return _literal_parts(node.body) + _literal_parts(node.orelse)
    return []


def _docstrings(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.FunctionDef | ast.ClassDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def english_literals(source: str, where: str = "<src>") -> list[str]:
    """Where ``source`` prints or raises an English literal, or holds a sentence literal."""
    tree = ast.parse(source)
    skip = _docstrings(tree)
    hits = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        name = _name(node)
        if name in ARGPARSE:
            skip |= {id(n) for n in ast.walk(node)}
            continue
        skip |= {id(n) for k in node.keywords if k.arg in HELP_KEYWORDS
                 for n in ast.walk(k.value)}
        if name in SPEAKING:
            args = [*node.args, *(k.value for k in node.keywords if k.arg in ("message",
                                                                              "hint"))]
            for a in args:
                if any(WORD.search(t) for t in _literal_parts(a)):
                    hits.append(f"{where}:{a.lineno} {name}(…{ast.unparse(a)[:60]}…)")
    for node in ast.walk(tree):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and id(node) not in skip and SENTENCE.search(node.value)
                and not COMMAND.match(node.value)):
            hits.append(f"{where}:{node.lineno} {node.value[:60]!r}")
    return sorted(set(hits))


def test_the_checker_finds_english():
    """The check can fail: each way of writing English is caught, the catalog's way is not."""
    assert english_literals('print(f"wrote {path}")')
    assert english_literals('print("error: " + text)')
    assert english_literals('raise CommandError(message="no such calibration")')
    assert english_literals('import sys\nsys.stderr.write(f"{n} stations read\\n")')
    assert english_literals('msg = "cannot open the store"\nprint(msg)')
    assert english_literals('parser.error("give --out")')
    assert not english_literals('print(say("cli_wrote", path=str(p)))')
    assert not english_literals('print(f"  {mark} {text}")')
    assert not english_literals('say("cli_db_behind", command="gantrycal db upgrade")')
    assert not english_literals('p.add_argument("--out", help="output file (default stdout)")')
    assert not english_literals('def f():\n    """Write the report and say so."""')


def test_cli_prints_and_raises_no_english_literal():
    hits = [h for p in SOURCES
            for h in english_literals(p.read_text(encoding="utf-8"), str(p.relative_to(ROOT)))]
    assert not hits, hits


def _codes_used():
    """(file:line, code or regex of an f-string code, literal param names or None)."""
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.Call):
                continue
            where = f"{path.relative_to(ROOT)}:{node.lineno}"
            kw = {k.arg: k.value for k in node.keywords if k.arg}
            splat = any(k.arg is None for k in node.keywords)
            pairs = []
            if _name(node) == "say" and node.args:
                pairs.append((node.args[0], None if splat else set(kw)))
            for code_kw, params_kw in (("message_code", "params"), ("hint_code", "hint_params")):
                if code_kw in kw:
                    p = kw.get(params_kw)
                    names = (set() if p is None else {k.value for k in p.keys}
                             if isinstance(p, ast.Dict) and all(
                                 isinstance(k, ast.Constant) for k in p.keys) else None)
                    pairs.append((kw[code_kw], names))
            for code, names in pairs:
                if isinstance(code, ast.Constant) and isinstance(code.value, str):
                    yield where, re.escape(code.value), names
                elif isinstance(code, ast.JoinedStr):
                    yield where, "".join(re.escape(v.value) if isinstance(v, ast.Constant)
                                         else r"\w+" for v in code.values), None


def test_every_cli_code_is_in_both_catalogs_with_its_placeholders():
    en, zh = catalog.templates("en"), catalog.templates("zh-CN")
    uses = list(_codes_used())
    assert len(uses) > 70, len(uses)
    problems = []
    for where, pattern, names in uses:
        matches = [c for c in en if re.fullmatch(pattern, c)]
        if not matches or any(c not in zh for c in matches):
            problems.append((where, pattern, "not in both catalogs"))
        elif names is not None and not catalog.placeholders(en[matches[0]]) <= names:
            problems.append((where, matches[0], sorted(catalog.placeholders(en[matches[0]])),
                             sorted(names)))
    assert not problems, problems
