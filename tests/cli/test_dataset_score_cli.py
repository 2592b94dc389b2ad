"""``himemvln dataset inspect`` and ``himemvln score``, as a user runs them."""

from __future__ import annotations

import gzip
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from himemvln.cli.main import main
from himemvln.datasets.r2r import load_episodes, load_ground_truth
from himemvln.eval.metrics import METRIC_KEYS


def test_inspect_reports_the_opennav_subset(
    r2r_episodes_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["dataset", "inspect", str(r2r_episodes_path)]) == 0
    out = capsys.readouterr().out
    assert "100 episodes in 10 scenes, mean geodesic distance 8.99 m" in out
    assert "instruction length" in out and "80 BERT ids" in out


def test_inspect_json_with_gt(
    r2r_episodes_path: Path, r2r_gt_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(["dataset", "inspect", str(r2r_episodes_path), "--gt", str(r2r_gt_path), "--json"])
        == 0
    )
    data = json.loads(capsys.readouterr().out)
    assert data["episodes"] == 100 and data["scenes"] == 10
    assert round(data["geodesic_distance"]["mean"], 2) == 8.99
    assert data["gt_episodes"] == 100 and data["gt_coverage"] == 1.0
    assert data["instruction_words"]["min"] >= 1


def test_inspect_human_with_gt(
    r2r_episodes_path: Path, r2r_gt_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["dataset", "inspect", str(r2r_episodes_path), "--gt", str(r2r_gt_path)]) == 0
    assert "100/100 episodes (100.0%)" in capsys.readouterr().out


