"""Saved runs: read trajectory records (JSON lines), score them, print the paper's table.

A run file holds one JSON object per line, the record the episode runner writes::

    {"episode_id": "7", "positions": [[x, y, z], ...], "geodesic_distances": [d, ...],
     "stopped": true, "collisions": 0, "steps": 6,
     "decision_indices": [0, 4, 9, ...], "headings": [...], "truncated": false, ...}

The first six keys are required; ``decision_indices``, ``headings`` and ``truncated`` are read
when present (the amnesia metrics need ``decision_indices``); any other key is allowed and
ignored. :func:`score_run` is what ``himemvln score`` and the runner both use.
"""

from __future__ import annotations

import gzip
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from himemvln.core.types import Episode, GroundTruthPath, TrajectoryRecord
from himemvln.errors import DatasetError, TrajectoryError, where
from himemvln.eval.metrics import (
    METRIC_KEYS,
    EpisodeMetrics,
    SuccessProtocol,
    aggregate,
    episode_metrics,
)

if TYPE_CHECKING:
    from rich.table import Table

__all__ = [
    "ScoreReport",
    "check_records",
    "read_trajectories",
    "record_from_json",
    "score_run",
    "score_tables",
]

REQUIRED_KEYS: tuple[str, ...] = (
    "episode_id",
    "positions",
    "geodesic_distances",
    "stopped",
    "collisions",
    "steps",
)


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "an object"
    return repr(value)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _is_count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


_Fail = Callable[[str, str], TrajectoryError]


def _positions(positions: Any, fail: _Fail) -> list[list[float]]:
    if not isinstance(positions, list) or not positions:
        raise fail(
            "positions", f"expected a non-empty list of [x, y, z], got {_describe(positions)}"
        )
    for i, p in enumerate(positions):
        if not isinstance(p, list) or len(p) != 3 or not all(_is_number(v) for v in p):
            raise fail(
                f"positions[{i}]", f"expected [x, y, z] (3 finite numbers), got {_describe(p)}"
            )
    return positions


def _distances(dists: Any, n: int, fail: _Fail) -> list[float]:
    if not isinstance(dists, list):
        raise fail("geodesic_distances", f"expected a list of numbers, got {_describe(dists)}")
    for i, d in enumerate(dists):
        if not _is_number(d) or d < 0:
            raise fail(
                f"geodesic_distances[{i}]",
                f"expected a finite distance >= 0 in metres, got {_describe(d)}",
            )
    if len(dists) != n:
        raise fail(
            "geodesic_distances", f"expected one per position ({n} positions), got {len(dists)}"
        )
    return dists


def _decision_indices(indices: Any, n: int, fail: _Fail) -> list[int]:
    if not isinstance(indices, list):
        raise fail(
            "decision_indices", f"expected a list of position indices, got {_describe(indices)}"
        )
    for i, v in enumerate(indices):
        if not _is_count(v) or v >= n:
            raise fail(
                f"decision_indices[{i}]",
                f"expected an index into positions (0..{n - 1}), got {_describe(v)}",
            )
        if i and v < indices[i - 1]:
            raise fail(
                f"decision_indices[{i}]",
                f"expected non-decreasing indices, got {v} after {indices[i - 1]}",
            )
    return indices


def record_from_json(
    obj: Any,
    *,
    path: str | Path = "<memory>",
    line: int | None = None,
    episodes_by_id: Mapping[str, Episode] | None = None,
) -> TrajectoryRecord:
    """Validate one run-file object; errors name the file, line, episode and field."""
    if not isinstance(obj, dict):
        raise TrajectoryError(
            f"{where(path, line=line)}: expected a JSON object (a trajectory record), got "
            f"{_describe(obj)}"
        )
    missing = [k for k in REQUIRED_KEYS if k not in obj]
    raw_id = obj.get("episode_id")
    label = str(raw_id) if isinstance(raw_id, int | str) and not isinstance(raw_id, bool) else None

    def fail(fld: str, message: str) -> TrajectoryError:
        return TrajectoryError(f"{where(path, line=line, episode=label, field=fld)}: {message}")

    if missing:
        raise fail(
            missing[0], f"missing; expected a trajectory record with {', '.join(REQUIRED_KEYS)}"
        )
    if label is None or label == "":
        raise fail("episode_id", f"expected an integer or a string, got {_describe(raw_id)}")
    if episodes_by_id is not None and label not in episodes_by_id:
        raise fail("episode_id", "unknown episode: expected an id of the episodes file")

    positions = _positions(obj["positions"], fail)
    dists = _distances(obj["geodesic_distances"], len(positions), fail)
    for key in ("stopped", "truncated"):
        if key in obj and not isinstance(obj[key], bool):
            raise fail(key, f"expected true or false, got {_describe(obj[key])}")
    for key in ("collisions", "steps"):
        if not _is_count(obj[key]):
            raise fail(key, f"expected an integer >= 0, got {_describe(obj[key])}")
    indices = _decision_indices(obj.get("decision_indices", []), len(positions), fail)
    headings = obj.get("headings", [])
    if not isinstance(headings, list) or not all(_is_number(h) for h in headings):
        raise fail("headings", f"expected a list of headings in radians, got {_describe(headings)}")

    return TrajectoryRecord(
        episode_id=label,
        positions=tuple((p[0], p[1], p[2]) for p in positions),
        geodesic_distances=tuple(dists),
        stopped=obj["stopped"],
        collisions=obj["collisions"],
        steps=obj["steps"],
        decision_indices=tuple(indices),
        headings=tuple(headings),
        truncated=obj.get("truncated", False),
    )


