"""An LLM run end to end: counters against the server's own request log, fallback warnings,
and a key that never reaches a file or the terminal."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from eval_helpers import deterministic_summary, llm_eval_argv

from himemvln.cli.main import main
from scripted_server import Reply, ScriptedServer, auth_401_echo, json_answer

SCHEMA_ANSWER = json.dumps(
    {"PrimaryDir": "straight, then left", "FinalTarget": "the bed", "NavPattern": "hallway -> bed"}
)


def mixed_server() -> Callable[[dict[str, Any]], Reply]:
    """Replies fixed by the request alone, so any two runs of an episode get the same ones:
    schema calls answered, some decisions a wrong id (a repair, sometimes a fallback), some
    requests a 503 the first time they are seen (a failed attempt, then the answer)."""
    seen: set[str] = set()

    def respond(body: dict[str, Any]) -> Reply:
        fmt = body.get("response_format") or {}
        if (fmt.get("json_schema") or {}).get("name") == "navigation_schema":
            return Reply(SCHEMA_ANSWER)
        key = hashlib.sha256(json.dumps(body["messages"], sort_keys=True).encode()).hexdigest()
        h = int(key[:8], 16)
        if h % 6 == 0 and key not in seen:
            seen.add(key)
            return Reply(status=503, error="loading")
        return Reply(json_answer(9 if h % 3 == 0 else 0))

    return respond


def llm_argv(split: dict[str, Path], out: Path, url: str, *extra: str) -> list[str]:
    return llm_eval_argv(
        split,
        out,
        url,
        "--set",
        "globaler.extractor=llm",
        # no schema cache: every schema call reaches the server
        "--set",
        "globaler.schema_cache=''",
        *extra,
    )


def _probes(summary: dict[str, Any]) -> int:
    """Chat requests a run's start-up negotiation sent (recorded with what it found)."""
    return int((summary["llm"].get("negotiated") or {}).get("probes", 0))


def test_summary_counts_what_the_server_saw_and_a_resumed_run_agrees(
    mini_split: dict[str, Path], tmp_path: Path
) -> None:
    with ScriptedServer(respond=mixed_server()) as server:
        assert main(llm_argv(mini_split, tmp_path / "straight", server.url, "--limit", "3")) == 0
        posts = len(server.chat_requests())
    straight = json.loads((tmp_path / "straight" / "summary.json").read_text())
    llm = straight["llm"]
    assert posts == llm["attempts"] + _probes(straight)  # every POST counted, failed ones too
    assert llm["schema_calls"] == 3  # one per episode, not 1 + 2 + 3
    assert llm["failed_attempts"] > 0 and llm["repair_attempts"] > 0
    assert llm["calls"] == llm["decision_steps"] + llm["repair_attempts"] + 3
    assert llm["prompt_tokens"] > 0 and llm["latency_s"] > 0
    assert straight["fallbacks"]["navigator_repair_attempts"] == llm["repair_attempts"]
    assert straight["fallbacks"]["schema_fallbacks"] == 0
    lines = [json.loads(x) for x in (tmp_path / "straight" / "episodes.jsonl").open()]
    assert sum(x["log"]["llm_usage"]["attempts"] for x in lines) == llm["attempts"]
    assert all(x["log"]["llm_usage"]["schema_calls"] == 1 for x in lines)

    resumed = tmp_path / "resumed"  # one episode, stopped, then the same command for three
    with ScriptedServer(respond=mixed_server()) as server:
        assert main(llm_argv(mini_split, resumed, server.url, "--limit", "1")) == 0
    with ScriptedServer(respond=mixed_server()) as server:
        assert main(llm_argv(mini_split, resumed, server.url, "--limit", "3")) == 0
    again = json.loads((resumed / "summary.json").read_text())
    assert deterministic_summary(again) == deterministic_summary(straight)


def test_a_run_of_fallbacks_says_so(
    mini_split: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "fallbacks"
    with ScriptedServer(default=Reply("I am not sure where to go.")) as server:
        main(llm_argv(mini_split, out, server.url, "--limit", "1"))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["llm"]["fallbacks"] == summary["llm"]["decision_steps"] > 0
    assert summary["llm"]["fallback_share"] == 1.0
    (warning,) = summary["warnings"]
    assert "100 % of the decisions" in warning and "fallback" in warning
    terminal = capsys.readouterr().out
    assert terminal.index("100 % of the decisions") > terminal.index("SR")  # after the table
    report = (out / "report.md").read_text().splitlines()
    top = "\n".join(report[:6])
    assert "100 % of the decisions" in top


SECRET = "sk-run-3c1f9e-never-in-a-file"


@pytest.mark.parametrize("refused_at", ["start", "first decision"])
def test_an_echoed_key_reaches_no_file_and_no_terminal(
    mini_split: dict[str, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    refused_at: str,
) -> None:
    monkeypatch.setenv("HIMEMVLN_API_KEY", SECRET)
    probes = 0 if refused_at == "start" else 1

    def respond(body: dict[str, Any]) -> Reply:
        nonlocal probes
        if probes:  # the negotiation probe passes, the next request is refused
            probes -= 1
            return Reply('{"ok": true}')
        return auth_401_echo()

    out = tmp_path / "refused"
    with ScriptedServer(respond=respond) as server:
        code = main(llm_argv(mini_split, out, server.url, "--limit", "2"))
        sent = [r.headers for r in server.chat_requests()]
    assert code != 0
    assert any(SECRET in json.dumps(h) for h in sent)  # the key went out, and came back
    terminal = capsys.readouterr()
    assert "401" in terminal.out + terminal.err
    files = [f for f in out.rglob("*") if f.is_file()] if out.exists() else []
    for text in [terminal.out, terminal.err, *(f.read_text(errors="replace") for f in files)]:
        assert SECRET not in text and "Bearer sk" not in text
