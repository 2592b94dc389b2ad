"""The Globaler: LLM schema path (scripted), cache, fallbacks, CameFrom, origin, prompt."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from himemvln.errors import LLMFatalError
from himemvln.memory import (
    DeadReckoning,
    Globaler,
    GlobalerConfig,
    SchemaLLM,
    default_cache_path,
    parse_schema_answer,
    rule_schema,
)
from himemvln.memory.globaler import ANSWER_SCHEMA

INSTRUCTION = "Walk past the sofa and turn left into the hallway. Stop at the bathroom door."
GOOD = json.dumps(
    {
        "PrimaryDir": "straight, then left",
        "FinalTarget": "the bathroom door",
        "NavPattern": "sofa -> hallway -> bathroom door",
    }
)


class ScriptedLLM:
    """Answers from a script and records every chat it was sent."""

    def __init__(self, answers: list[str], model_name: str = "scripted-1") -> None:
        self.answers = list(answers)
        self.model_name = model_name
        self.calls: list[list[dict[str, str]]] = []
        self.schemas: list[Mapping[str, Any]] = []

    def complete_schema(
        self, messages: list[dict[str, str]], json_schema: Mapping[str, Any]
    ) -> str:
        self.calls.append(messages)
        self.schemas.append(json_schema)
        return self.answers.pop(0)


class FailingLLM:
    model_name = "down"

    def complete_schema(
        self, messages: list[dict[str, str]], json_schema: Mapping[str, Any]
    ) -> str:
        raise ConnectionError("server unreachable")


def globaler(tmp_path: Path, llm: SchemaLLM | None, **kw: object) -> Globaler:
    options: dict[str, Any] = {"extractor": "llm", **kw}
    cfg = GlobalerConfig(schema_cache=str(tmp_path / "cache.json"), **options)
    return Globaler(cfg, llm)


def test_scripted_llm_is_a_schema_llm() -> None:
    assert isinstance(ScriptedLLM([]), SchemaLLM)


def test_llm_answer_is_parsed_and_one_call_is_made(tmp_path: Path) -> None:
    llm = ScriptedLLM([f"Sure! ```json\n{GOOD}\n```"])
    g = globaler(tmp_path, llm)
    s = g.reset(INSTRUCTION)
    assert s is not None and s.source == "llm"
    assert (s.primary_dir, s.final_target) == ("straight, then left", "the bathroom door")
    assert s.directions == ("straight", "left") and s.landmarks[-1] == "bathroom door"
    assert len(llm.calls) == 1
    roles = [m["role"] for m in llm.calls[0]]
    assert roles == ["system", "user"] and INSTRUCTION in llm.calls[0][1]["content"]
    assert g.stats.llm_calls == 1 and g.stats.fallbacks == 0
    assert llm.schemas == [ANSWER_SCHEMA]  # sent as the response format's schema


def test_garbage_answer_falls_back_to_the_rules_and_is_counted(tmp_path: Path) -> None:
    llm = ScriptedLLM(["I think you should go left.", '{"FinalTarget": ""}'])
    g = globaler(tmp_path, llm)
    assert g.reset(INSTRUCTION) == rule_schema(INSTRUCTION)
    assert g.stats.fallbacks == 1 and g.stats.llm_calls == 1
    assert g.reset(INSTRUCTION) == rule_schema(INSTRUCTION)
    assert g.stats.fallbacks == 1 and g.stats.llm_calls == 1  # this episode's, not a sum
    assert len(llm.calls) == 2
    assert not (tmp_path / "cache.json").exists()  # an unusable answer is not cached


def test_client_error_falls_back(tmp_path: Path) -> None:
    g = globaler(tmp_path, FailingLLM())
    assert g.reset(INSTRUCTION) == rule_schema(INSTRUCTION)
    assert g.stats.fallbacks == 1


class RefusedKeyLLM:
    model_name = "refused"

    def complete_schema(
        self, messages: list[dict[str, str]], json_schema: Mapping[str, Any]
    ) -> str:
        raise LLMFatalError("HTTP 401: the server rejected the API key")


def test_fatal_llm_error_is_raised_not_hidden_behind_the_rules(tmp_path: Path) -> None:
    with pytest.raises(LLMFatalError, match="401"):
        globaler(tmp_path, RefusedKeyLLM()).reset(INSTRUCTION)


def test_cache_hit_costs_no_call(tmp_path: Path) -> None:
    first = ScriptedLLM([GOOD])
    globaler(tmp_path, first).reset(INSTRUCTION)
    rerun = ScriptedLLM([])  # would raise IndexError if called
    g = globaler(tmp_path, rerun)
    s = g.reset(INSTRUCTION)
    assert s is not None and s.source == "llm-cache" and s.final_target == "the bathroom door"
    assert rerun.calls == [] and g.stats.cache_hits == 1 and g.stats.llm_calls == 0
    other_model = ScriptedLLM([GOOD], model_name="other")
    globaler(tmp_path, other_model).reset(INSTRUCTION)
    assert len(other_model.calls) == 1  # the key is (instruction, model)


def test_corrupt_cache_is_started_afresh(tmp_path: Path) -> None:
    (tmp_path / "cache.json").write_text("{not json", "utf-8")
    llm = ScriptedLLM([GOOD])
    assert globaler(tmp_path, llm).reset(INSTRUCTION).source == "llm"  # type: ignore[union-attr]
    assert len(json.loads((tmp_path / "cache.json").read_text("utf-8"))) == 1


def test_default_cache_path_follows_the_environment(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("HIMEMVLN_CACHE", str(tmp_path))
    assert default_cache_path() == tmp_path / "schema_cache.json"


def test_parse_schema_answer_variants() -> None:
    fields = parse_schema_answer(
        '{"primary_dir": ["left", "right"], "final target": "the sink", "nav_pattern": "a"}'
    )
    assert fields == {
        "PrimaryDir": "left, then right",
        "FinalTarget": "the sink",
        "NavPattern": "a",
    }
    assert parse_schema_answer('{"FinalTarget": "x"}') == {
        "FinalTarget": "x",
        "PrimaryDir": "not specified",
        "NavPattern": "not specified",
    }
    for bad in ("", "no json here", "[1, 2]", '{"PrimaryDir": "left"}', "{broken"):
        assert parse_schema_answer(bad) is None


def test_rules_only_without_an_llm_or_when_told(tmp_path: Path) -> None:
    assert globaler(tmp_path, None).reset(INSTRUCTION).source == "rules"  # type: ignore[union-attr]
    llm = ScriptedLLM([GOOD])
    assert globaler(tmp_path, llm, extractor="rules").reset(INSTRUCTION).source == "rules"  # type: ignore[union-attr]
    assert llm.calls == []


# -- moves ----------------------------------------------------------------------------------
def test_origin_after_forward_then_left() -> None:
    """2 m forward, turn left 90 deg, 2 m: the start is behind and to the LEFT, 2.83 m.

    (Facing west after the turn, the start lies to the south-east: east is behind, south is
    on the left hand. The issue's example said back-right; the geometry says back-left.)
    """
    r = DeadReckoning()
    r.record_move(0.0, 2.0)
    r.record_move(math.pi / 2, 2.0)
    o = r.origin()
    assert o.distance == pytest.approx(2.0 * math.sqrt(2.0))
    assert o.angle == pytest.approx(math.radians(135.0))
    assert o.direction == "back-left"
    r2 = DeadReckoning()
    r2.record_move(0.0, 2.0)
    r2.record_move(-math.pi / 2, 2.0)  # turn right instead
    assert r2.origin().direction == "back-right"


def test_closed_square_returns_to_the_start() -> None:
    r = DeadReckoning()
    for _ in range(4):
        r.record_move(math.pi / 2, 2.0)
    assert r.origin().distance == pytest.approx(0.0, abs=1e-9)
    assert r.origin().describe() == "the start is here"
    assert r.total_distance == pytest.approx(8.0)


def test_came_from_is_back_and_points_at_a_candidate() -> None:
    r = DeadReckoning()
    assert r.came_from is None and r.came_from_candidate([0.0, math.pi]) is None
    r.record_move(math.radians(60.0), 1.5)
    assert r.came_from_word == "back"
    cands = [0.0, math.radians(90.0), math.radians(200.0), math.radians(270.0)]
    assert r.came_from_candidate(cands) == 2
    assert r.came_from_candidate([0.0, math.radians(90.0)]) is None  # none leads back


def test_blocked_move_rotates_came_from() -> None:
    r = DeadReckoning()
    r.record_move(0.0, 2.0)
    r.record_move(math.pi / 2, 0.0)  # turned left, could not advance
    assert r.came_from == pytest.approx(math.pi / 2)  # the way back is now on the left
    assert r.came_from_word == "left"
    assert r.recent[-1].describe() == "turned left, blocked"


def test_last_k_moves_window() -> None:
    r = DeadReckoning(last_k=5)
    for k in range(8):
        r.record_move(0.0, 1.0 + k)
    assert len(r.recent) == 5 and r.recent[0].distance == 4.0
    assert r.recent_summary().count(";") == 4
    with pytest.raises(ValueError, match="distance"):
        r.record_move(0.0, -1.0)


def test_consistency_prefers_the_planned_turn_and_not_the_way_back(tmp_path: Path) -> None:
    g = globaler(tmp_path, None)
    g.reset("Turn left and walk down the hall. Then turn right and stop at the door.")
    left, right, back = math.pi / 2, 3 * math.pi / 2, math.pi
    assert g.expected_direction() == ("left", pytest.approx(left))
    assert g.consistency(left) > g.consistency(0.0) > g.consistency(right)
    g.record_move(left, 2.0)  # the planned left turn is done: next comes "right"
    assert g.expected_direction()[0] == "right"  # type: ignore[index]
    assert g.consistency(right) > g.consistency(0.0) > g.consistency(back)
    assert all(0.0 <= g.consistency(a) <= 1.0 for a in (0.0, left, back, right))


def test_schema_is_named_once_per_episode_not_every_step(tmp_path: Path) -> None:
    g = globaler(tmp_path, None)
    g.reset("Go straight past the pool. Stop when you get to the corner of the bar.")
    text = g.prompt_text()
    # the schema leads the prompt (the episode part); the step text points to it
    assert "corner of the bar" not in text and "schema above" in text
    assert "next planned direction: straight" in text


def test_globaler_prompt_is_constant_size(tmp_path: Path) -> None:
    g = globaler(tmp_path, None, repeat_schema=True)
    g.reset(
        "Go straight past the pool. Walk between the bar and chairs. Stop when you get to "
        "the corner of the bar. That's where you will wait."
    )
    start = g.prompt_text()
    assert start.startswith("Review the direction you came from (none yet")
    assert "the corner of the bar" in start and "aligns with the global state" in start
    lengths = []
    for k in range(200):
        g.record_move(math.radians(30.0 * (k % 5)), 0.25 * (k % 9))
        text = g.prompt_text([0.0, math.pi, math.pi / 2])
        lengths.append(len(text))
        assert text.count("\n") == 1
    assert max(lengths) - min(lengths[10:]) < 60  # digits and blocked/moved wording only
    assert "candidate 1 leads back" in text or "blocked" in text


def test_disabled_globaler_is_silent_and_neutral(tmp_path: Path) -> None:
    llm = ScriptedLLM([GOOD])
    g = globaler(tmp_path, llm, enabled=False)
    assert g.reset(INSTRUCTION) is None and llm.calls == []
    g.record_move(0.0, 1.0)
    assert g.prompt_text() == "" and g.consistency(0.0) == 0.5
    assert g.to_json()["schema"] is None
