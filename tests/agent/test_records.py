"""The agent's typed records read the episode lines runs have written, and write them back
unchanged (format version 1: the ``log`` of ``episodes.jsonl``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from himemvln.agent.records import AgentStep, EpisodeLog, line_log
from himemvln.core import MoveTo, Stop
from himemvln.errors import TrajectoryError

# An episode line as the agent wrote it before the records were typed (house-val episode 0,
# heuristic navigator; two of its steps and two graph nodes kept).
LINE_V1 = Path(__file__).parent / "data" / "episode_line_v1.json"


def _line() -> dict[str, Any]:
    return json.loads(LINE_V1.read_text())


def test_a_version_1_line_reads_into_fields() -> None:
    log = line_log(_line())
    assert log is not None
    assert log.episode_id == "0"
    first, last = log.steps
    assert first.step == 0 and isinstance(first.action, MoveTo)
    assert first.decision.choice == 1 and first.decision.record.parse_status == "no_llm"
    assert first.executed is not None and first.executed.travelled == 3.0
    assert first.localization is not None and first.localization.similarity == -1.0
    assert [c.id for c in first.candidates] == [0, 1, 2, 3, 4]
    assert first.timings.keys() >= {"waypoints_s", "navigator_s"}
    assert isinstance(last.action, Stop) and last.decision.is_stop and last.executed is None
    assert log.llm_usage is None  # the heuristic navigator has no LLM
    assert log.counters.fallbacks == 0
    assert log.localer is not None and log.localer.graph_nodes()[0]["visit_count"] >= 1
    assert log.globaler is not None and log.globaler.schema is not None
    assert log.globaler.schema["FinalTarget"] == "the sink"
    assert log.globaler.stats.extractions == 1


def test_reading_and_writing_a_line_changes_no_byte() -> None:
    data = _line()["log"]
    again = EpisodeLog.from_json(data).to_json()
    assert json.dumps(again) == json.dumps(data)


def test_a_step_with_its_image_keeps_it_and_one_without_writes_no_key() -> None:
    step = AgentStep.from_json(_line()["log"]["steps"][0])
    assert "view_strip" not in step.to_json()
    named = EpisodeLog.from_json(_line()["log"]).with_view_strips(["steps/0/000.png"])
    assert named.steps[0].view_strip == "steps/0/000.png" and named.steps[1].view_strip is None
    assert AgentStep.from_json(named.steps[0].to_json()).view_strip == "steps/0/000.png"


def test_an_episode_without_a_log_has_none() -> None:
    assert line_log({"episode_id": "7", "status": "error", "log": {}}) is None


def test_a_missing_field_names_the_episode_and_the_field() -> None:
    line = _line()
    del line["log"]["steps"][0]["decision"]
    with pytest.raises(TrajectoryError, match=r"episode 0: its log.*'decision'"):
        line_log(line)


# An episode line written by release 0.1.0 (commit 320ad8f, house-test episode 0, heuristic
# navigator; two steps kept): its LLM counts lived in ``counters`` and it has no ``llm_usage``.
LINE_RELEASE_0_1 = Path(__file__).parent / "data" / "episode_line_release_0_1.json"


def test_a_release_0_1_line_still_reads() -> None:
    line = json.loads(LINE_RELEASE_0_1.read_text())
    assert "llm_usage" not in line["log"]
    log = line_log(line)
    assert log is not None and len(log.steps) == 2
    assert log.llm_usage is None  # no LLM call in it
    assert log.counters.fallbacks == line["log"]["counters"]["fallbacks"]


def test_a_release_0_1_llm_line_keeps_its_counts() -> None:
    line = json.loads(LINE_RELEASE_0_1.read_text())
    line["log"]["counters"].update(
        llm_calls=3, prompt_tokens=900, completion_tokens=60, llm_latency_s=1.5, fallbacks=1
    )
    log = line_log(line)
    assert log is not None and log.llm_usage is not None
    usage = log.llm_usage
    assert (usage.calls, usage.prompt_tokens, usage.completion_tokens) == (3, 900, 60)
    assert usage.latency_s == 1.5 and usage.fallbacks == 1
    assert usage.attempts == 0  # that release did not count attempts
