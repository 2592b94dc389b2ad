"""Removing the encoder's mean view embedding: what it fixes, the shipped mean, bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from himemvln.errors import ConfigError
from himemvln.memory import Localer, LocalerConfig
from himemvln.memory.embedding import centre_views
from himemvln.memory.feature_means import (
    load_feature_mean,
    mean_view_embedding,
    save_feature_mean,
    shipped_feature_mean,
)

D = 32
RNG = np.random.default_rng(7)
COMMON = np.abs(RNG.normal(size=D)) * 3.0  # the shared direction of all-positive features


def place(seed: int) -> np.ndarray:
    """12 views of one place: the common part plus a place-specific part."""
    own = np.random.default_rng(seed).normal(size=D)
    return np.stack([COMMON + own + 0.05 * RNG.normal(size=D) for _ in range(12)])


def test_raw_features_merge_two_rooms_and_centred_ones_do_not() -> None:
    a, b = place(1), place(2)
    mean = mean_view_embedding(np.stack([place(s) for s in range(10, 40)]))
    raw = Localer(LocalerConfig())
    raw.localize(0, a)
    assert raw.localize(1, b).is_revisit  # cosine ~0.9: 0.85 calls room b room a
    centred = Localer(LocalerConfig(feature_mean=mean))
    centred.localize(0, a)
    second = centred.localize(1, b)
    assert not second.is_revisit and second.similarity < 0.5
    back = centred.localize(2, a + 0.05 * RNG.normal(size=(12, D)))
    assert back.is_revisit and back.node == 0  # the same place still matches


def test_centre_views_is_unit_norm_and_checks_the_dimension() -> None:
    v = centre_views(place(3), mean_view_embedding(place(4)))
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-5)
    with pytest.raises(ValueError, match="16 dims but the encoder gives 32"):
        centre_views(place(3), np.ones(16))


def test_shipped_mean_of_the_default_encoder() -> None:
    mean = shipped_feature_mean("efficientnet-lite0")
    assert mean is not None and mean.shape == (1280,) and np.all(np.isfinite(mean))
    # a mean of unit vectors of non-negative features: long, and all >= 0
    assert 0.5 < float(np.linalg.norm(mean)) < 1.0 and float(mean.min()) >= 0.0
    assert shipped_feature_mean("no-such-encoder") is None


def test_save_load_round_trip_and_bad_files(tmp_path: Path) -> None:
    m = mean_view_embedding(place(5))
    path = save_feature_mean(tmp_path / "enc.mean.npy", m)
    assert np.array_equal(load_feature_mean(path), m)
    bad = tmp_path / "bad.npy"
    bad.write_text("not numpy")
    with pytest.raises(ConfigError, match=r"bad\.npy.*--save-mean"):
        load_feature_mean(bad)
    np.save(tmp_path / "two_d.npy", np.ones((2, 3)))
    with pytest.raises(ConfigError, match="1-D array"):
        load_feature_mean(tmp_path / "two_d.npy")
