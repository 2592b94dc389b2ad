"""The Ray executor on a local Ray instance (num_cpus=2): the same summary as the local
executor, a killed actor's episode retried, a SIGKILLed driver resumed, and a dead LLM
endpoint's workers moved to the other one. Ray is in the dev extra, so CI runs these."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from eval_helpers import deterministic_summary, eval_argv, read_summary, run_state

from himemvln.cli.main import main
from himemvln.eval.results import read_result_lines
from scripted_server import ScriptedServer

try:
    import ray
except ImportError:
    if os.environ.get("CI"):
        raise  # CI installs the dev extra, which has Ray: a missing Ray is a failure there
    pytest.skip("Ray is not installed: pip install -e '.[ray]'", allow_module_level=True)

EXIT_INCOMPLETE = 3
RAY = ["--executor", "ray", "--workers", "2", "--no-plots"]


@pytest.fixture
def local_ray() -> Iterator[None]:
    """A Ray instance the test can reach too (the executor joins it and leaves it up)."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def local_run(mini_split: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local") / "run"
    assert main(eval_argv(mini_split, out, "--workers", "1", "--no-plots")) == 0
    return out


def _busy_actor_pids() -> list[int]:
    """Processes of Ray actors running an episode (Ray titles them ray::Class.method)."""
    pids = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if cmdline.read_bytes().startswith(b"ray::EpisodeWorker.run"):
                pids.append(int(cmdline.parent.name))
        except OSError:
            continue
    return pids


def test_two_actors_give_the_summary_of_one_local_worker(
    local_run: Path, mini_split: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "ray"
    assert main(eval_argv(mini_split, out, *RAY)) == 0  # starts and stops its own Ray
    assert not ray.is_initialized()
    assert deterministic_summary(read_summary(out)) == deterministic_summary(
        read_summary(local_run)
    )
    ray_lines = {line["episode_id"]: line for line in read_result_lines(out / "episodes.jsonl")}
    for line in read_result_lines(local_run / "episodes.jsonl"):
        assert ray_lines[line["episode_id"]]["positions"] == line["positions"]


def _kill_one_busy_actor(killed: list[int]) -> threading.Thread:
    def kill() -> None:
        deadline = time.monotonic() + 300
        while not killed and time.monotonic() < deadline:
            busy = _busy_actor_pids()
            if busy:
                os.kill(busy[0], signal.SIGKILL)  # as the kernel's OOM killer would
                killed.append(busy[0])
            time.sleep(0.05)

    killer = threading.Thread(target=kill, daemon=True)
    killer.start()
    return killer


def test_an_actor_killed_mid_episode_is_replaced_and_its_episode_retried(
    local_ray: None, local_run: Path, mini_split: dict[str, Path], tmp_path: Path
) -> None:
    killed: list[int] = []
    killer = _kill_one_busy_actor(killed)
    out = tmp_path / "ray"
    assert main(eval_argv(mini_split, out, *RAY)) == 0
    killer.join(timeout=1)
    assert killed, "no actor was caught running an episode"
    assert sorted(run_state(out).finished) == ["0", "1", "2", "3"] and not run_state(out).errored
    assert deterministic_summary(read_summary(out)) == deterministic_summary(
        read_summary(local_run)
    )
    assert "its actor died" in (out / "run.log").read_text()


def test_with_no_retries_left_the_killed_actors_episode_is_a_worker_died_error(
    local_ray: None, mini_split: dict[str, Path], tmp_path: Path
) -> None:
    killed: list[int] = []
    killer = _kill_one_busy_actor(killed)
    out = tmp_path / "ray"
    argv = eval_argv(mini_split, out, *RAY, "--set", "executor.max_retries=0")
    assert main(argv) == EXIT_INCOMPLETE
    killer.join(timeout=1)
    assert killed
    state = run_state(out)
    assert state.errored and len(state.finished) + len(state.errored) == 4  # the rest ran on
    for line in state.errored.values():
        assert (
            line["error"]["type"] == "WorkerDied" and "retried 0 times" in line["error"]["message"]
        )
    assert read_summary(out)["episodes_errored"] == len(state.errored)


def test_a_path_missing_on_a_node_stops_the_run_before_any_episode(
    local_ray: None, mini_split: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "not-on-this-node"
    argv = eval_argv(
        mini_split, tmp_path / "ray", *RAY, "--set", f"executor.required_paths=[{missing}]"
    )
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"node {socket.gethostname()}: {missing} does not exist there" in err
    assert not run_state(tmp_path / "ray").finished


def test_a_sigkilled_driver_resumes(
    local_run: Path, mini_split: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "ray"
    argv = [sys.executable, "-m", "himemvln.cli.main", *eval_argv(mini_split, out, *RAY)]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    results = out / "episodes.jsonl"
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if results.exists() and results.read_text().count("\n") >= 1:
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.05)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read() if proc.stderr else ""
    done_before = len(run_state(out).finished)
    assert 1 <= done_before < 4
    assert main(eval_argv(mini_split, out, *RAY)) == 0
    assert sorted(run_state(out).finished) == ["0", "1", "2", "3"]
    assert deterministic_summary(read_summary(out)) == deterministic_summary(
        read_summary(local_run)
    )


def test_a_dead_endpoint_moves_its_workers_to_the_other(
    mini_split: dict[str, Path], tmp_path: Path
) -> None:
    llm = [
        "--navigator",
        "llm",
        "--model",
        "scripted-model",
        "--set",
        "run.max_consecutive_errors=1",
    ]
    # 4 chat requests: its negotiation probes and the first steps of an episode
    dying = ScriptedServer(die_after=4).start()
    alive = ScriptedServer().start()
    out = tmp_path / "ray"
    try:
        argv = eval_argv(
            mini_split, out, *RAY, *llm, "--llm-url", dying.url, "--llm-url", alive.url
        )
        assert main(argv) == 0
    finally:
        dying.stop()
        alive.stop()
    state = run_state(out)
    assert sorted(state.finished) == ["0", "1", "2", "3"] and not state.errored
    log = (out / "run.log").read_text()
    assert f"LLM endpoint {dying.url} is down" in log
    assert f"on {alive.url}" in log  # the episode that errored there ran again on the other
    assert len(dying.chat_requests()) == 4
    summary = read_summary(out)
    assert summary["complete"] and summary["episodes_errored"] == 0


def test_without_ray_installed_the_run_stops_naming_the_extra(
    mini_split: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the extra were not installed
    out = tmp_path / "ray"
    assert main(eval_argv(mini_split, out, *RAY)) == 2
    assert "pip install -e '.[ray]'" in capsys.readouterr().err
    assert not out.exists()  # refused before the run folder is touched
