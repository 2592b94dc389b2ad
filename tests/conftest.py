"""Shared fixtures. The real R2R-CE files live in ../shared/data/r2r_ce (CI has them too)."""

from __future__ import annotations

from pathlib import Path

import pytest

from himemvln.cli.main import main

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_R2R = REPO_ROOT.parent / "shared" / "data" / "r2r_ce"


@pytest.fixture(scope="session")
def r2r_dir() -> Path:
    if not SHARED_R2R.is_dir():
        pytest.fail(f"the shared R2R-CE data is missing: expected {SHARED_R2R}")
    return SHARED_R2R


@pytest.fixture(scope="session")
def r2r_episodes_path(r2r_dir: Path) -> Path:
    return r2r_dir / "val_unseen_opennav100.json.gz"


@pytest.fixture(scope="session")
def r2r_gt_path(r2r_dir: Path) -> Path:
    return r2r_dir / "val_unseen_opennav100_gt.json.gz"


@pytest.fixture(scope="session")
def mini_split(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("mini_split")
    argv = [
        "episodes",
        "generate",
        "--houses",
        "2",
        "--per-house",
        "2",
        "--seed",
        "4242",
        "--out",
        str(out),
        "--name",
        "mini",
    ]
    assert main(argv) == 0
    return {
        "episodes": out / "mini.json.gz",
        "gt": out / "mini_gt.json.gz",
        "houses": out / "houses",
    }
