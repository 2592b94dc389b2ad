"""Location embeddings from the 12 per-view embeddings of a panorama.

e_t = Norm(sum_{d in D_k} w_d * Norm(phi(I_t^d))): each view embedding is normalised first so a
view with a large activation norm (a bright window, a textured wall) cannot dominate the sum,
then the weighted sum is normalised again so cosine similarity is a plain dot product.

The paper gives no numbers. The default is a forward-biased fan of five views, -60..+60 deg
(view k looks at heading + k*30 deg CCW, so the fan is views 10, 11, 0, 1, 2), with weights
1.0 / 0.7 / 0.35 falling off from the front: the front view carries about a third of the mass,
enough to make the embedding say "where I am looking" while the flanks smooth over the 30 deg
quantisation of headings between two visits of the same place.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from himemvln.core.geometry import NUM_VIEWS

_EPS = 1e-12


@dataclass(frozen=True)
class ViewWeights:
    """Which views enter a location embedding and with what weight.

    ``offsets[i]`` is a view offset from the centre view (+1 = 30 deg to the left, -1 = 30 deg
    to the right), ``weights[i]`` its weight. Offsets must be distinct modulo 12.
    """

    offsets: tuple[int, ...] = (0, 1, -1, 2, -2)
    weights: tuple[float, ...] = (1.0, 0.7, 0.7, 0.35, 0.35)

    def __post_init__(self) -> None:
        if len(self.offsets) != len(self.weights) or not self.offsets:
            raise ValueError(
                f"ViewWeights: offsets {self.offsets} and weights {self.weights} must be "
                "non-empty and of the same length"
            )
        if len({o % NUM_VIEWS for o in self.offsets}) != len(self.offsets):
            raise ValueError(f"ViewWeights: offsets {self.offsets} repeat a view modulo 12")
        if any(w < 0 for w in self.weights) or sum(self.weights) <= 0:
            raise ValueError(f"ViewWeights: weights {self.weights} must be >= 0, sum > 0")

    @classmethod
    def uniform(cls) -> ViewWeights:
        """All 12 views, equal weights: a heading-invariant embedding (for comparison)."""
        return cls(offsets=tuple(range(NUM_VIEWS)), weights=(1.0,) * NUM_VIEWS)

    def vector(self, centre: int = 0) -> np.ndarray:
        """Weights as a length-12 vector over views, the fan centred on view ``centre``."""
        w = np.zeros(NUM_VIEWS, dtype=np.float32)
        for offset, weight in zip(self.offsets, self.weights, strict=True):
            w[(centre + offset) % NUM_VIEWS] = weight
        return w

    def matrix(self, centres: Sequence[int]) -> np.ndarray:
        """``[len(centres), 12]`` weight rows, one fan per centre view."""
        return np.stack([self.vector(c) for c in centres]) if centres else np.zeros((0, 12))

    def describe(self) -> str:
        parts = [f"{o * 30:+d}deg:{w:g}" for o, w in zip(self.offsets, self.weights, strict=True)]
        return " ".join(parts)


def normalize_rows(x: np.ndarray) -> np.ndarray:
    """Rows scaled to unit L2 norm (zero rows stay zero)."""
    x = np.asarray(x, dtype=np.float32)
    norms = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.maximum(norms, _EPS)


def check_view_embeddings(view_embeddings: np.ndarray) -> np.ndarray:
    """Validate ``[12, D]`` finite embeddings and return them normalised per view, float32."""
    v = np.asarray(view_embeddings)
    if v.ndim != 2 or v.shape[0] != NUM_VIEWS or v.shape[1] == 0:
        raise ValueError(f"view_embeddings must be [12, D] (one row per view), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("view_embeddings contain NaN or inf; check the image encoder output")
    return normalize_rows(v)


def fan_embeddings(
    view_embeddings: np.ndarray, weights: ViewWeights, centres: Sequence[int]
) -> np.ndarray:
    """``[len(centres), D]`` unit embeddings, one forward-biased fan per centre view.

    One small matmul: the per-view normalisation happens once for all centres.
    """
    views = check_view_embeddings(view_embeddings)
    return normalize_rows(weights.matrix(centres).astype(np.float32) @ views)


def location_embedding(
    view_embeddings: np.ndarray, weights: ViewWeights | None = None
) -> np.ndarray:
    """e_t: the fan centred on the front view (view 0), unit norm, shape ``[D]``."""
    return fan_embeddings(view_embeddings, weights or ViewWeights(), [0])[0]
