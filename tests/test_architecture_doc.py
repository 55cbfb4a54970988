"""docs/architecture.md shows the layout as it is: one line per module (issue 13, done-when).

Every Python module of calib_core/, backend/ and cli/ and every page, script and style sheet of
frontend/ has a line in the layout block, under its folder (a package's line stands for its
``__init__.py``); every module the block names exists. Read from the block's indentation: a
name ending in ``/`` opens a folder for the lines indented below it.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("calib_core", "backend", "cli", "frontend")
FRONTEND_FILES = (".js", ".html", ".css")


def _layout_block() -> list[str]:
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    section = text.split("## Layout", 1)[1]
    return section.split("```", 2)[1].splitlines()[1:]


def documented() -> set[str]:
    """Paths (``backend/routers/plan.py``, ``calib_core/formats/``) the layout lines name."""
    out: set[str] = set()
    stack: list[tuple[int, str]] = []  # (indent, folder path with /)
    for line in _layout_block():
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        # the names come first, then two or more spaces and the description
        head = re.split(r"\s{2,}", line.strip(), maxsplit=1)[0]
        names = re.findall(r"[\w.-]+/?", head)
        while stack and stack[-1][0] >= indent:
            stack.pop()
        parent = stack[-1][1] if stack else ""
        for name in names:
            out.add(parent + name)
        if len(names) == 1 and names[0].endswith("/"):
            stack.append((indent, parent + names[0]))
    return out


def modules() -> set[str]:
    found = set()
    for pkg in PACKAGES:
        for p in (ROOT / pkg).rglob("*"):
            if "__pycache__" in p.parts or not p.is_file():
                continue
            rel = p.relative_to(ROOT).as_posix()
            if p.suffix == ".py" and p.name != "__init__.py":
                found.add(rel)
            elif p.name == "__init__.py":
                found.add(rel.removesuffix("__init__.py"))  # the package's own line
            elif pkg == "frontend" and p.suffix in FRONTEND_FILES:
                found.add(rel)
    return found


def test_every_module_has_a_line_in_docs_architecture():
    doc = documented()
    missing = sorted(m for m in modules() if m not in doc)
    assert not missing, f"add a line per module to docs/architecture.md: {missing}"


def test_every_module_the_layout_names_exists():
    ghosts = sorted(p for p in documented() if p.startswith(PACKAGES)
                    and (p.endswith((".py", *FRONTEND_FILES)) or p.endswith("/"))
                    and not (ROOT / p).exists())
    assert not ghosts, f"docs/architecture.md names what is not there: {ghosts}"
