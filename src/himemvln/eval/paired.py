"""Paired differences between runs over the same episodes (``himemvln compare``).

Every run is set against the first one (the baseline): per metric, the mean of the
per-episode differences and its bootstrap interval (eval/statistics.py). The per-episode
metrics are each run's finished lines in ``episodes.jsonl``; runs over different episodes are
refused, since a difference of means over different episodes is not a paired difference.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from himemvln.errors import ConfigError
from himemvln.eval.results import RunLines, read_result_lines
from himemvln.eval.statistics import (
    INTERVAL_METRICS,
    Interval,
    check_same_episodes,
    paired_differences,
)


@dataclass(frozen=True)
class EpisodeScores:
    """One run's per-episode metrics under one protocol and where each episode started."""

    name: str
    metrics: Mapping[str, Mapping[str, float]]
    starts: Mapping[str, Sequence[float]]


def load_episode_scores(run_dir: Path, name: str, protocol: str) -> EpisodeScores:
    path = run_dir / "episodes.jsonl"
    finished = RunLines.of(read_result_lines(path)).finished
    if not finished:
        raise ConfigError(f"{path}: no finished episode; nothing to pair")
    metrics: dict[str, Mapping[str, float]] = {}
    starts: dict[str, Sequence[float]] = {}
    for eid, line in finished.items():
        by_protocol = line.get("metrics")
        if not isinstance(by_protocol, dict) or protocol not in by_protocol:
            raise ConfigError(
                f"{path}: episode {eid}: field 'metrics.{protocol}' missing; the line was not "
                "scored (an unscored split). Pair scored runs only, or pass --unpaired"
            )
        metrics[eid] = by_protocol[protocol]
        starts[eid] = line["positions"][0]
    return EpisodeScores(name, metrics, starts)


@dataclass(frozen=True)
class PairedRow:
    """``other - base`` for each of INTERVAL_METRICS over ``episodes`` shared episodes."""

    base: str
    other: str
    episodes: int
    differences: Mapping[str, Interval]


def pair_runs(scores: Sequence[EpisodeScores]) -> list[PairedRow]:
    """Each run after the first against the first; raises ConfigError when the episodes differ."""
    base = scores[0]
    rows = []
    for other in scores[1:]:
        check_same_episodes(base.name, base.starts, other.name, other.starts)
        diffs = paired_differences(base.metrics, other.metrics)
        rows.append(PairedRow(base.name, other.name, len(base.metrics), diffs))
    return rows


def _cell(name: str, iv: Interval) -> str:
    scale = 1.0 if name == "NE" else 100.0
    star = "*" if iv.excludes_zero else ""
    return f"{scale * iv.mean:+.2f} [{scale * iv.low:+.2f}, {scale * iv.high:+.2f}]{star}"


def paired_cells(row: PairedRow) -> tuple[str, ...]:
    """The row's text cells: the run, episodes, then 'diff [low, high]' per metric (points
    for rates, metres for NE; '*' where the interval excludes 0)."""
    return (row.other, str(row.episodes), *(_cell(k, row.differences[k]) for k in INTERVAL_METRICS))


PAIRED_HEADERS = (
    "run",
    "episodes",
    "ΔSR (pts)",
    "ΔSPL (pts)",
    "ΔnDTW (pts)",
    "ΔOSR (pts)",
    "ΔNE (m)",
)


def paired_table_md(rows: Sequence[PairedRow]) -> str:
    if not rows:
        return ""
    out = [
        f"Paired differences against {rows[0].base} over the same episodes, with 95 % "
        "bootstrap intervals ('*': the interval excludes 0):",
        "",
        "| " + " | ".join(PAIRED_HEADERS) + " |",
        "|---|" + "---:|" * (len(PAIRED_HEADERS) - 1),
    ]
    out += ["| " + " | ".join(paired_cells(row)) + " |" for row in rows]
    return "\n".join(out)
