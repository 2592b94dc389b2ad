"""Fixtures of the language tests: the real R2R-CE instructions and the hand labels."""

from __future__ import annotations

from pathlib import Path

import pytest

from himemvln.datasets.instruction_report import Label, load_labels
from himemvln.datasets.r2r import load_episodes

DATA = Path(__file__).parent / "data"
UNSEEN_LABELS = Path(__file__).parents[1] / "memory" / "data" / "final_targets.json"


@pytest.fixture(scope="session")
def train_texts(r2r_dir: Path) -> dict[str, str]:
    return {e.episode_id: e.instruction.text for e in load_episodes(r2r_dir / "train.json.gz")}


@pytest.fixture(scope="session")
def val_seen_texts(r2r_dir: Path) -> dict[str, str]:
    return {e.episode_id: e.instruction.text for e in load_episodes(r2r_dir / "val_seen.json.gz")}


@pytest.fixture(scope="session")
def unseen_texts(r2r_episodes_path: Path) -> dict[str, str]:
    return {e.episode_id: e.instruction.text for e in load_episodes(r2r_episodes_path)}


@pytest.fixture(scope="session")
def train_labels() -> dict[str, Label]:
    return load_labels(DATA / "train_labels.json")


@pytest.fixture(scope="session")
def val_seen_labels() -> dict[str, Label]:
    return load_labels(DATA / "val_seen_labels.json")


@pytest.fixture(scope="session")
def unseen_labels() -> dict[str, Label]:
    return load_labels(UNSEEN_LABELS)