def _lines(path: Path) -> list[str]:
    try:
        raw = path.read_bytes()
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        return raw.decode("utf-8").splitlines()
    except FileNotFoundError:
        raise TrajectoryError(f"{path}: no such file; expected a run file (JSON lines)") from None
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise TrajectoryError(
            f"{path}: unreadable ({exc}); expected a run file: UTF-8 JSON lines, optionally gzip"
        ) from None


def read_trajectories(
    path: str | Path,
    episodes_by_id: Mapping[str, Episode] | None = None,
    errored: list[str] | None = None,
) -> list[TrajectoryRecord]:
    """Every record of a run file (``.jsonl``, or ``.jsonl.gz``), in file order.

    Blank lines are skipped, and so are the runner's error lines (an episode ended by an
    exception is not a result; their ids go to ``errored`` when given). With
    ``episodes_by_id`` a record of an episode not in it is an error; so is a second record
    of the same episode (which one would count?).
    """
    path = Path(path)
    records: list[TrajectoryRecord] = []
    first_line: dict[str, int] = {}
    for n, text in enumerate(_lines(path), start=1):
        if not text.strip():
            continue
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise TrajectoryError(
                f"{where(path, line=n)}: not valid JSON ({exc.msg} at column {exc.colno}); "
                "expected one JSON object per line"
            ) from None
        if isinstance(obj, dict) and (obj.get("status") == "error" or obj.get("error")):
            if errored is not None:
                errored.append(str(obj.get("episode_id")))
            continue
        rec = record_from_json(obj, path=path, line=n, episodes_by_id=episodes_by_id)
        if rec.episode_id in first_line:
            raise TrajectoryError(
                f"{where(path, line=n, episode=rec.episode_id, field='episode_id')}: a second "
                f"record of this episode (the first is on line {first_line[rec.episode_id]}); "
                "expected one record per episode"
            )
        first_line[rec.episode_id] = n
        records.append(rec)
    if not records:
        raise TrajectoryError(f"{path}: no records; expected one JSON object per line")
    return records


# Tolerances of check_records: a record of another episode that shares the id is caught by
# its start (house and Matterport starts are metres apart) or its first geodesic distance.
START_TOLERANCE_M = 0.05
GEODESIC_TOLERANCE = 0.05  # relative, of info.geodesic_distance


def check_records(
    records: Iterable[TrajectoryRecord],
    episodes_by_id: Mapping[str, Episode],
    path: str | Path = "<memory>",
) -> None:
    """Refuse records that are not of these episodes: each must start at its episode's
    ``start_position`` (within 5 cm) with a first geodesic distance within 5 % of
    ``info.geodesic_distance``. NE, SR and SPL come from the record's own distances, so a
    run of other episodes with the same ids would otherwise score without a word."""
    for rec in records:
        ep = episodes_by_id.get(rec.episode_id)
        if ep is None:
            raise TrajectoryError(
                f"{where(path, episode=rec.episode_id, field='episode_id')}: unknown episode: "
                "expected an id of the episodes file"
            )
        start = rec.positions[0]
        off = math.dist(start, ep.start_position)
        if off > START_TOLERANCE_M:
            raise TrajectoryError(
                f"{where(path, episode=rec.episode_id, field='positions[0]')}: the record starts "
                f"at ({start[0]:.2f}, {start[1]:.2f}, {start[2]:.2f}), {off:.2f} m from the "
                f"episode's start_position; expected within {START_TOLERANCE_M} m: the run is "
                "of other episodes (another split or house set with the same ids?)"
            )
        d0, expected = rec.geodesic_distances[0], float(ep.geodesic_distance)
        if abs(d0 - expected) > GEODESIC_TOLERANCE * expected:
            raise TrajectoryError(
                f"{where(path, episode=rec.episode_id, field='geodesic_distances[0]')}: "
                f"{d0:.2f} m at the start, but the episode's info.geodesic_distance is "
                f"{expected:.2f} m; expected within {100 * GEODESIC_TOLERANCE:.0f} %: the "
                "record was measured to another goal (a run of other episodes?)"
            )


