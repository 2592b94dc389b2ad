"""Run files (JSON lines of trajectory records), scoring and the score tables."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console

from himemvln.core.types import Episode, GroundTruthPath, TrajectoryRecord
from himemvln.datasets.r2r import load_episodes, load_ground_truth
from himemvln.errors import DatasetError, TrajectoryError
from himemvln.eval.metrics import METRIC_KEYS
from himemvln.eval.trajectories import (
    read_trajectories,
    record_from_json,
    score_run,
    score_tables,
)


@pytest.fixture(scope="module")
def episodes(r2r_episodes_path: Path) -> list[Episode]:
    return load_episodes(r2r_episodes_path)


@pytest.fixture(scope="module")
def gt(r2r_gt_path: Path) -> dict[str, GroundTruthPath]:
    return load_ground_truth(r2r_gt_path)


def follow_gt(
    ep: Episode, path: GroundTruthPath, *, stopped: bool = True, every: int = 8
) -> dict[str, Any]:
    """A record that walks the gt exactly; decision ends every ``every`` sub-steps."""
    goal = np.asarray(ep.goal_position)
    locs = [list(p) for p in path.locations]
    ends = list(range(0, len(locs), every))
    if ends[-1] != len(locs) - 1:
        ends.append(len(locs) - 1)
    return {
        "episode_id": ep.episode_id,
        "positions": locs,
        "geodesic_distances": [float(np.linalg.norm(np.asarray(p) - goal)) for p in locs],
        "stopped": stopped,
        "collisions": 0,
        "steps": len(ends),
        "decision_indices": ends,
        "headings": [0.0] * len(ends),
        "runner": {"navigator": "heuristic"},  # anything else the runner adds
    }


def read_trajectories_from(raw: list[dict[str, Any]]) -> list[TrajectoryRecord]:
    return [record_from_json(r) for r in raw]


def write_run(path: Path, records: list[Any], *, blank_after: int | None = None) -> Path:
    lines = [json.dumps(r) if not isinstance(r, str) else r for r in records]
    if blank_after is not None:
        lines.insert(blank_after, "")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_reads_records_with_extra_fields(
    tmp_path: Path, episodes: list[Episode], gt: dict[str, GroundTruthPath]
) -> None:
    raw = [follow_gt(ep, gt[ep.episode_id]) for ep in episodes[:3]]
    raw[1]["episode_id"] = int(raw[1]["episode_id"])  # ints are read as the string id
    del raw[2]["decision_indices"], raw[2]["headings"]
    run = write_run(tmp_path / "run.jsonl", raw, blank_after=1)
    recs = read_trajectories(run, {e.episode_id: e for e in episodes})
    assert [r.episode_id for r in recs] == [e.episode_id for e in episodes[:3]]
    assert recs[0].positions[0] == episodes[0].start_position
    assert recs[0].decision_indices == tuple(raw[0]["decision_indices"])
    assert recs[2].decision_indices == () and not recs[2].truncated
    # gzip is read too
    gz = tmp_path / "run.jsonl.gz"
    gz.write_bytes(gzip.compress(run.read_bytes()))
    assert read_trajectories(gz) == recs


def _good(episodes: list[Episode], gt: dict[str, GroundTruthPath]) -> dict[str, Any]:
    return follow_gt(episodes[1], gt[episodes[1].episode_id])


BAD_RECORDS = [
    # (name, change to a good record, field named, words in the message)
    ("missing positions", lambda r: r.pop("positions"), "positions", ["missing"]),
    ("missing stopped", lambda r: r.pop("stopped"), "stopped", ["missing"]),
    ("stopped as text", lambda r: r.update(stopped="yes"), "stopped", ["true or false"]),
    ("negative collisions", lambda r: r.update(collisions=-1), "collisions", ["integer >= 0"]),
    ("float steps", lambda r: r.update(steps=2.5), "steps", ["integer >= 0"]),
    (
        "short position",
        lambda r: r["positions"].__setitem__(3, [1.0, 2.0]),
        "positions[3]",
        ["[x, y, z]"],
    ),
    (
        "mismatched lengths",
        lambda r: r["geodesic_distances"].pop(),
        "geodesic_distances",
        ["one per position"],
    ),
    (
        "negative distance",
        lambda r: r["geodesic_distances"].__setitem__(0, -2),
        "geodesic_distances[0]",
        [">= 0"],
    ),
    (
        "decision index out of range",
        lambda r: r["decision_indices"].append(999),
        "decision_indices[5]",
        ["index into positions"],
    ),
    (
        "decreasing decision indices",
        lambda r: r.update(decision_indices=[0, 8, 4]),
        "decision_indices[2]",
        ["non-decreasing"],
    ),
    ("bad headings", lambda r: r.update(headings="north"), "headings", ["radians"]),
    (
        "unknown episode",
        lambda r: r.update(episode_id="no-such-episode"),
        "episode_id",
        ["unknown episode"],
    ),
]


@pytest.mark.parametrize(
    ("edit", "field", "words"), [pytest.param(e, f, w, id=n) for n, e, f, w in BAD_RECORDS]
)
def test_bad_record_names_file_line_and_field(
    tmp_path: Path,
    episodes: list[Episode],
    gt: dict[str, GroundTruthPath],
    edit: Any,
    field: str,
    words: list[str],
) -> None:
    first = follow_gt(episodes[0], gt[episodes[0].episode_id])
    bad = _good(episodes, gt)
    assert len(bad["decision_indices"]) == 5  # the out-of-range case appends the 6th
    edit(bad)
    run = write_run(tmp_path / "run.jsonl", [first, bad], blank_after=1)  # bad is on line 3
    with pytest.raises(TrajectoryError) as err:
        read_trajectories(run, {e.episode_id: e for e in episodes})
    msg = str(err.value)
    assert f"{run}:3:" in msg
    assert f"field {field!r}" in msg
    assert "expected" in msg
    for word in words:
        assert word in msg


def test_bad_json_line(
    tmp_path: Path, episodes: list[Episode], gt: dict[str, GroundTruthPath]
) -> None:
    first = follow_gt(episodes[0], gt[episodes[0].episode_id])
    run = write_run(tmp_path / "run.jsonl", [first, '{"episode_id": "11", "positions": [[1, 2'])
    with pytest.raises(TrajectoryError, match=rf"{run}:2: not valid JSON"):
        read_trajectories(run)
    run = write_run(tmp_path / "list.jsonl", ["[1, 2, 3]"])
    with pytest.raises(TrajectoryError, match=rf"{run}:1: expected a JSON object"):
        read_trajectories(run)


def test_duplicate_record_and_empty_file(
    tmp_path: Path, episodes: list[Episode], gt: dict[str, GroundTruthPath]
) -> None:
    rec = follow_gt(episodes[0], gt[episodes[0].episode_id])
    run = write_run(tmp_path / "dup.jsonl", [rec, rec])
    with pytest.raises(
        TrajectoryError, match=r":2: episode 7: field 'episode_id': a second record"
    ):
        read_trajectories(run)
    empty = tmp_path / "empty.jsonl"
    empty.write_text("\n\n")
    with pytest.raises(TrajectoryError, match="no records"):
        read_trajectories(empty)
    with pytest.raises(TrajectoryError, match="no such file"):
        read_trajectories(tmp_path / "missing.jsonl")


def test_score_run_of_gt_following_records(
    tmp_path: Path, episodes: list[Episode], gt: dict[str, GroundTruthPath]
) -> None:
    chosen = episodes[:5]
    raw = [follow_gt(ep, gt[ep.episode_id]) for ep in reversed(chosen)]
    raw[0]["stopped"] = False  # the last episode's agent never called STOP
    del raw[1]["decision_indices"]  # no decision steps: amnesia metrics unmeasurable
    recs = read_trajectories(write_run(tmp_path / "run.jsonl", raw))

    report = score_run(recs, episodes, gt, "vlnce")
    assert report.episodes == 5
    assert list(report.per_episode) == [e.episode_id for e in chosen]  # episode-file order
    assert len(report.unscored) == 95
    assert report.metrics["nDTW"] == 1.0
    assert report.metrics["SR"] == pytest.approx(4 / 5)
    assert report.per_episode[chosen[-1].episode_id].SR == 0.0
    assert math.isnan(report.per_episode[chosen[-2].episode_id].loop_count)

    data = report.to_json()
    json.dumps(data, allow_nan=False)  # NaN is written as null
    assert list(data) == ["protocol", "episodes", "metrics", "per_episode"]
    assert data["protocol"] == "vlnce" and data["episodes"] == 5
    assert list(data["metrics"]) == list(METRIC_KEYS)
    assert all(list(v) == list(METRIC_KEYS) for v in data["per_episode"].values())
    assert data["per_episode"][chosen[-2].episode_id]["revisit_rate"] is None
    for key in ("nDTW", "OSR", "SR", "SPL", "SDTW", "revisit_rate", "reversal_rate"):
        assert 0.0 <= data["metrics"][key] <= 1.0

    opennav = score_run(recs, {e.episode_id: e for e in episodes}, gt, "opennav")
    assert opennav.metrics["SR"] == 1.0


def test_score_run_errors(episodes: list[Episode], gt: dict[str, GroundTruthPath]) -> None:
    ep = episodes[0]
    rec = read_trajectories_from([follow_gt(ep, gt[ep.episode_id])])
    with pytest.raises(DatasetError, match="no ground-truth path"):
        score_run(rec, episodes, {}, "vlnce")
    with pytest.raises(TrajectoryError, match="unknown episode"):
        score_run(rec, episodes[1:], gt, "vlnce")
    with pytest.raises(TrajectoryError, match="two records"):
        score_run(rec * 2, episodes, gt, "vlnce")
    with pytest.raises(TrajectoryError, match="no trajectory records"):
        score_run([], episodes, gt, "vlnce")


def test_score_tables_render_the_paper_columns(
    episodes: list[Episode], gt: dict[str, GroundTruthPath]
) -> None:
    recs = read_trajectories_from([follow_gt(ep, gt[ep.episode_id]) for ep in episodes[:2]])
    report = score_run(recs, episodes, gt, "opennav")
    console = Console(record=True, width=120)
    for table in score_tables(report):
        console.print(table)
    text = console.export_text()
    for column in ("TL (m)", "NE (m)", "nDTW (%)", "OSR (%)", "SR (%)", "SPL (%)"):
        assert column in text
    assert "100.00" in text  # SR in percent
    assert "protocol opennav" in text
