"""Location embeddings from the 12 per-view embeddings of a panorama.

e_t = Norm(sum_{d in D_k} w_d * Norm(phi(I_t^d))): each view embedding is normalised first so a
view with a large activation norm (a bright window, a textured wall) cannot dominate the sum,
then the weighted sum is normalised again so cosine similarity is a plain dot product. Before
that, the Localer removes the encoder's mean view embedding (``centre_views``) and projects on
its top principal directions (both ship with the package for the default encoder, see
:mod:`himemvln.memory.feature_space`), so that its thresholds (the paper's 0.85) mean the same
for any encoder.

The paper gives no numbers; these come from ``himemvln calibrate-localer`` (house-val, 20
episodes, EfficientNet-Lite0). Two fans, because the two questions differ:

* Location (``LOCATION_WEIGHTS``): all 12 views, the front weighted 1.0 falling as
  (1 + cos) / 2 to 0.6 behind. Revisits come back from other headings (an agent that
  backtracks faces the other way), and a -60..+60 deg fan (views 10, 11, 0, 1, 2; view k looks
  at heading + k*30 deg CCW) then sees another scene: revisit F1 0.58 at its best threshold
  with that fan, 0.87 with this ring (uniform weights: 0.88), which keeps the front highest.
* Candidates (``CANDIDATE_WEIGHTS``): the -60..+60 deg fan 1.0 / 0.7 / 0.35 centred on the
  candidate's view, since it must say what lies in *that* direction: it ranks candidates
  leading to a visited place above those leading somewhere new with AUC 0.82 (0.77 for the
  single view, 0.73 for the ring).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from himemvln.core.geometry import NUM_VIEWS
from himemvln.errors import ConfigError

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
    def ring(cls, back_weight: float) -> ViewWeights:
        """All 12 views, weight 1 at the front falling as (1 + cos) / 2 to ``back_weight``."""
        weights = tuple(
            round(back_weight + (1.0 - back_weight) * (1.0 + math.cos(k * math.pi / 6)) / 2, 4)
            for k in range(NUM_VIEWS)
        )
        return cls(offsets=tuple(range(NUM_VIEWS)), weights=weights)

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
        if len(self.offsets) == NUM_VIEWS:
            w = self.vector(0)
            return f"12 views: front {w[0]:g}, sides {w[3]:g}/{w[9]:g}, back {w[6]:g}"
        parts = [f"{o * 30:+d}deg:{w:g}" for o, w in zip(self.offsets, self.weights, strict=True)]
        return " ".join(parts)


LOCATION_WEIGHTS = ViewWeights.ring(0.6)
CANDIDATE_WEIGHTS = ViewWeights()

# How much of the encoder's mean view embedding ``centre_views`` removes. Measured with
# ``himemvln calibrate-localer`` (EfficientNet-Lite0, house-val): 0.9 and 1.0 give the same
# revisit F1 at the paper's schedule; 0.9 keeps a little of the shared direction, so two
# near-featureless views (blank walls) stay similar instead of turning into noise.
CENTRE_SCALE = 0.9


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


def centre_views(
    view_embeddings: np.ndarray, mean: np.ndarray, scale: float = CENTRE_SCALE
) -> np.ndarray:
    """``[..., D]`` view embeddings, each normalised, minus ``scale`` times the encoder's mean
    view embedding (itself a mean of normalised views).

    Pooled CNN features are all positive and share one large common direction, so any two
    views of a house have cosine ~0.88 and a threshold of 0.85 merges every room. Removing the
    mean spreads the cosines over [-1, 1] (same place ~0.9+, different rooms ~0.3-0.6), which
    is where the paper's schedule (0.85 while the graph is sparse) separates them.
    """
    v = np.asarray(view_embeddings, dtype=np.float32)
    m = np.asarray(mean, dtype=np.float32).reshape(-1)
    if v.shape[-1] != m.shape[0]:
        raise ConfigError(
            f"feature mean has {m.shape[0]} dims but the encoder gives {v.shape[-1]}: use the "
            "feature space of this encoder (himemvln calibrate-localer --encoder NAME "
            "--save-feature-space FILE.npz, then localer.feature_space=FILE.npz) or none"
        )
    return normalize_rows(normalize_rows(v) - np.float32(scale) * m)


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
    return fan_embeddings(view_embeddings, weights or LOCATION_WEIGHTS, [0])[0]
