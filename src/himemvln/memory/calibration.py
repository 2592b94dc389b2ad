"""Scoring the Localer's revisit decisions against positions (numpy only, no simulator).

A walk is the sequence of panoramas (as per-view embeddings) an agent saw and where it stood.
Step t is a *true revisit* when it stands within ``radius`` (0.5 m) of an earlier step of the
same walk. A revisit the Localer declares is correct when it is a true revisit and the node it
matched was visited within ``radius`` of here; a revisit to the wrong node counts as a false
positive *and* a missed revisit. ``himemvln calibrate-localer`` renders the walks; the tests
feed hand-made ones.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from himemvln.memory.embedding import ViewWeights, fan_embeddings
from himemvln.memory.localer import Localer, LocalerConfig, ThresholdSchedule
from himemvln.memory.ring import aligned_similarities

# metres: a step this close to an earlier one sees the same place (the Localer's ground truth);
# narrower than eval.metrics.AMNESIA_RADIUS (1.0 m, "came back" for the amnesia metrics)
TRUE_REVISIT_RADIUS = 0.5
_EPS = 1e-6  # "within 0.5 m" includes 0.5 m: walks of 1.0 and 1.5 m moves land exactly there


@dataclass(frozen=True, eq=False)
class Walk:
    """``views`` [T, 12, D] per-view embeddings, ``positions`` [T, 2] floor (x, z) metres,
    ``depth`` [T, 12, rows, cols] depth thumbnails (``memory.depth_signature``) or None."""

    name: str
    views: np.ndarray
    positions: np.ndarray
    depth: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.views.ndim != 3 or self.views.shape[1] != 12:
            raise ValueError(f"walk {self.name}: views must be [T, 12, D], got {self.views.shape}")
        if self.positions.shape != (self.views.shape[0], 2):
            raise ValueError(
                f"walk {self.name}: positions must be [T, 2] for T={self.views.shape[0]}, "
                f"got {self.positions.shape}"
            )
        if self.depth is not None and self.depth.shape[:2] != self.views.shape[:2]:
            raise ValueError(
                f"walk {self.name}: depth must be [T, 12, rows, cols] for T={len(self)}, "
                f"got {self.depth.shape}"
            )

    def __len__(self) -> int:
        return int(self.views.shape[0])


@dataclass(frozen=True)
class RevisitScores:
    """Counts over every step of every walk, and the derived rates."""

    steps: int
    true_revisits: int
    tp: int
    fp: int
    fn: int
    wrong_node: int  # declared revisits of a true revisit, but to a node far from here

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    def __add__(self, other: RevisitScores) -> RevisitScores:
        return RevisitScores(
            self.steps + other.steps,
            self.true_revisits + other.true_revisits,
            self.tp + other.tp,
            self.fp + other.fp,
            self.fn + other.fn,
            self.wrong_node + other.wrong_node,
        )

    def to_json(self) -> dict[str, float | int]:
        return {
            "steps": self.steps,
            "true_revisits": self.true_revisits,
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "wrong_node": self.wrong_node,
            "precision": round(self.precision, 4),
            "recall": round(self.recall, 4),
            "f1": round(self.f1, 4),
        }


EMPTY_SCORES = RevisitScores(0, 0, 0, 0, 0, 0)


def _distances(positions: np.ndarray) -> np.ndarray:
    diff = positions[:, None, :] - positions[None, :, :]
    return np.sqrt((diff**2).sum(-1))


def true_revisits(positions: np.ndarray, radius: float = TRUE_REVISIT_RADIUS) -> np.ndarray:
    """[T] bool: step t stands within ``radius`` of some earlier step."""
    d = _distances(np.asarray(positions, dtype=np.float64))
    earlier = np.tril(np.ones_like(d, dtype=bool), k=-1)
    return np.any((d <= radius + _EPS) & earlier, axis=1)


def score_walk(
    walk: Walk, config: LocalerConfig, radius: float = TRUE_REVISIT_RADIUS
) -> RevisitScores:
    """Run a fresh Localer along one walk and count its revisit decisions."""
    truth = true_revisits(walk.positions, radius)
    dist = _distances(walk.positions)
    localer = Localer(config)
    visits: list[list[int]] = []  # node -> steps it was visited at
    tp = fp = fn = wrong = 0
    for t in range(len(walk)):
        depth = walk.depth[t] if walk.depth is not None else None
        loc = localer.localize(t, walk.views[t], depth_thumbnail=depth)
        if loc.is_revisit:
            right = bool(truth[t]) and bool(
                min(dist[t, s] for s in visits[loc.node]) <= radius + _EPS
            )
            tp += right
            fp += not right
            fn += bool(truth[t]) and not right
            wrong += bool(truth[t]) and not right
            visits[loc.node].append(t)
        else:
            fn += bool(truth[t])
            visits.append([t])
    return RevisitScores(len(walk), int(truth.sum()), int(tp), int(fp), int(fn), int(wrong))


def score_walks(
    walks: Iterable[Walk], config: LocalerConfig, radius: float = TRUE_REVISIT_RADIUS
) -> RevisitScores:
    total = EMPTY_SCORES
    for walk in walks:
        total = total + score_walk(walk, config, radius)
    return total


def location_embeddings(walk: Walk, weights: ViewWeights) -> np.ndarray:
    """[T, D] e_t of every step of a walk."""
    return np.stack([fan_embeddings(v, weights, [0])[0] for v in walk.views])


def ring_similarity_matrix(walk: Walk, config: LocalerConfig) -> np.ndarray:
    """[T, T] aligned ring similarity (best cyclic shift) of every pair of steps, each ring
    built as the Localer builds it along the walk (per-house sums included)."""
    localer = Localer(config)
    rings = []
    for t in range(len(walk)):
        depth = walk.depth[t] if walk.depth is not None else None
        rings.append(localer.place_ring(walk.views[t], depth))
    stacked = np.stack(rings)
    weights = config.ring_weights.vector(0)
    sims = np.empty((len(walk), len(walk)), dtype=np.float32)
    for j in range(len(walk)):
        sims[:, j] = aligned_similarities(stacked, stacked[j], weights, config.cyclic_shifts)[0]
    return np.maximum(sims, sims.T)  # either one as the stored node: the better alignment


def pair_similarities(
    walks: Iterable[Walk],
    weights: ViewWeights,
    radius: float = TRUE_REVISIT_RADIUS,
    far: float = 2.0,
    config: LocalerConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The similarity of every pair of steps of a walk: same place (<= radius), near
    (between radius and ``far``: the ambiguous band), different place (> ``far``).

    The Localer's own measure: the ring's under ``config.ring_matching``, else cos(e_i, e_j)
    of the location embeddings of ``weights`` (also when ``config`` is None).
    """
    same, near, different = [], [], []
    for walk in walks:
        if config is not None and config.ring_matching:
            sims = ring_similarity_matrix(walk, config)
        else:
            e = location_embeddings(walk, weights)
            sims = e @ e.T
        d = _distances(walk.positions)
        iu = np.triu_indices(len(walk), k=1)
        s, dd = sims[iu], d[iu]
        same.append(s[dd <= radius + _EPS])
        near.append(s[(dd > radius + _EPS) & (dd <= far)])
        different.append(s[dd > far])

    def cat(parts: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.float32)

    return cat(same), cat(near), cat(different)


