"""``himemvln analyze``: the failure class of hand-written episodes and of a real run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from eval_helpers import eval_argv

from himemvln.cli.main import main
from himemvln.core import Episode, Goal, Instruction
from himemvln.eval.analysis import FAILURE_CLASSES, analyse_run, diagnose_episode
from himemvln.eval.results import read_result_lines

GOAL = (10.0, 0.0, 0.0)
EPISODE = Episode(
    episode_id="1",
    trajectory_id=1,
    scene_id="house/x",
    start_position=(0.0, 0.0, 0.0),
    start_rotation=(0.0, 0.0, 0.0, 1.0),
    goals=(Goal(GOAL, 3.0),),
    instruction=Instruction("walk to the kitchen"),
    geodesic_distance=10.0,
)


def room_of(p: Any) -> int:
    return 1 if p[0] >= 6.0 else 0  # the goal's room is x >= 6


def line(
    xs: list[float],
    *,
    steps: int,
    sr: float = 0.0,
    osr: float = 0.0,
    revisit: float = 0.0,
    truncated: bool = False,
) -> dict[str, Any]:
    metrics = {"SR": sr, "OSR": osr, "revisit_rate": revisit, "NE": abs(GOAL[0] - xs[-1])}
    return {
        "episode_id": "1",
        "positions": [[x, 0.0, 0.0] for x in xs],
        "geodesic_distances": [abs(GOAL[0] - x) for x in xs],
        "steps": steps,
        "truncated": truncated,
        "stopped": not truncated,
        "error": None,
        "metrics": {"vlnce": metrics},
    }


@pytest.mark.parametrize(
    ("record", "expected"),
    [
        (line([0, 5, 9], steps=4, sr=1, osr=1), "success"),
        (line([0, 8, 4], steps=15, osr=1), "passed_not_stopped"),
        (line([0, 4, 6.5], steps=5), "stopped_wrong_place"),
        (line([0, 2, 4], steps=5), "stopped_early"),
        (line([0, 2, 0, 2], steps=15, revisit=0.6), "looped"),
        (line([0, 2, 0, 2], steps=8, revisit=0.6, truncated=True), "looped"),
        (line([0, 2, 4], steps=15, revisit=0.2), "never_reached_goal_room"),
        (line([0, 6.5, 4], steps=15), "step_limit"),
        ({"episode_id": "1", "status": "error", "error": {"type": "EnvError"}}, "error"),
    ],
)
def test_each_class(record: dict[str, Any], expected: str) -> None:
    d = diagnose_episode(record, EPISODE, protocol="vlnce", max_decision_steps=15, room_of=room_of)
    assert d.failure == expected
    assert d.goal_room_by == "rooms"


def test_without_rooms_the_goal_region_is_a_distance() -> None:
    # ends 4 m from the goal: inside the 5 m region, so the wrong place, not early
    d = diagnose_episode(line([0, 3, 6], steps=5), EPISODE, protocol="vlnce", max_decision_steps=15)
    assert (d.failure, d.goal_room_by) == ("stopped_wrong_place", "distance")
    d = diagnose_episode(line([0, 3, 4], steps=5), EPISODE, protocol="vlnce", max_decision_steps=15)
    assert d.failure == "stopped_early"


def test_totals_shares_and_examples() -> None:
    lines = [line([0, 5, 9], steps=4, sr=1, osr=1), line([0, 2, 4], steps=5)]
    lines[1]["episode_id"] = "2"
    episodes = {"1": EPISODE, "2": EPISODE}
    analysis = analyse_run(lines, episodes, split="s", protocol="vlnce", max_decision_steps=15)
    out = analysis.to_json()
    assert list(out["totals"]) == list(FAILURE_CLASSES)
    assert out["totals"]["success"] == {
        "label": "success",
        "count": 1,
        "share": 0.5,
        "examples": ["1"],
    }
    assert out["totals"]["stopped_early"]["examples"] == ["2"]
    assert sum(t["count"] for t in out["totals"].values()) == 2


def test_analyze_a_real_run(mini_split: dict[str, Path], tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert main(eval_argv(mini_split, run, "--no-plots")) == 0
    assert main(["analyze", str(run)]) == 0
    result = json.loads((run / "analysis.json").read_text())
    lines = read_result_lines(run / "episodes.jsonl")
    assert result["episodes"] == len(lines) == 4
    totals = result["totals"]
    assert sum(t["count"] for t in totals.values()) == 4
    sr = sum(ln["metrics"]["vlnce"]["SR"] for ln in lines)
    osr_only = sum(ln["metrics"]["vlnce"]["OSR"] - ln["metrics"]["vlnce"]["SR"] for ln in lines)
    assert totals["success"]["count"] == sr
    assert totals["passed_not_stopped"]["count"] == osr_only
    per_episode = {d["episode_id"]: d for d in result["per_episode"]}
    assert all(d["goal_room_by"] == "rooms" for d in per_episode.values())
    for ln in lines:
        d = per_episode[ln["episode_id"]]
        assert d["final_distance"] == pytest.approx(ln["geodesic_distances"][-1])
        assert d["steps"] == ln["steps"]
    report = (run / "analysis.md").read_text()
    assert "| class | episodes | share (%) | examples |" in report
    assert "the goal's room from the house rooms" in report
