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
    "language": set(),
    "perception": set(),
    "memory": {"language"},
    "navigator": {"language"},
    "agent": {"language", "perception", "memory", "navigator"},
    "envs": set(),
    "datasets": {"envs", "language"},
    "eval": {"language", "perception", "memory", "navigator", "agent", "envs", "datasets"},
    "serve": {"language", "perception", "memory", "navigator", "agent", "envs", "datasets",
              "eval"},
    "bench": {"language", "perception", "memory", "navigator", "agent", "envs", "datasets",
              "eval", "serve"},
    "cli": {"language", "perception", "memory", "navigator", "agent", "envs", "datasets",
            "eval", "serve", "bench"},
}  # fmt: skip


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


def test_every_package_has_a_layer_rule() -> None:
    packages = {p.name for p in SRC.iterdir() if (p / "__init__.py").is_file()}
    assert packages - set(ALLOWED) == set()


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_only(tree: ast.Module) -> set[ast.AST]:
    """The nodes under ``if TYPE_CHECKING:`` (imports that never run)."""
    blocks = [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.If)
        and ast.unparse(n.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
    ]
    return {inner for block in blocks for stmt in block.body for inner in ast.walk(stmt)}


def _imported_modules(path: Path) -> set[str]:
    """Every himemvln module the file imports at run time, at module level or inside a
    function (not under ``if TYPE_CHECKING:``)."""
    out = set()
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _type_checking_only(tree)
    for node in ast.walk(tree):
        if node in skip:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)  # a submodule by name
    return {m for m in out if m.startswith("himemvln.")}


def test_no_import_cycle_between_modules() -> None:
    """Lazy imports included: a function-level import that closes a cycle (the eval factory
    and runner once imported each other) only hides it from the interpreter."""
    files = {_module_name(p): p for p in SRC.rglob("*.py") if p.name != "__init__.py"}
    graph = {m: (_imported_modules(p) & files.keys()) - {m} for m, p in files.items()}
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(module: str) -> list[str] | None:
        state[module] = 1
        path.append(module)
        for dep in sorted(graph[module]):
            if state.get(dep) == 1:
                return path[path.index(dep) :] + [dep]
            if dep not in state and (cycle := visit(dep)):
                return cycle
        state[module] = 2
        path.pop()
        return None

    for module in sorted(graph):
        if module not in state:
            cycle = visit(module)
            assert cycle is None, " -> ".join(cycle)


def test_no_package_imports_another_packages_private_names() -> None:
    problems = []
    for path in SRC.rglob("*.py"):
        package = path.relative_to(SRC).parts[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not (isinstance(node, ast.ImportFrom) and node.module and node.level == 0):
                continue
            parts = node.module.split(".")
            if parts[0] != "himemvln" or len(parts) < 2 or parts[1] == package:
                continue
            private = [a.name for a in node.names if a.name.startswith("_")]
            if private:
                problems.append(f"{path.relative_to(ROOT)} imports {node.module}: {private}")
    assert not problems, "\n".join(problems)


def test_core_imports_numpy_only() -> None:
    for path in (SRC / "core").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = (
                    [a.name for a in node.names]
                    if isinstance(node, ast.Import)
                    else [node.module or ""]
                )
                for name in names:
                    top = name.split(".")[0]
                    assert top in {
                        "numpy",
                        "himemvln",
                        "__future__",
                        "math",
                        "collections",
                        "dataclasses",
                        "typing",
                    }, (path, name)


def test_test_modules_have_unique_basenames() -> None:
    # pytest's default import mode puts each test folder on sys.path: equal basenames collide
    names = Counter(p.name for p in (ROOT / "tests").rglob("*.py") if p.name != "conftest.py")
    assert [n for n, c in names.items() if c > 1] == []
