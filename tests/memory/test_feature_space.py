"""The Localer's feature space: what centring fixes, the reduction, the shipped space, files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from himemvln.errors import ConfigError
from himemvln.memory import Localer, LocalerConfig
from himemvln.memory.embedding import centre_views
from himemvln.memory.feature_space import FeatureSpace, shipped_feature_space

D = 32
RNG = np.random.default_rng(7)
COMMON = np.abs(RNG.normal(size=D)) * 3.0  # the shared direction of all-positive features


def place(seed: int) -> np.ndarray:
    """12 views of one place: the common part plus a place-specific part."""
    own = np.random.default_rng(seed).normal(size=D)
    return np.stack([COMMON + own + 0.05 * RNG.normal(size=D) for _ in range(12)])


def training_views() -> np.ndarray:
    return np.stack([place(s) for s in range(10, 60)])


def test_raw_features_merge_two_rooms_and_centred_ones_do_not() -> None:
    a, b = place(1), place(2)
    raw = Localer(LocalerConfig())
    raw.localize(0, a)
    assert raw.localize(1, b).is_revisit  # cosine ~0.94: 0.85 calls room b room a
    for basis_dim in (None, 16):
        space = FeatureSpace.fit(training_views(), basis_dim)
        assert space.dim == (16 if basis_dim else D)
        centred = Localer(LocalerConfig(feature_space=space))
        centred.localize(0, a)
        second = centred.localize(1, b)
        assert not second.is_revisit and second.similarity < 0.6
        back = centred.localize(2, a + 0.05 * RNG.normal(size=(12, D)))
        assert back.is_revisit and back.node == 0  # the same place still matches
        assert centred.memory.embeddings().shape[1] == space.dim  # nodes stored reduced


def test_fit_gives_an_orthonormal_basis_of_the_centred_views() -> None:
    views = training_views()
    space = FeatureSpace.fit(views, 8)
    assert space.basis is not None and space.basis.shape == (8, D)
    assert np.allclose(space.basis @ space.basis.T, np.eye(8), atol=1e-5)
    # the first direction carries the most variance of the centred views
    c = centre_views(views.reshape(-1, D), space.mean)
    var = ((c @ space.basis.T) ** 2).mean(axis=0)
    assert list(var) == sorted(var, reverse=True)
    with pytest.raises(ConfigError, match="directions need"):
        FeatureSpace.fit(views[:1, :2], 8)


def test_centre_views_is_unit_norm_and_checks_the_dimension() -> None:
    v = centre_views(place(3), FeatureSpace.fit(place(4), None).mean)
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-5)
    with pytest.raises(ConfigError, match="16 dims but the encoder gives 32.*--save-feature-space"):
        centre_views(place(3), np.ones(16))


def test_shipped_space_of_the_default_encoder() -> None:
    space = shipped_feature_space("efficientnet-lite0")
    assert space is not None and space.input_dim == 1280 and space.dim == 256
    # a mean of unit vectors of non-negative features: long, and all >= 0
    assert 0.5 < float(np.linalg.norm(space.mean)) < 1.0 and float(space.mean.min()) >= 0.0
    out = space.apply(np.abs(RNG.normal(size=(12, 1280))))
    assert out.shape == (12, 256) and np.all(np.isfinite(out))
    assert shipped_feature_space("no-such-encoder") is None


def test_save_load_round_trip_and_bad_files(tmp_path: Path) -> None:
    space = FeatureSpace.fit(training_views(), 4)
    loaded = FeatureSpace.load(space.save(tmp_path / "enc.features.npz"))
    assert np.array_equal(loaded.mean, space.mean) and loaded.basis is not None
    assert np.array_equal(loaded.basis, space.basis) and loaded.scale == pytest.approx(space.scale)
    no_basis = FeatureSpace.load(FeatureSpace(space.mean).save(tmp_path / "mean-only.npz"))
    assert no_basis.basis is None and no_basis.dim == D
    bad = tmp_path / "bad.npz"
    bad.write_text("not numpy")
    with pytest.raises(ConfigError, match=r"bad\.npz.*--save-feature-space"):
        FeatureSpace.load(bad)
    np.savez(tmp_path / "wrong.npz", mean=np.ones(4), basis=np.ones((2, 3)))
    with pytest.raises(ConfigError, match=r"wrong\.npz.*basis must be"):
        FeatureSpace.load(tmp_path / "wrong.npz")
