"""Confidence intervals for a run's metrics and paired differences between two runs.

A run's SR over 100-200 episodes moves by several points with the episodes drawn; these
intervals say how much. Percentile bootstrap over episodes (Efron & Tibshirani, ch. 13): draw
the episodes with replacement ``BOOTSTRAP_RESAMPLES`` times with a fixed seed, take the mean
of each draw, and report the 2.5th and 97.5th percentiles. A paired difference resamples the
per-episode differences of two runs over the same episodes, so the house-to-house spread
(which both runs share) cancels out: its interval is much narrower than the two runs' own.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from himemvln.errors import ConfigError

INTERVAL_METRICS = ("SR", "SPL", "nDTW", "OSR", "NE")
BOOTSTRAP_RESAMPLES = 2000  # ends move by <= 1 episode across seeds (house-test SR, 167 eps)
BOOTSTRAP_SEED = 0  # fixed: the same episodes always give the same interval
CONFIDENCE = 0.95
START_TOLERANCE_M = 0.05  # two runs' first positions this close are the same episode start


@dataclass(frozen=True)
class Interval:
    """A mean and its bootstrap interval ``[low, high]``."""

    mean: float
    low: float
    high: float

    def to_json(self) -> dict[str, float]:
        return {"mean": self.mean, "low": self.low, "high": self.high}

    @property
    def excludes_zero(self) -> bool:
        return self.low > 0 or self.high < 0


def bootstrap_mean(
    values: Sequence[float] | np.ndarray,
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> Interval:
    """The mean of ``values`` and its percentile-bootstrap interval (NaNs are dropped, as
    ``metrics.aggregate`` drops them)."""
    x = np.asarray(values, dtype=np.float64)
    x = x[~np.isnan(x)]
    if x.size == 0:
        raise ValueError("no finite values to bootstrap")
    rng = np.random.default_rng(seed)
    draws = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(draws, [tail, 100 - tail])
    return Interval(float(x.mean()), float(low), float(high))


def metric_intervals(
    per_episode: Mapping[str, Mapping[str, float]], metrics: Sequence[str] = INTERVAL_METRICS
) -> dict[str, Interval]:
    """``{metric: Interval}`` over the episodes of ``per_episode`` (``{id: {metric: value}}``)."""
    return {
        name: bootstrap_mean([float(m[name]) for m in per_episode.values()]) for name in metrics
    }


def bootstrap_settings() -> dict[str, float | int | str]:
    """What summary.json records next to the intervals, so a reader can redo them."""
    return {
        "method": "percentile bootstrap over episodes",
        "resamples": BOOTSTRAP_RESAMPLES,
        "seed": BOOTSTRAP_SEED,
        "confidence": CONFIDENCE,
    }


def check_same_episodes(
    a_name: str,
    a_starts: Mapping[str, Sequence[float]],
    b_name: str,
    b_starts: Mapping[str, Sequence[float]],
) -> None:
    """Refuse to pair runs unless they hold the same episode ids, each starting at the same
    place (an id alone could name another episode of a regenerated split)."""
    only_a = sorted(set(a_starts) - set(b_starts))
    only_b = sorted(set(b_starts) - set(a_starts))
    if only_a or only_b:
        raise ConfigError(
            f"{a_name} and {b_name}: not the same episodes ({len(only_a)} only in the first, "
            f"e.g. {only_a[:3]}; {len(only_b)} only in the second, e.g. {only_b[:3]}); paired "
            "differences need the same episodes. Finish both runs over the same split and "
            "--limit, or pass --unpaired for the side-by-side table only"
        )
    moved = [
        eid
        for eid, start in a_starts.items()
        if float(np.linalg.norm(np.subtract(start, b_starts[eid]))) > START_TOLERANCE_M
    ]
    if moved:
        raise ConfigError(
            f"{a_name} and {b_name}: {len(moved)} episodes with the same id start at different "
            f"places (e.g. {sorted(moved)[:3]}): the runs used different episode files. Pair "
            "runs of the same split files, or pass --unpaired"
        )


def paired_differences(
    base: Mapping[str, Mapping[str, float]],
    other: Mapping[str, Mapping[str, float]],
    metrics: Sequence[str] = INTERVAL_METRICS,
) -> dict[str, Interval]:
    """``other - base`` per metric: the mean per-episode difference and its bootstrap interval
    (episodes are resampled as pairs). The caller checks the runs share their episodes."""
    ids = sorted(base)
    if set(ids) != set(other):
        raise ValueError("paired differences need the same episode ids in both runs")
    return {
        name: bootstrap_mean([float(other[eid][name]) - float(base[eid][name]) for eid in ids])
        for name in metrics
    }