def best_pair_threshold(same: np.ndarray, different: np.ndarray) -> tuple[float, float]:
    """The threshold that best separates same-place from different-place pairs (by F1 of
    'same'), and that F1. Candidate thresholds are the observed similarities."""
    if same.size == 0:
        return 1.0, 0.0
    values = np.concatenate([same, different])
    labels = np.concatenate([np.ones(same.size, bool), np.zeros(different.size, bool)])
    order = np.argsort(-values, kind="stable")
    values, labels = values[order], labels[order]
    tp = np.cumsum(labels)
    fp = np.cumsum(~labels)
    f1 = 2 * tp / (tp + fp + same.size)
    best = int(np.argmax(f1))
    return float(values[best]), float(f1[best])


def sweep_constant_threshold(
    walks: Sequence[Walk],
    config: LocalerConfig,
    thresholds: Iterable[float],
    radius: float = TRUE_REVISIT_RADIUS,
) -> list[tuple[float, RevisitScores]]:
    """Localer scores with a constant threshold, for each threshold."""
    return [
        (
            float(t),
            score_walks(walks, replace(config, schedule=ThresholdSchedule.constant(t)), radius),
        )
        for t in thresholds
    ]


# -- the figures of calibrate-localer ---------------------------------------------------------
WEIGHT_PRESETS: dict[str, tuple[tuple[int, ...], tuple[float, ...]]] = {
    "front": ((0,), (1.0,)),
    "front3": ((0, 1, -1), (1.0, 0.5, 0.5)),
    "forward5": ((0, 1, -1, 2, -2), (1.0, 0.7, 0.7, 0.35, 0.35)),
    "wide": (
        tuple(range(-5, 7)),
        tuple(
            round(0.25 + 0.75 * (1 + math.cos(math.radians(30 * k))) / 2, 3) for k in range(-5, 7)
        ),
    ),
    "uniform": (tuple(range(12)), (1.0,) * 12),
}


