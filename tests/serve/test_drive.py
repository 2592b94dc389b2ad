"""``himemvln drive`` through a real server walks exactly the in-process agent's trajectory."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from himemvln.cli.main import main

SETTINGS = [
    "env.rgb_size=64",
    "env.depth_size=64",
    "env.max_decision_steps=6",
    "localer.enabled=false",
]


@pytest.fixture(scope="module")
def tiny_split(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from himemvln.datasets.house_episodes import generate_split, write_split

    out = tmp_path_factory.mktemp("split")
    split = generate_split(range(1_000_000, 1_000_050), 1, 2)
    return write_split(split, out, "tiny")


def test_drive_equals_the_in_process_run(
    tiny_split: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from himemvln.agent.records import action_to_json
    from himemvln.eval.config import load_config
    from himemvln.eval.episode_loop import run_episode
    from himemvln.eval.factory import build_agent, build_env, resolve_dataset
    from himemvln.eval.runner import episode_seed
    from himemvln.serve.app import create_app
    from himemvln.serve.settings import ServeSettings
    from himemvln.serve.testing import running_server

    files = [f"run.episodes={tiny_split.episodes_path}", f"run.gt={tiny_split.gt_path}"]
    config = load_config(None, SETTINGS + files)
    dataset = resolve_dataset(config.run)
    episode = dataset.episodes[0]
    env = build_env(config, dataset)
    seed = episode_seed(config.run.seed, episode.episode_id)
    local = run_episode(env, build_agent(config), episode, seed=seed)
    env.close()
    assert local.error is None and local.record is not None
    assert local.record.steps >= 2  # a real walk, not an immediate stop

    app = create_app(ServeSettings(agent=config, log_dir=tmp_path / "logs"))
    with running_server(app) as url:
        argv = [
            "drive",
            "--server",
            url,
            "--house-episode",
            episode.episode_id,
            "--episodes",
            str(tiny_split.episodes_path),
            "--gt",
            str(tiny_split.gt_path),
            "--json",
        ] + [f"--set={s}" for s in SETTINGS]
        assert main(argv) == 0
    served = json.loads(capsys.readouterr().out)
    assert served["seed"] == seed
    assert served["trajectory"]["positions"] == [list(p) for p in local.record.positions]
    assert served["trajectory"]["stopped"] == local.record.stopped
    assert served["trajectory"]["steps"] == local.record.steps
    assert local.log is not None
    local_actions = [action_to_json(s.action) for s in local.log.steps]

    def plain(action: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in action.items() if k != "forward_steps" and v is not None}

    assert [plain(a) for a in served["actions"]] == [plain(a) for a in local_actions]
    assert 0.0 <= served["metrics"]["nDTW"] <= 1.0
    # The server's log holds the same decisions, for the record.
    log = (tmp_path / "logs" / f"{served['server_episode_id']}.jsonl").read_text().splitlines()
    assert sum(json.loads(line)["event"] == "step" for line in log) == local.record.steps


def test_unknown_episode_is_a_user_error(
    tiny_split: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "drive",
        "--server",
        "http://127.0.0.1:9",
        "--house-episode",
        "nope",
        "--episodes",
        str(tiny_split.episodes_path),
        "--gt",
        str(tiny_split.gt_path),
    ]
    assert main(argv) == 2
    assert "--house-episode nope" in capsys.readouterr().err
