"""A tiny house split (2 houses x 2 episodes) for fast eval runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from himemvln.cli.main import main


@pytest.fixture(scope="session")
def mini_split(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("mini_split")
    argv = ["episodes", "generate", "--houses", "2", "--per-house", "2", "--seed", "4242",
            "--out", str(out), "--name", "mini"]  # fmt: skip
    assert main(argv) == 0
    return {
        "episodes": out / "mini.json.gz",
        "gt": out / "mini_gt.json.gz",
        "houses": out / "houses",
    }
