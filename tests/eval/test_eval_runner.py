"""End-to-end ``himemvln eval`` on a tiny house split: outputs, resume, failures, parallelism."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from eval_helpers import SMALL, eval_argv

from himemvln.cli.main import main
from himemvln.errors import ConfigError
from himemvln.eval.config import load_config
from himemvln.eval.factory import resolve_dataset
from himemvln.eval.pipeline import evaluate
from himemvln.eval.results import read_result_lines


def _deterministic(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary without its wall-clock timings (the only part a rerun may change)."""
    return {k: v for k, v in summary.items() if k != "timing"}


@pytest.fixture(scope="module")
def full_run(mini_split: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run") / "full"
    assert main(eval_argv(mini_split, out)) == 0
    return out


def test_every_output_is_written_and_parseable(full_run: Path) -> None:
    config = yaml.safe_load((full_run / "config.yaml").read_text())
    assert config["env"]["rgb_size"] == 64
    lines = read_result_lines(full_run / "episodes.jsonl")
    assert len(lines) == 4
    for line in lines:
        assert line["error"] is None
        assert len(line["positions"]) == len(line["geodesic_distances"]) >= 1
        assert set(line["metrics"]) == {"vlnce", "opennav"}
        steps = line["log"]["steps"]
        assert steps, "every episode records its decision steps"
        assert "decision" in steps[0] and "candidates" in steps[0]
        assert line["log"]["localer"]["graph"]["num_nodes"] >= 1
    summary = json.loads((full_run / "summary.json").read_text())
    assert summary["episodes"] == 4 and summary["complete"]
    assert summary["errors"]["count"] == 0
    assert {"vlnce", "opennav"} == set(summary["metrics"])
    report = (full_run / "report.md").read_text()
    assert (
        "| protocol | TL (m) | NE (m) | nDTW (%) | OSR (%) | SR (%) | SPL (%) | SDTW (%) |"
        in report
    )
    for name in ("stats_ep_mini.json", "stats_mini.json"):
        stats = json.loads((full_run / name).read_text())
        assert stats
    per_ep = json.loads((full_run / "stats_ep_mini.json").read_text())
    assert set(per_ep) == {str(line["episode_id"]) for line in lines}
    assert {"distance_to_goal", "success", "spl", "ndtw", "path_length"} <= set(
        next(iter(per_ep.values()))
    )
    plots = sorted((full_run / "plots").glob("episode_*.png"))
    assert len(plots) == 4 and all(p.stat().st_size > 5000 for p in plots)


@pytest.mark.parametrize("protocol", ["vlnce", "opennav"])
def test_score_of_the_episodes_file_equals_the_summary(
    full_run: Path, mini_split: dict[str, Path], protocol: str, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "score",
        "--episodes",
        str(mini_split["episodes"]),
        "--gt",
        str(mini_split["gt"]),
        "--trajectories",
        str(full_run / "episodes.jsonl"),
        "--protocol",
        protocol,
        "--json",
    ]
    assert main(argv) == 0
    scored = json.loads(capsys.readouterr().out)
    summary = json.loads((full_run / "summary.json").read_text())
    assert scored["episodes"] == summary["episodes"]
    for key, value in summary["metrics"][protocol].items():
        assert scored["metrics"][key] == pytest.approx(value, nan_ok=True), key


def test_rerun_resumes_without_running_anything(
    full_run: Path, mini_split: dict[str, Path], tmp_path: Path
) -> None:
    before = json.loads((full_run / "summary.json").read_text())
    config = load_config(None, _overrides(mini_split))
    outcome = evaluate(config, full_run, plots=False)
    assert outcome.new_episodes == 0
    assert _deterministic(outcome.summary) == _deterministic(before)
    assert len(read_result_lines(full_run / "episodes.jsonl")) == 4


def test_resuming_with_another_configuration_is_refused(
    full_run: Path, mini_split: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(eval_argv(mini_split, full_run, "--no-localer")) == 2
    message = capsys.readouterr().err
    assert "localer.enabled: True -> False" in message and str(full_run) in message
    # refusing loses nothing
    assert len(read_result_lines(full_run / "episodes.jsonl")) == 4
    config = load_config(None, [*_overrides(mini_split), "localer.enabled=false"])
    with pytest.raises(ConfigError, match="different configuration"):
        evaluate(config, full_run, plots=False)


def test_an_errored_episode_is_recorded_not_scored_and_the_run_goes_on(
    mini_split: dict[str, Path], tmp_path: Path
) -> None:
    config = load_config(None, _overrides(mini_split))
    dataset = resolve_dataset(config.run, config.env.scenes_dir)
    broken = dataclasses.replace(dataset.episodes[1], scene_id="house/does-not-exist")
    dataset = dataclasses.replace(
        dataset, episodes=(dataset.episodes[0], broken, *dataset.episodes[2:])
    )
    outcome = evaluate(config, tmp_path / "out", dataset=dataset, plots=False)
    summary = outcome.summary
    assert summary["errors"]["count"] == 1 and summary["errors"]["episodes"] == [broken.episode_id]
    assert summary["episodes"] == 3 and summary["episodes_errored"] == 1
    assert not summary["complete"] and not outcome.complete
    lines = read_result_lines(tmp_path / "out" / "episodes.jsonl")
    errored = [line for line in lines if line["episode_id"] == broken.episode_id]
    assert len(errored) == 1 and errored[0]["status"] == "error"
    error = errored[0]["error"]
    assert error["type"] == "EnvError" and "does-not-exist" in error["message"]
    assert "Traceback" in error["traceback"] and len(error["traceback_digest"]) == 12
    assert "positions" not in errored[0] and "metrics" not in errored[0]  # not a result
    assert errored[0]["walked"] is None  # it failed in reset: nothing walked
    assert "does-not-exist" in (tmp_path / "out" / "run.log").read_text()
    assert outcome.report is not None and broken.episode_id not in outcome.report.per_episode
    report = (tmp_path / "out" / "report.md").read_text()
    assert report.split("\n")[2].startswith("**1 episode errored")


def test_killed_run_resumes_to_the_same_summary(
    full_run: Path, mini_split: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "killed"
    argv = [sys.executable, "-m", "himemvln.cli.main", *eval_argv(mini_split, out)]
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    results = out / "episodes.jsonl"
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if results.exists() and results.read_text().count("\n") >= 1:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    done_before = len(read_result_lines(results))
    assert 1 <= done_before < 4
    assert main(eval_argv(mini_split, out)) == 0
    resumed = json.loads((out / "summary.json").read_text())
    uninterrupted = json.loads((full_run / "summary.json").read_text())
    assert _deterministic(resumed) == _deterministic(uninterrupted)


def test_two_workers_give_the_same_results(
    full_run: Path, mini_split: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "parallel"
    assert main(eval_argv(mini_split, out, "--workers", "2")) == 0
    parallel = json.loads((out / "summary.json").read_text())
    serial = json.loads((full_run / "summary.json").read_text())
    assert _deterministic(parallel)["metrics"] == _deterministic(serial)["metrics"]


def _overrides(split: dict[str, Path]) -> list[str]:
    pairs = [
        f"run.episodes={split['episodes']}",
        f"run.gt={split['gt']}",
        f"env.scenes_dir={split['houses']}",
    ]
    return pairs + [s for s in SMALL if s != "--set"]
