"""The eval configuration's Localer: the shipped feature space by default, none, or a file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from himemvln.errors import ConfigError
from himemvln.eval.config import load_config
from himemvln.eval.factory import build_agent
from himemvln.memory import ThresholdSchedule
from himemvln.memory.feature_space import FeatureSpace


def localer_config(*overrides: str):  # type: ignore[no-untyped-def]
    return build_agent(load_config(None, list(overrides))).localer.config


def test_default_agent_uses_the_shipped_space_and_the_ring_schedule() -> None:
    cfg = localer_config()
    assert cfg.feature_space is not None and cfg.feature_space.dim == 256
    # the ring Localer's schedule, fitted on house-train; the paper's starts at 0.85
    assert cfg.ring_matching
    assert cfg.schedule.threshold(0) == pytest.approx(ThresholdSchedule().thresholds[0])
    paper = localer_config("localer.ring_matching=false", "localer.initial_threshold=0.85")
    assert not paper.ring_matching and paper.schedule.threshold(0) == pytest.approx(0.85)
    assert localer_config("localer.initial_threshold=0.9").schedule.threshold(0) == 0.9


def test_feature_space_none_or_a_file(tmp_path: Path) -> None:
    assert localer_config("localer.feature_space=none").feature_space is None
    path = FeatureSpace(np.full(1280, 0.02, dtype=np.float32)).save(tmp_path / "m.npz")
    space = localer_config(f"localer.feature_space={path}").feature_space
    assert space is not None and space.basis is None
    assert float(space.mean[0]) == pytest.approx(0.02)
    with pytest.raises(ConfigError, match="missing.npz"):
        localer_config(f"localer.feature_space={tmp_path / 'missing.npz'}")