# --------------------------------------------------------------------------------------------
# Scoring


def _json_number(v: float) -> float | None:
    return None if math.isnan(v) else v


@dataclass(frozen=True)
class ScoreReport:
    """Scores of a run: episode means (``metrics``) and every episode's metrics."""

    protocol: SuccessProtocol
    episodes: int
    metrics: Mapping[str, float]
    per_episode: Mapping[str, EpisodeMetrics]
    unscored: tuple[str, ...] = field(default=())  # episodes of the file without a record

    def to_json(self) -> dict[str, Any]:
        """``{"protocol", "episodes", "metrics": {...}, "per_episode": {id: {...}}}``; rates are
        fractions in [0, 1]; an amnesia metric that could not be measured is null."""
        return {
            "protocol": self.protocol,
            "episodes": self.episodes,
            "metrics": {k: _json_number(float(self.metrics[k])) for k in METRIC_KEYS},
            "per_episode": {
                eid: {k: _json_number(float(getattr(m, k))) for k in METRIC_KEYS}
                for eid, m in self.per_episode.items()
            },
        }


def score_run(
    records: Iterable[TrajectoryRecord],
    episodes: Sequence[Episode] | Mapping[str, Episode],
    gt: Mapping[str, GroundTruthPath],
    protocol: SuccessProtocol,
) -> ScoreReport:
    """Score every record against its episode and gt path; per-episode results follow the
    episodes' order. Episodes without a record are listed in ``unscored``, not counted."""
    by_id = dict(episodes) if isinstance(episodes, Mapping) else {e.episode_id: e for e in episodes}
    recs: dict[str, TrajectoryRecord] = {}
    for rec in records:
        if rec.episode_id not in by_id:
            raise TrajectoryError(f"episode {rec.episode_id}: a record for an unknown episode")
        if rec.episode_id in recs:
            raise TrajectoryError(f"episode {rec.episode_id}: two records of the same episode")
        if rec.episode_id not in gt:
            raise DatasetError(
                f"episode {rec.episode_id}: field 'locations': no ground-truth path; expected "
                "the gt file to cover every scored episode"
            )
        recs[rec.episode_id] = rec
    if not recs:
        raise TrajectoryError("no trajectory records to score")
    per_episode = {
        eid: episode_metrics(recs[eid], ep, gt[eid].locations, protocol)
        for eid, ep in by_id.items()
        if eid in recs
    }
    return ScoreReport(
        protocol=protocol,
        episodes=len(per_episode),
        metrics=aggregate(list(per_episode.values())),
        per_episode=per_episode,
        unscored=tuple(eid for eid in by_id if eid not in recs),
    )


def _fmt(v: float, scale: float = 1.0, digits: int = 2) -> str:
    return "-" if math.isnan(v) else f"{v * scale:.{digits}f}"


def score_tables(report: ScoreReport, title: str | None = None) -> tuple[Table, Table]:
    """The paper's table (TL, NE in metres; nDTW, OSR, SR, SPL in %) and the amnesia table."""
    from rich.table import Table

    m = report.metrics
    main = Table(title=title or f"{report.episodes} episodes, protocol {report.protocol}")
    for name in ("TL (m)", "NE (m)", "nDTW (%)", "OSR (%)", "SR (%)", "SPL (%)", "SDTW (%)"):
        main.add_column(name, justify="right")
    main.add_row(
        _fmt(m["TL"]),
        _fmt(m["NE"]),
        _fmt(m["nDTW"], 100),
        _fmt(m["OSR"], 100),
        _fmt(m["SR"], 100),
        _fmt(m["SPL"], 100),
        _fmt(m["SDTW"], 100),
    )
    amnesia = Table(title="navigation amnesia (episode means)")
    for name in ("revisit rate (%)", "loops", "reversal rate (%)", "steps", "collisions"):
        amnesia.add_column(name, justify="right")
    amnesia.add_row(
        _fmt(m["revisit_rate"], 100),
        _fmt(m["loop_count"]),
        _fmt(m["reversal_rate"], 100),
        _fmt(m["steps"], digits=1),
        _fmt(m["collisions"], digits=1),
    )
    return main, amnesia
