"""An LLM server that goes away mid-run: its episodes are errors, not results; the circuit
breaker stops the run; the same command, once the server is back, finishes it with the
summary of a run that was never interrupted."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from eval_helpers import deterministic_summary, llm_eval_argv, read_summary, run_state

from himemvln.cli.main import main
from scripted_server import Reply, ScriptedServer, auth_401_echo, json_answer

EXIT_INCOMPLETE = 3


def _argv(split: dict[str, Path], out: Path, url: str, *extra: str) -> list[str]:
    return llm_eval_argv(split, out, url, "--limit", "3", *extra)


def test_a_server_killed_mid_run_stops_it_and_the_rerun_ends_as_if_never_interrupted(
    mini_split: dict[str, Path], tmp_path: Path
) -> None:
    straight = tmp_path / "straight"
    with ScriptedServer() as server:
        assert main(_argv(mini_split, straight, server.url)) == 0
    uninterrupted = read_summary(straight)
    first = run_state(straight).finished["0"]
    # the chat requests up to the end of episode 0 (negotiation probes, then its attempts)
    through_first = int(uninterrupted["llm"]["negotiated"]["probes"])
    through_first += int(first["log"]["llm_usage"]["attempts"])

    out = tmp_path / "killed"
    server = ScriptedServer(die_after=through_first + 2).start()  # dies inside episode 1
    port = server.port
    try:
        assert main(_argv(mini_split, out, server.url, "--max-consecutive-errors", "1")) == (
            EXIT_INCOMPLETE
        )
    finally:
        server.stop()
    state = run_state(out)
    assert sorted(state.finished) == ["0"] and sorted(state.errored) == ["1"]
    error_line = state.errored["1"]
    assert error_line["error"]["type"] == "LLMError" and "positions" not in error_line
    assert error_line["walked"] is not None and len(error_line["walked"]["positions"]) >= 1
    summary = read_summary(out)
    assert summary["episodes"] == 1 and summary["episodes_errored"] == 1
    assert summary["episodes_pending"] == 1 and not summary["complete"]
    assert "LLMError" in summary["stopped_by"]

    # the server is back at the same URL: the same command runs only episodes 1 and 2
    with ScriptedServer(bind_port=port) as again:
        assert main(_argv(mini_split, out, again.url, "--max-consecutive-errors", "1")) == 0
        sent = len(again.chat_requests())
    state = run_state(out)
    expected = int(read_summary(out)["llm"]["negotiated"]["probes"]) + sum(
        int(state.finished[eid]["log"]["llm_usage"]["attempts"]) for eid in ("1", "2")
    )
    assert sent == expected  # nothing was asked for episode 0
    assert sorted(state.finished) == ["0", "1", "2"] and not state.errored
    assert deterministic_summary(read_summary(out)) == deterministic_summary(uninterrupted)


def test_a_refused_key_mid_run_stops_the_run_at_once(
    mini_split: dict[str, Path], tmp_path: Path
) -> None:
    answered = {"n": 0}

    def respond(body: dict[str, Any]) -> Reply:
        answered["n"] += 1  # a key revoked after a few requests: 401 from then on
        return Reply(json_answer(0)) if answered["n"] <= 3 else auth_401_echo()

    out = tmp_path / "run"
    with ScriptedServer(respond=respond) as server:
        assert main(_argv(mini_split, out, server.url)) == EXIT_INCOMPLETE
    state = run_state(out)
    assert not state.finished and sorted(state.errored) == ["0"]
    error = state.errored["0"]["error"]
    assert error["fatal"] is True and error["type"] == "LLMFatalError"
    summary = read_summary(out)
    assert summary["episodes_pending"] == 2  # stopped at the first, not after three
    assert "retrying cannot fix this" in summary["stopped_by"]


def test_another_model_behind_a_new_url_is_refused_on_resume(
    mini_split: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    # llama.cpp-style servers list one model under its file name, whatever --model says
    with ScriptedServer(models=("small-model.gguf",)) as server:
        assert main(_argv(mini_split, out, server.url, "--limit", "1")) == 0
    provenance = json.loads((out / "provenance.json").read_text())
    assert provenance["llm_model_id"] == "small-model.gguf"
    with ScriptedServer(models=("small-model.gguf",)) as moved:  # the same model elsewhere
        assert main(_argv(mini_split, out, moved.url, "--limit", "1")) == 0
    capsys.readouterr()
    with ScriptedServer(models=("other-model.gguf",)) as other:
        assert main(_argv(mini_split, out, other.url, "--limit", "1")) == 2
        assert not other.chat_requests()[1:]  # at most the start-up probe; no episode ran
    err = capsys.readouterr().err
    assert "provenance.llm_model_id: 'small-model.gguf' -> 'other-model.gguf'" in err