def hist_edges(same: np.ndarray, different: np.ndarray, bins: int = 20) -> np.ndarray:
    """Bins from just below the 2nd percentile of all pairs up to 1: raw pooled features live
    in 0.7-1, centred ones spread down to ~0."""
    both = np.concatenate([same, different, [1.0]])
    lo = math.floor(float(np.percentile(both, 2)) * 20) / 20
    return np.round(np.linspace(lo, 1.0, bins + 1), 3)


def histogram(values: np.ndarray, edges: np.ndarray) -> list[int]:
    return np.histogram(values, bins=edges)[0].astype(int).tolist()


def measure(walks: Sequence[Walk], weights: ViewWeights, config: LocalerConfig) -> dict[str, Any]:
    """Every figure for one set of view weights: distributions, thresholds, scores
    (``"_arrays"``: the same / near / different pair similarities, for histograms)."""
    cfg = replace(config, view_weights=weights)
    same, near, diff = pair_similarities(walks, weights, config=cfg)
    theta_pairs, f1_pairs = best_pair_threshold(same, np.concatenate([near, diff]))
    sweep = sweep_constant_threshold(walks, cfg, np.round(np.arange(0.30, 0.995, 0.01), 3))
    best_t, best_s = max(sweep, key=lambda ts: (ts[1].f1, -abs(ts[0] - 0.85)))
    scores = score_walks(walks, cfg)

    def stats(v: np.ndarray) -> dict[str, float]:
        if v.size == 0:
            return {"n": 0}
        return {
            "n": int(v.size),
            "mean": round(float(v.mean()), 4),
            "p05": round(float(np.percentile(v, 5)), 4),
            "p50": round(float(np.median(v)), 4),
            "p95": round(float(np.percentile(v, 95)), 4),
        }

    match = "paper: one location embedding"
    if cfg.ring_matching:
        match = "ring of 12 views, " + ("all 12 cyclic shifts" if cfg.cyclic_shifts else "no shift")
        match += f", house centring {cfg.house_centring:g}, depth weight {cfg.depth_weight:g}"
    return {
        "weights": weights.describe(),
        "match": match,
        "pairs": {"same": stats(same), "near": stats(near), "different": stats(diff)},
        "best_pair_threshold": round(theta_pairs, 4),
        "best_pair_f1": round(f1_pairs, 4),
        "best_constant_threshold": best_t,
        "best_constant": best_s.to_json(),
        "schedule": {
            "thresholds": list(cfg.schedule.thresholds),
            "sizes": list(cfg.schedule.sizes),
        },
        "localer": scores.to_json(),
        "_arrays": (same, near, diff),
    }
