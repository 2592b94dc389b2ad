"""The wheel carries every data file the code opens: a non-editable install must run the same
agent as a checkout (a wheel without the Localer's feature space used to fall back to raw
features with a warning and other results)."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from himemvln.eval.config import EvalConfig
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.provenance import data_files

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = REPO_ROOT / "src" / "himemvln"


def _package_data_files() -> list[str]:
    """Every file under src/himemvln that is not Python source (wheel-relative names)."""
    return sorted(
        str(p.relative_to(PACKAGE.parent))
        for p in PACKAGE.rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
    )


@pytest.fixture(scope="module")
def wheel_names(tmp_path_factory: pytest.TempPathFactory) -> set[str]:
    # built from a copy: an in-tree build would leave build/ and *.egg-info in the checkout
    tree = tmp_path_factory.mktemp("tree")
    shutil.copy(REPO_ROOT / "pyproject.toml", tree)
    shutil.copy(REPO_ROOT / "README.md", tree)
    shutil.copytree(
        REPO_ROOT / "src", tree / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info")
    )
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            str(tree),
            "-w",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    (wheel,) = out.glob("himemvln-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        return set(zf.namelist())


def test_every_package_data_file_is_in_the_wheel(wheel_names: set[str]) -> None:
    files = _package_data_files()
    assert "himemvln/memory/data/efficientnet-lite0.features.npz" in files
    missing = [f for f in files if f not in wheel_names]
    assert not missing, f"not in the wheel (add them to package-data in pyproject): {missing}"


def _resource_lookups() -> list[tuple[Path, str, list[str]]]:
    """Every ``resources.files("pkg").joinpath(...)`` in the source: (file, package, the
    literal path parts)."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "joinpath"
            ):
                continue
            inner = node.func.value
            if (
                isinstance(inner, ast.Call)
                and isinstance(inner.func, ast.Attribute)
                and inner.func.attr == "files"
                and inner.args
                and isinstance(inner.args[0], ast.Constant)
            ):
                parts = [a.value for a in node.args if isinstance(a, ast.Constant)]
                found.append((path, str(inner.args[0].value), [str(p) for p in parts]))
    return found


def test_every_file_opened_through_importlib_resources_is_in_the_wheel(
    wheel_names: set[str],
) -> None:
    lookups = _resource_lookups()
    assert {pkg for _, pkg, _ in lookups} >= {"himemvln.memory", "himemvln.navigator"}
    for source, package, parts in lookups:
        prefix = "/".join([*package.split("."), *parts[:1]])  # the folder the code reads
        on_disk = [f for f in _package_data_files() if f.startswith(prefix + "/")]
        assert on_disk, f"{source}: reads {prefix}/ but the package has no files there"
        assert all(f in wheel_names for f in on_disk), f"{source}: {prefix}/ not in the wheel"


def test_the_default_configuration_loads_only_shipped_or_installed_files(
    wheel_names: set[str],
) -> None:
    for config in (EvalConfig(), EvalConfig.model_validate({"navigator": {"kind": "llm"}})):
        dataset = EvalDataset("x", (), {}, Path("x.json.gz"), Path("x_gt.json.gz"), None)
        for role, path in data_files(config, dataset).items():
            resolved = path.resolve()
            if PACKAGE in resolved.parents:  # shipped by this package: must be in the wheel
                name = str(resolved.relative_to(PACKAGE.parent))
                assert name in wheel_names, f"{role}: {name} is not in the wheel"
            elif role not in ("episodes", "gt"):  # from another installed package
                assert resolved.is_file(), f"{role}: {resolved} missing"
