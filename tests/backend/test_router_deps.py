"""Routers hold HTTP only: they take the service part they need (backend/deps.py), never the
whole service, the store or anyone's private members (#13 point 3)."""

from __future__ import annotations

import ast
from pathlib import Path

ROUTERS = Path(__file__).resolve().parents[2] / "backend" / "routers"


def _offences(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            if node.attr == "store" or node.attr == "service":
                out.append(f"{path.name}:{node.lineno}: .{node.attr}")
            elif node.attr.startswith("_") and not node.attr.startswith("__"):
                out.append(f"{path.name}:{node.lineno}: private .{node.attr}")
        elif isinstance(node, ast.ImportFrom) and node.module in ("service", "store") \
                and node.level == 2:
            out.append(f"{path.name}:{node.lineno}: imports backend.{node.module}")
        elif isinstance(node, ast.Name) and node.id == "service":
            out.append(f"{path.name}:{node.lineno}: Depends(service)")
    return out


def test_routers_take_narrow_dependencies():
    files = sorted(ROUTERS.glob("*.py"))
    assert len(files) >= 14, files
    offences = [o for f in files for o in _offences(f)]
    assert not offences, offences


def test_the_check_sees_an_offence(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from ..service import Service\n"
                   "def f(svc=Depends(service)):\n    return svc.store.x, svc._cal_cache\n")
    found = _offences(bad)
    assert len(found) == 4, found
