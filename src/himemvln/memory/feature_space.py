"""The space the Localer compares places in: the encoder's features, centred and reduced.

Two fixed, measured transforms of the per-view embeddings, fitted once per encoder:

* **Centring**: remove ``scale`` times the encoder's mean view embedding (see
  ``embedding.centre_views``), so cosines spread over [-1, 1] and the paper's thresholds (0.85
  while the graph is sparse) separate places. Raw pooled CNN features of one house are all
  alike (median cosine 0.88 between rooms).
* **Reduction**: project onto the top principal directions of the centred views. The Localer's
  step is one matmul over every stored node, memory-bound: 10,000 nodes x 1280 floats are 51 MB
  per step (~16 ms here); 256 directions keep 92 % of the variance, the same revisit F1
  (0.869 vs 0.866 on house-val) and make it 5x cheaper.

The package ships the space of the default encoder, fitted on rendered walks of
``house-train`` (never the split we report on) by ``himemvln calibrate-localer --split
house-train --save-feature-space FILE``; for other encoders (open_clip checkpoints) or domains
the same command writes one, and the eval configuration takes its path
(``localer.feature_space``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

from himemvln.errors import ConfigError
from himemvln.memory.embedding import CENTRE_SCALE, centre_views

SHIPPED_DIR = "data"
SUFFIX = ".features.npz"
DEFAULT_BASIS_DIM = 256


@dataclass(frozen=True, eq=False)
class FeatureSpace:
    """``mean`` [D] (of normalised views); ``basis`` [k, D] orthonormal rows, or None."""

    mean: np.ndarray
    basis: np.ndarray | None = None
    scale: float = CENTRE_SCALE

    def __post_init__(self) -> None:
        m = self.mean
        if m.ndim != 1 or m.size == 0 or not np.all(np.isfinite(m)):
            raise ConfigError(f"feature space: mean must be a finite [D] array, got {m.shape}")
        b = self.basis
        if b is not None and (b.ndim != 2 or b.shape[1] != m.size or not np.all(np.isfinite(b))):
            raise ConfigError(
                f"feature space: basis must be a finite [k, {m.size}] array, got {b.shape}"
            )

    @property
    def input_dim(self) -> int:
        return int(self.mean.size)

    @property
    def dim(self) -> int:
        """Width of the embeddings the Localer stores."""
        return int(self.basis.shape[0]) if self.basis is not None else self.input_dim

    def apply(self, view_embeddings: np.ndarray) -> np.ndarray:
        """``[..., D]`` encoder embeddings -> ``[..., dim]`` (centred, projected; not unit)."""
        v = centre_views(view_embeddings, self.mean, self.scale)
        return v if self.basis is None else (v @ self.basis.T).astype(np.float32)

    def describe(self) -> str:
        red = f", top {self.dim} directions" if self.basis is not None else ""
        return f"centred (scale {self.scale:g}){red}"

    @classmethod
    def fit(
        cls,
        view_embeddings: np.ndarray,
        basis_dim: int | None = DEFAULT_BASIS_DIM,
        scale: float = CENTRE_SCALE,
    ) -> FeatureSpace:
        """The mean of the normalised views, and the top ``basis_dim`` principal directions of
        the centred ones (None or >= D: no reduction)."""
        v = np.asarray(view_embeddings, dtype=np.float64).reshape(-1, np.shape(view_embeddings)[-1])
        v = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
        mean = v.mean(axis=0).astype(np.float32)
        if basis_dim is None or basis_dim >= v.shape[1]:
            return cls(mean, None, scale)
        if basis_dim < 1 or basis_dim > v.shape[0]:
            raise ConfigError(
                f"feature space: {basis_dim} directions need at least as many views "
                f"({v.shape[0]} given) and >= 1"
            )
        centred = centre_views(v.astype(np.float32), mean, scale).astype(np.float64)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        return cls(mean, vt[:basis_dim].astype(np.float32), scale)

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        arrays = {"mean": self.mean, "scale": np.float32(self.scale)}
        if self.basis is not None:
            arrays["basis"] = self.basis
        with p.open("wb") as fh:  # a file handle: np.savez would append ".npz" to other names
            np.savez(fh, **arrays)
        return p

    @classmethod
    def load(cls, path: str | Path) -> FeatureSpace:
        """A space written by :meth:`save`; a clear error naming the file if it is not one."""
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as data:
                mean = np.asarray(data["mean"], dtype=np.float32)
                basis = np.asarray(data["basis"], dtype=np.float32) if "basis" in data else None
                scale = float(data["scale"]) if "scale" in data else CENTRE_SCALE
        except (OSError, ValueError, KeyError, EOFError) as exc:
            raise ConfigError(
                f"{p}: not a feature space ({exc}); write one with 'himemvln calibrate-localer "
                "--encoder NAME --save-feature-space FILE.npz'"
            ) from exc
        try:
            return cls(mean, basis, scale)
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from exc


# Encoders the package ships a space for: a missing file is a broken install, not "no space".
SHIPPED_ENCODERS = ("efficientnet-lite0",)


def shipped_feature_space_path(encoder_name: str) -> Path | None:
    """The packaged space file of ``encoder_name``; None when the package ships none for it.

    Raises when the package should ship it and the install lacks it (a wheel built without
    its data files would otherwise compare raw features: other results, no error).
    """
    res = resources.files("himemvln.memory").joinpath(SHIPPED_DIR).joinpath(encoder_name + SUFFIX)
    path = Path(str(res))
    if path.is_file():
        return path
    if encoder_name in SHIPPED_ENCODERS:
        raise ConfigError(
            f"{path}: missing; the installed himemvln package lacks its Localer feature space "
            f"for {encoder_name} (a wheel or sdist built without its package data). Reinstall "
            "himemvln from a complete wheel or a source checkout (pip install -e .), or set "
            "localer.feature_space to a file written by 'himemvln calibrate-localer "
            "--save-feature-space'"
        )
    return None


@cache
def shipped_feature_space(encoder_name: str) -> FeatureSpace | None:
    """The packaged space of ``encoder_name``, or ``None`` when the package has none.

    Read once per process: the server builds an agent per episode. The arrays are made
    read-only, since every caller shares them.
    """
    path = shipped_feature_space_path(encoder_name)
    if path is None:
        return None
    space = FeatureSpace.load(path)
    for array in (space.mean, space.basis):
        if array is not None:
            array.flags.writeable = False
    return space


def resolve_feature_space(option: str | None, encoder_name: str) -> FeatureSpace | None:
    """What ``localer.feature_space`` / ``--feature-space`` name: None the space shipped for
    the encoder (None when there is none), ``"none"`` raw features, else a saved file."""
    if option is None:
        return shipped_feature_space(encoder_name)
    if option.lower() == "none":
        return None
    return FeatureSpace.load(option)