def test_inspect_gt_names_the_missing_episode_and_never_rounds_to_100(
    tmp_path: Path, r2r_dir: Path, r2r_gt_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the 1,839-style case: one missing of many must not print 100 %
    with gzip.open(r2r_gt_path, "rt") as f:
        gt = json.load(f)
    del gt["11"]
    partial = tmp_path / "partial_gt.json.gz"
    partial.write_bytes(gzip.compress(json.dumps(gt).encode()))
    episodes = r2r_dir / "val_unseen_opennav100.json.gz"
    assert main(["dataset", "inspect", str(episodes), "--gt", str(partial)]) == 0
    out = capsys.readouterr().out
    assert "99/100 episodes (99.0%)" in out
    assert "without gt" in out and "1: 11" in out
    assert main(["dataset", "inspect", str(episodes), "--gt", str(partial), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["gt_missing"] == ["11"]


def test_inspect_the_unscored_test_split(r2r_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dataset", "inspect", str(r2r_dir / "test.json.gz"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["episodes"] == 3408 and data["scored"] is False
    assert data["geodesic_distance"] is None


def test_inspect_errors_exit_2_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "broken.json.gz"
    broken.write_bytes(b"\x1f\x8b\x08\x00garbage")
    assert main(["dataset", "inspect", str(broken)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(broken) in err
    assert main(["dataset", "inspect", str(tmp_path / "missing.json.gz")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_dataset_without_subcommand_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dataset"]) == 0
    assert "inspect" in capsys.readouterr().out


@pytest.fixture()
def run_file(tmp_path: Path, r2r_episodes_path: Path, r2r_gt_path: Path) -> Path:
    """Three episodes walked along the gt: two stop, the third never calls STOP. Distances
    are Euclidean, scaled so the first is the episode's geodesic distance (score checks it)."""
    episodes = load_episodes(r2r_episodes_path)[:3]
    gt = load_ground_truth(r2r_gt_path, episodes=episodes)
    lines = []
    for i, ep in enumerate(episodes):
        locs = gt[ep.episode_id].locations
        goal = np.asarray(ep.goal_position)
        euclid = [float(np.linalg.norm(np.asarray(p) - goal)) for p in locs]
        lines.append(
            json.dumps(
                {
                    "episode_id": ep.episode_id,
                    "positions": [list(p) for p in locs],
                    "geodesic_distances": [d * ep.geodesic_distance / euclid[0] for d in euclid],
                    "stopped": i < 2,
                    "collisions": 0,
                    "steps": 3,
                    "decision_indices": [0, len(locs) // 2, len(locs) - 1],
                }
            )
        )
    path = tmp_path / "run.jsonl"
    path.write_text("\n".join(lines) + "\n")
    return path


def _score_args(episodes: Path, gt: Path, run: Path, *extra: str) -> list[str]:
    return [
        "score",
        "--episodes",
        str(episodes),
        "--gt",
        str(gt),
        "--trajectories",
        str(run),
        *extra,
    ]


def test_score_prints_the_paper_table(
    run_file: Path, r2r_episodes_path: Path, r2r_gt_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_score_args(r2r_episodes_path, r2r_gt_path, run_file)) == 0
    out = capsys.readouterr().out
    for column in ("TL (m)", "NE (m)", "nDTW (%)", "OSR (%)", "SR (%)", "SPL (%)"):
        assert column in out
    assert "66.67" in out  # SR: 2 of 3 stopped (vlnce)
    assert "97 of the 100 episodes have no record" in out


def test_score_json_and_protocols(
    run_file: Path, r2r_episodes_path: Path, r2r_gt_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_score_args(r2r_episodes_path, r2r_gt_path, run_file, "--json")) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert list(data) == ["protocol", "episodes", "metrics", "per_episode"]
    assert data["protocol"] == "vlnce" and data["episodes"] == 3
    assert list(data["metrics"]) == list(METRIC_KEYS)
    assert data["metrics"]["SR"] == pytest.approx(2 / 3)
    assert data["metrics"]["nDTW"] == 1.0
    assert list(data["per_episode"]) == ["7", "11", "13"]
    assert "97 of the 100" in captured.err  # the note stays off the JSON

    assert (
        main(
            _score_args(r2r_episodes_path, r2r_gt_path, run_file, "--json", "--protocol", "opennav")
        )
        == 0
    )
    data = json.loads(capsys.readouterr().out)
    assert data["protocol"] == "opennav" and data["metrics"]["SR"] == 1.0


def test_score_bad_record_exits_2_naming_the_line(
    tmp_path: Path,
    run_file: Path,
    r2r_episodes_path: Path,
    r2r_gt_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    lines = run_file.read_text().splitlines()
    record = json.loads(lines[1])
    record["geodesic_distances"].pop()
    lines[1] = json.dumps(record)
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join(lines))
    assert main(_score_args(r2r_episodes_path, r2r_gt_path, bad)) == 2
    err = capsys.readouterr().err
    assert f"{bad}:2:" in err and "geodesic_distances" in err

    unknown = tmp_path / "unknown.jsonl"
    record = json.loads(lines[0])
    record["episode_id"] = "999999"
    unknown.write_text(json.dumps(record) + "\n")
    assert main(_score_args(r2r_episodes_path, r2r_gt_path, unknown)) == 2
    assert f"{unknown}:1:" in capsys.readouterr().err


def test_score_gt_missing_a_scored_episode(
    tmp_path: Path,
    run_file: Path,
    r2r_episodes_path: Path,
    r2r_gt_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    with gzip.open(r2r_gt_path, "rt") as f:
        gt = json.load(f)
    del gt["11"]
    partial = tmp_path / "partial_gt.json.gz"
    partial.write_bytes(gzip.compress(json.dumps(gt).encode()))
    assert main(_score_args(r2r_episodes_path, partial, run_file)) == 2
    err = capsys.readouterr().err
    assert str(partial) in err and "episode 11" in err


def _edited_episodes(tmp_path: Path, source: Path, episode_id: str, edit: Any) -> Path:
    with gzip.open(source, "rt") as f:
        data = json.load(f)
    for ep in data["episodes"]:
        if str(ep["episode_id"]) == episode_id:
            edit(ep)
    path = tmp_path / "other_episodes.json.gz"
    path.write_bytes(gzip.compress(json.dumps(data).encode()))
    return path


def test_score_refuses_records_of_other_episodes(
    tmp_path: Path,
    run_file: Path,
    r2r_episodes_path: Path,
    r2r_gt_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    # the same ids, another start: a run of another house set must not score
    def move_start(ep: dict[str, Any]) -> None:
        ep["start_position"][0] += 0.5

    moved = _edited_episodes(tmp_path, r2r_episodes_path, "11", move_start)
    assert main(_score_args(moved, r2r_gt_path, run_file)) == 2
    err = capsys.readouterr().err
    assert "episode 11" in err and "field 'positions[0]'" in err and "0.50 m" in err

    # the same start, another goal distance: the record was measured to another goal
    def stretch(ep: dict[str, Any]) -> None:
        ep["info"]["geodesic_distance"] *= 1.2

    stretched = _edited_episodes(tmp_path, r2r_episodes_path, "13", stretch)
    assert main(_score_args(stretched, r2r_gt_path, run_file)) == 2
    err = capsys.readouterr().err
    assert "episode 13" in err and "field 'geodesic_distances[0]'" in err
    assert "info.geodesic_distance" in err


def test_score_skips_error_lines_and_says_so(
    tmp_path: Path,
    run_file: Path,
    r2r_episodes_path: Path,
    r2r_gt_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    error = {
        "episode_id": "17",
        "status": "error",
        "walked": None,
        "error": {"type": "LLMError", "message": "server down", "traceback": ""},
    }
    with_error = tmp_path / "with_error.jsonl"
    with_error.write_text(run_file.read_text() + json.dumps(error) + "\n")
    assert main(_score_args(r2r_episodes_path, r2r_gt_path, with_error, "--json")) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["episodes"] == 3
    assert "1 errored episode(s) skipped" in captured.err and "17" in captured.err


def test_score_help_says_where_ne_sr_spl_come_from(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["score", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "NE, SR and SPL come from the geodesic distances stored in each record" in text


def test_score_refuses_an_unscored_split(
    r2r_dir: Path, r2r_gt_path: Path, run_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_score_args(r2r_dir / "test.json.gz", r2r_gt_path, run_file)) == 2
    assert "unscored split" in capsys.readouterr().err


def test_score_requires_its_files(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["score", "--episodes", "x.json.gz"])
    assert exc.value.code == 2
    assert "--gt" in capsys.readouterr().err


def _console_script() -> str:
    candidates = [Path(sys.executable).parent / "himemvln", shutil.which("himemvln")]
    for c in candidates:
        if c and os.access(c, os.X_OK):
            return str(c)
    pytest.fail("the himemvln console script is not installed: run `pip install -e .[dev]`")


def test_installed_console_script_help() -> None:
    proc = subprocess.run([_console_script(), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "dataset" in proc.stdout and "score" in proc.stdout
