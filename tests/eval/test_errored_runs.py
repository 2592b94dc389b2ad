"""Results you can trust: errored episodes, the circuit breaker, exit codes, resume rules and
provenance, through ``himemvln eval`` on a tiny house split."""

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

import numpy as np
import pytest
from eval_helpers import eval_argv

from himemvln.cli.main import main
from himemvln.datasets.r2r import load_episodes, load_ground_truth, save_episodes
from himemvln.eval.results import RunLines, read_result_lines
from himemvln.memory.feature_space import FeatureSpace, shipped_feature_space_path

EXIT_INCOMPLETE = 3


def _split_with(mini_split: dict[str, Path], out: Path, broken: set[int]) -> dict[str, Path]:
    """The mini split with the episodes at positions ``broken`` in a house that does not
    exist (an EnvError at reset: an errored episode)."""
    episodes = load_episodes(mini_split["episodes"])
    episodes = [
        dataclasses.replace(e, scene_id="house/does-not-exist") if i in broken else e
        for i, e in enumerate(episodes)
    ]
    out.mkdir(parents=True, exist_ok=True)
    save_episodes(out / "split.json.gz", episodes)
    return {**mini_split, "episodes": out / "split.json.gz"}


def _summary(out: Path) -> dict[str, Any]:
    return json.loads((out / "summary.json").read_text())


