"""``himemvln dataset parse``: one line per episode, the totals and the label scores."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from himemvln.cli.main import main

UNSEEN_LABELS = Path(__file__).parents[1] / "memory" / "data" / "final_targets.json"


def test_parse_json_lines_and_totals(
    r2r_episodes_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["dataset", "parse", str(r2r_episodes_path), "--json", "--labels", str(UNSEEN_LABELS)]
    assert main(argv) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    rows, totals = lines[:-1], lines[-1]
    assert len(rows) == 100
    first = rows[0]
    assert set(first) >= {
        "episode_id",
        "final_target",
        "primary_dir",
        "nav_pattern",
        "sub_instructions",
        "stop_target",
    }
    assert first["final_target"]["phrase"] and first["final_target"]["head"]
    assert all({"text", "direction", "landmarks"} <= set(s) for s in first["sub_instructions"])
    t = totals["totals"]
    assert t["episodes"] == 100 and t["empty_final_target"] == 0
    assert t["landmark_problems"] == {"verb": 0, "distance": 0, "turn": 0}
    assert 0 < t["mean_sub_instructions"] and 0 <= t["primary_dir_not_specified"] < 1
    scores = totals["labels"]
    assert scores["labelled"] == 100 and scores["final_target_head_noun"] >= 0.97
    assert scores["stop_target_head_noun"] >= 0.97


def test_parse_table_prints_the_targets(
    r2r_episodes_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "dataset",
        "parse",
        str(r2r_episodes_path),
        "--limit",
        "3",
        "--labels",
        str(UNSEEN_LABELS),
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "the corner of the bar" in out and "100 episodes" in out
    assert "FinalTarget head noun" in out and "parse time" in out and "(target 0)" in out


def test_parse_refuses_labels_of_another_file(
    r2r_episodes_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps({"no-such-episode": {"target": "the sofa"}}), "utf-8")
    assert main(["dataset", "parse", str(r2r_episodes_path), "--labels", str(labels)]) != 0
    assert "no-such-episode" in capsys.readouterr().err
