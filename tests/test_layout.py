"""The layering of ARCHITECTURE.md, checked on the source: imports point downward only."""

from __future__ import annotations

import ast
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "himemvln"

# package -> the himemvln packages it may import (itself, errors and core are always allowed)
ALLOWED: dict[str, set[str]] = {
    "core": set(),
    "perception": set(),
    "memory": set(),
    "navigator": set(),
    "agent": {"perception", "memory", "navigator"},
    "envs": set(),
    "datasets": {"envs"},
}


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return {m.split(".")[1] for m in out if m.startswith("himemvln.") and m.count(".") >= 1}


def test_imports_point_downward() -> None:
    problems = []
    for package, allowed in ALLOWED.items():
        for path in (SRC / package).rglob("*.py"):
            bad = _imports(path) - allowed - {package, "errors", "core"}
            if bad:
                problems.append(f"{path.relative_to(ROOT)} imports {sorted(bad)}")
    assert not problems, "\n".join(problems)


def test_core_imports_numpy_only() -> None:
    for path in (SRC / "core").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [
                    node.module or ""]  # fmt: skip
                for name in names:
                    top = name.split(".")[0]
                    assert top in {"numpy", "himemvln", "__future__", "math", "collections",
                                   "dataclasses", "typing"}, (path, name)  # fmt: skip


def test_test_modules_have_unique_basenames() -> None:
    # pytest's default import mode puts each test folder on sys.path: equal basenames collide
    names = Counter(p.name for p in (ROOT / "tests").rglob("*.py") if p.name != "conftest.py")
    assert [n for n, c in names.items() if c > 1] == []