def test_the_breaker_stops_the_run_and_a_rerun_retries_only_what_did_not_finish(
    mini_split: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    split = _split_with(mini_split, tmp_path / "data", broken={0, 1})
    out = tmp_path / "run"
    argv = eval_argv(split, out, "--max-consecutive-errors", "2")
    assert main(argv) == EXIT_INCOMPLETE
    printed = " ".join(capsys.readouterr().out.split())
    assert "2 episodes errored (not scored; rerun the same command to retry them), 2 pending" in (
        printed
    )
    assert "circuit breaker stopped the run: 2 errored episodes in a row" in printed
    assert "EnvError" in printed and "0 new episode(s)" not in printed
    summary = _summary(out)
    assert summary["episodes"] == 0 and summary["episodes_errored"] == 2
    assert summary["episodes_pending"] == 2 and not summary["complete"]
    assert summary["metrics"] is None and "EnvError" in summary["stopped_by"]
    assert [c["episodes"] for c in summary["errors"]["causes"]] == [["0", "1"]]  # one cause
    lines = read_result_lines(out / "episodes.jsonl")
    assert [line["status"] for line in lines] == ["error", "error"]

    # --no-retry-errors: the pending episodes run, the errored ones stay as they are
    assert main([*argv, "--no-retry-errors"]) == EXIT_INCOMPLETE
    state = RunLines.of(read_result_lines(out / "episodes.jsonl"))
    assert sorted(state.finished) == ["2", "3"] and sorted(state.errored) == ["0", "1"]
    assert len(read_result_lines(out / "episodes.jsonl")) == 4
    summary = _summary(out)
    assert summary["episodes"] == 2 and summary["metrics"] is not None
    assert summary["episodes_pending"] == 0 and summary["stopped_by"] is None

    # the default rerun retries the errored ones (still broken: errored again, appended)
    capsys.readouterr()
    assert main(argv) == EXIT_INCOMPLETE
    assert "retrying 2 errored" in " ".join(capsys.readouterr().err.split())
    lines = read_result_lines(out / "episodes.jsonl")
    assert len(lines) == 6 and [line["episode_id"] for line in lines[4:]] == ["0", "1"]


def test_every_exit_code(mini_split: dict[str, Path], tmp_path: Path) -> None:
    assert main(eval_argv(mini_split, tmp_path / "ok", "--limit", "1")) == 0
    split = _split_with(mini_split, tmp_path / "data", broken={0})
    assert main(eval_argv(split, tmp_path / "errored", "--limit", "1")) == EXIT_INCOMPLETE
    assert main(eval_argv(mini_split, tmp_path / "bad", "--set", "run.workers=0")) == 2


def test_a_failed_start_leaves_nothing_that_blocks_the_fix(
    mini_split: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    wrong = {**mini_split, "houses": tmp_path / "no-such-houses"}
    assert main(eval_argv(wrong, out, "--limit", "1")) == 2
    assert "no-such-houses" in capsys.readouterr().err
    assert main(eval_argv(mini_split, out, "--limit", "1")) == 0  # the fix the error named


def test_keys_that_do_not_change_results_may_change_on_resume(
    mini_split: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert main(eval_argv(mini_split, out, "--limit", "1")) == 0
    moved = ["--max-consecutive-errors", "5", "--workers", "2", "--protocol", "opennav"]
    assert main(eval_argv(mini_split, out, "--limit", "1", *moved)) == 0
    assert "1 of 1 episodes already finished" in capsys.readouterr().err
    assert len(read_result_lines(out / "episodes.jsonl")) == 1
    # the LLM navigator's server and key variable may move too (they are its keys only)
    from himemvln.eval.config import load_config

    llm = load_config(None, ["navigator.kind=llm"])
    elsewhere = load_config(
        None,
        [
            "navigator.kind=llm",
            "navigator.url=http://10.0.0.7:8001/v1",
            "navigator.api_key_env=OTHER_KEY",
        ],
    )
    assert llm.fingerprint() == elsewhere.fingerprint()


def test_a_folder_resumed_with_another_feature_space_file_is_refused(
    mini_split: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    shipped_path = shipped_feature_space_path("efficientnet-lite0")
    assert shipped_path is not None
    space_file = tmp_path / "space.features.npz"
    space_file.write_bytes(shipped_path.read_bytes())
    out = tmp_path / "run"
    argv = eval_argv(
        mini_split, out, "--limit", "1", "--set", f"localer.feature_space={space_file}"
    )
    assert main(argv) == 0
    provenance = json.loads((out / "provenance.json").read_text())
    assert provenance["files"]["localer.feature_space"]["path"] == str(space_file)
    assert provenance["files"]["localer.feature_space"]["sha256"].startswith("sha256:")
    assert {"episodes", "gt", "encoder.weights"} <= set(provenance["files"])

    # the same path, other contents: another agent
    shipped = FeatureSpace.load(space_file)
    basis = None if shipped.basis is None else np.array(shipped.basis[:128])
    FeatureSpace(mean=np.array(shipped.mean), basis=basis, scale=shipped.scale).save(space_file)
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "provenance.files.localer.feature_space" in err and "content differs" in err
    assert len(read_result_lines(out / "episodes.jsonl")) == 1  # refusing loses nothing


def test_workers_report_a_start_up_error_as_one_worker_does(
    mini_split: dict[str, Path], tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    # a VLM tagger without an LLM navigator is refused when the agent is built, in the workers
    bad = ["--limit", "2", "--set", "describer.tagger=vlm"]
    assert main(eval_argv(mini_split, tmp_path / "w1", *bad)) == 2
    one = capfd.readouterr().err.strip().splitlines()
    assert main(eval_argv(mini_split, tmp_path / "w2", *bad, "--workers", "2")) == 2
    two = capfd.readouterr().err.strip().splitlines()
    assert one == two and len(one) == 1 and one[0].startswith("error: ")
    assert "describer.tagger=vlm needs navigator.kind=llm" in one[0]


def test_a_missing_shipped_data_file_is_an_error_naming_the_file_and_the_fix(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from himemvln.errors import ConfigError
    from himemvln.memory import feature_space

    # an install whose wheel lost the package data (the files are looked up in a folder
    # that does not exist)
    monkeypatch.setattr(feature_space, "SHIPPED_DIR", "data-not-installed")
    with pytest.raises(ConfigError) as err:
        feature_space.shipped_feature_space_path("efficientnet-lite0")
    message = str(err.value)
    assert "efficientnet-lite0.features.npz: missing" in message
    assert "Reinstall" in message and "localer.feature_space" in message
    assert feature_space.shipped_feature_space_path("some-other-encoder") is None


def test_gt_is_still_required_for_a_scored_episodes_file(
    mini_split: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "eval",
        "--episodes",
        str(mini_split["episodes"]),
        "--out",
        str(tmp_path / "r"),
        "--scenes-dir",
        str(mini_split["houses"]),
        "--quiet",
    ]
    assert main(argv) == 2
    assert "needs its ground truth" in capsys.readouterr().err
    assert load_ground_truth(mini_split["gt"])  # the fixture's gt exists: the flag was missing


def _worker_pids(parent: int) -> list[int]:
    """The pool's worker processes of ``parent`` (spawned: their command line runs
    multiprocessing's spawn_main; the resource tracker does not)."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == parent and b"spawn_main" in cmdline:
            pids.append(int(stat.parent.name))
    return pids


def test_a_killed_worker_errors_its_episodes_and_the_run_goes_on(
    mini_split: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    argv = [
        sys.executable,
        "-m",
        "himemvln.cli.main",
        *eval_argv(mini_split, out, "--workers", "2", "--no-plots"),
    ]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    results = out / "episodes.jsonl"
    killed = None
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline and proc.poll() is None and killed is None:
            if results.exists() and results.read_text().count("\n") >= 1:
                workers = _worker_pids(proc.pid)
                if workers:
                    killed = workers[0]
                    os.kill(killed, signal.SIGKILL)  # as the kernel's OOM killer would
            time.sleep(0.02)
        assert killed is not None, "the run ended before a worker could be killed"
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == EXIT_INCOMPLETE, err
    assert "Traceback" not in err and "BrokenProcessPool" not in err
    state = RunLines.of(read_result_lines(results))
    assert state.errored and len(state.finished) + len(state.errored) == 4  # a new pool ran on
    assert {line["error"]["type"] for line in state.errored.values()} == {"WorkerDied"}
    summary = _summary(out)
    assert summary["episodes_errored"] == len(state.errored) and not summary["complete"]

    assert main(eval_argv(mini_split, out, "--no-plots")) == 0  # the rerun retries them
    assert sorted(RunLines.of(read_result_lines(results)).finished) == ["0", "1", "2", "3"]
    assert _summary(out)["complete"]
