"""The mean view embedding of an image encoder, which the Localer removes before comparing.

A mean belongs to one encoder (its dimension and its feature space). The package ships the
mean of the default encoder, measured on rendered walks of ``house-train`` (never the split we
report on) by ``himemvln calibrate-localer --split house-train --save-mean FILE``; for other
encoders (open_clip checkpoints, a real-scene domain) the same command writes one, and the
eval configuration takes its path (``localer.feature_mean``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from himemvln.errors import ConfigError

SHIPPED_DIR = "data"
SUFFIX = ".mean.npy"


def shipped_feature_mean(encoder_name: str) -> np.ndarray | None:
    """The packaged mean of ``encoder_name``, or ``None`` when the package has none."""
    path = resources.files("himemvln.memory").joinpath(SHIPPED_DIR, encoder_name + SUFFIX)
    if not path.is_file():
        return None
    with path.open("rb") as fh:
        return _checked(np.load(fh), str(path))


def load_feature_mean(path: str | Path) -> np.ndarray:
    """A mean written by :func:`save_feature_mean`; a clear error if it is not one."""
    p = Path(path)
    try:
        data = np.load(p)
    except (OSError, ValueError) as exc:
        raise ConfigError(
            f"{p}: cannot read a feature mean ({exc}); write one with "
            "'himemvln calibrate-localer --encoder NAME --save-mean FILE'"
        ) from exc
    return _checked(data, str(p))


def save_feature_mean(path: str | Path, mean: np.ndarray) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    np.save(p, _checked(np.asarray(mean, dtype=np.float32), str(p)))
    return p


def mean_view_embedding(views: np.ndarray) -> np.ndarray:
    """``[D]``: the mean of ``[..., D]`` view embeddings, each normalised first."""
    v = np.asarray(views, dtype=np.float64).reshape(-1, np.shape(views)[-1])
    v = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    return v.mean(axis=0).astype(np.float32)


def _checked(data: np.ndarray, where: str) -> np.ndarray:
    if data.ndim != 1 or data.size == 0 or not np.all(np.isfinite(data)):
        raise ConfigError(
            f"{where}: a feature mean must be a finite 1-D array [D], got shape {data.shape}"
        )
    return data.astype(np.float32)
