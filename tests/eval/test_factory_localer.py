"""The eval configuration's Localer: the shipped feature mean by default, none, or a file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from himemvln.errors import ConfigError
from himemvln.eval.config import load_config
from himemvln.eval.factory import build_agent
from himemvln.memory.feature_means import save_feature_mean, shipped_feature_mean


def localer_config(*overrides: str):  # type: ignore[no-untyped-def]
    return build_agent(load_config(None, list(overrides))).localer.config


def test_default_agent_removes_the_shipped_mean_and_starts_at_0_85() -> None:
    cfg = localer_config()
    shipped = shipped_feature_mean("efficientnet-lite0")
    assert cfg.feature_mean is not None and np.array_equal(cfg.feature_mean, shipped)
    assert cfg.schedule.threshold(0) == pytest.approx(0.85)
    assert localer_config("localer.initial_threshold=0.9").schedule.threshold(0) == 0.9


def test_feature_mean_none_or_a_file(tmp_path: Path) -> None:
    assert localer_config("localer.feature_mean=none").feature_mean is None
    path = save_feature_mean(tmp_path / "m.npy", np.full(1280, 0.02, dtype=np.float32))
    assert float(localer_config(f"localer.feature_mean={path}").feature_mean[0]) == pytest.approx(0.02)
    with pytest.raises(ConfigError, match="missing.npy"):
        localer_config(f"localer.feature_mean={tmp_path / 'missing.npy'}")
