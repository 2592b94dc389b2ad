"""Unscored (leaderboard) splits: episodes without info/goals/reference_path run without
metrics and give VLN-CE's ``inference`` predictions file."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import pytest
from eval_helpers import SMALL, eval_argv

from himemvln.cli.main import main
from himemvln.datasets.r2r import load_episodes
from himemvln.eval.config import RunSettings
from himemvln.eval.factory import resolve_dataset
from himemvln.eval.results import read_result_lines


def _unscored_copy(mini_split: dict[str, Path], out: Path, n: int) -> Path:
    """The first ``n`` house episodes with info, goals and reference_path stripped."""
    with gzip.open(mini_split["episodes"], "rt") as f:
        data = json.load(f)
    data["episodes"] = data["episodes"][:n]
    for ep in data["episodes"]:
        for key in ("info", "goals", "reference_path"):
            del ep[key]
    path = out / "leaderboard.json.gz"
    path.write_bytes(gzip.compress(json.dumps(data).encode()))
    return path


def _unscored_argv(episodes: Path, houses: Path, out: Path) -> list[str]:
    return [
        "eval",
        "--episodes",
        str(episodes),
        "--scenes-dir",
        str(houses),
        "--out",
        str(out),
        "--quiet",
        *SMALL,
    ]


def test_an_unscored_split_runs_and_writes_the_predictions_file(
    mini_split: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    episodes_path = _unscored_copy(mini_split, tmp_path, 2)
    out = tmp_path / "run"
    assert main(_unscored_argv(episodes_path, mini_split["houses"], out)) == 0
    printed = capsys.readouterr().out
    assert "an unscored split: no metrics" in printed and "predictions.json" in printed

    summary = json.loads((out / "summary.json").read_text())
    assert summary["scored"] is False and summary["metrics"] is None and summary["complete"]
    assert "unscored (leaderboard) split" in (out / "report.md").read_text()
    lines = {str(line["episode_id"]): line for line in read_result_lines(out / "episodes.jsonl")}
    episodes = {e.episode_id: e for e in load_episodes(episodes_path)}

    predictions = json.loads((out / "predictions.json").read_text())
    assert list(predictions) == list(episodes)  # every episode, in the file's order
    for eid, states in predictions.items():
        line = lines[eid]
        assert line["metrics"] is None and line["geodesic_distances"] is None
        # VLNCEInferenceEnv.get_info: position, heading, stop -- and nothing else
        assert all(set(s) == {"position", "heading", "stop"} for s in states)
        assert math.dist(states[0]["position"], episodes[eid].start_position) < 1e-6
        assert [s["position"] for s in states[: len(line["positions"])]] == line["positions"]
        assert all(-math.pi < s["heading"] <= math.pi for s in states)
        stops = [s["stop"] for s in states]
        assert not any(stops[:-1]) and stops[-1] == line["stopped"]
        assert len(states) == len(line["positions"]) + int(line["stopped"])
    text = (out / "predictions.json").read_text()
    assert text == json.dumps(predictions, indent=2)  # as VLN-CE's json.dump(..., indent=2)

    # nothing to compare in a run without metrics: a clear refusal, not a traceback
    capsys.readouterr()
    assert main(["compare", str(out), str(out)]) == 2
    assert "no scored episode" in capsys.readouterr().err

    # the command writes the same file from the run folder
    again = tmp_path / "again.json"
    assert main(["predictions", str(out), "--out", str(again)]) == 0
    assert again.read_text() == text


def test_predictions_of_a_scored_run_and_of_an_unfinished_one(
    mini_split: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "scored"
    assert main(eval_argv(mini_split, out, "--limit", "1")) == 0
    assert not (out / "predictions.json").exists()  # a scored split has its metrics
    target = tmp_path / "p.json"
    assert main(["predictions", str(out), "--out", str(target)]) == 0
    predictions = json.loads(target.read_text())
    line = read_result_lines(out / "episodes.jsonl")[0]
    assert list(predictions) == [str(line["episode_id"])]
    assert [s["position"] for s in predictions[str(line["episode_id"])]][
        : len(line["positions"])
    ] == line["positions"]

    # a leaderboard takes every episode: a run that has not finished them is refused
    (out / "config.yaml").write_text(
        (out / "config.yaml").read_text().replace("limit: 1", "limit: 2")
    )
    capsys.readouterr()
    assert main(["predictions", str(out), "--out", str(tmp_path / "q.json")]) == 2
    err = capsys.readouterr().err
    assert "1 of the 2 selected episodes have not finished" in err
    assert not (tmp_path / "q.json").exists()


def test_the_real_test_split_resolves_without_gt(r2r_dir: Path) -> None:
    dataset = resolve_dataset(RunSettings(episodes=str(r2r_dir / "test.json.gz")))
    assert len(dataset.episodes) == 3408 and dataset.gt == {}
    assert all(not e.goals for e in dataset.episodes)


def test_the_mesh_env_walks_an_episode_without_goals(tmp_path: Path) -> None:
    """The simulator side of a Matterport leaderboard run: no goal, no geodesic field."""
    import numpy as np
    import trimesh

    from himemvln.core import Episode, Instruction, MoveTo, Stop, quaternion_from_heading
    from himemvln.envs.mesh import MeshEnv, MeshEnvConfig

    def box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> trimesh.Trimesh:
        m = trimesh.creation.box(extents=np.subtract(hi, lo))
        m.apply_translation(np.add(lo, hi) / 2)
        return m

    walls = [
        box((-2.1, 0, -2.1), (2.1, 2.6, -2)),
        box((-2.1, 0, 2), (2.1, 2.6, 2.1)),
        box((-2.1, 0, -2), (-2, 2.6, 2)),
        box((2, 0, -2), (2.1, 2.6, 2)),
    ]
    scene = trimesh.Scene([box((-2, -0.1, -2), (2, 0, 2)), *walls])
    path = tmp_path / "room.glb"
    path.write_bytes(scene.export(file_type="glb"))
    episode = Episode(
        "1",
        1,
        "room.glb",
        (0.0, 0.0, 1.0),
        quaternion_from_heading(0.0),
        (),
        Instruction("walk ahead and stop"),
        math.nan,
    )
    env = MeshEnv(path, MeshEnvConfig(rgb_size=8, depth_size=8))
    env.reset(episode)
    env.step(MoveTo(0.0, 1.0))
    env.step(Stop())
    record = env.trajectory()
    env.close()
    assert record.stopped and len(record.positions) == 5  # the start and four 0.25 m steps
    assert all(math.isnan(d) for d in record.geodesic_distances)
