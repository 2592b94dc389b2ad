"""HiMemVLNAgent with real parts in the house simulator: switches, protocols, the LLM path."""

from __future__ import annotations

import ast
import json
import math
import os
from pathlib import Path
from typing import Any

import pytest

import himemvln.agent
from himemvln.agent.records import EpisodeLog
from himemvln.core import MoveTo, Stop
from himemvln.eval.config import EvalConfig, load_config
from himemvln.eval.episode_loop import run_episode
from himemvln.eval.factory import build_agent, build_env, resolve_dataset
from scripted_server import Reply, ScriptedServer, json_answer

SMALL = ["env.rgb_size=64", "env.depth_size=64", "env.max_decision_steps=6"]


def _config(split: dict[str, Path], *extra: str) -> EvalConfig:
    return load_config(
        None,
        [
            f"run.episodes={split['episodes']}",
            f"run.gt={split['gt']}",
            f"env.scenes_dir={split['houses']}",
            *SMALL,
            *extra,
        ],
    )


def _run(config: EvalConfig, index: int = 0) -> tuple[Any, EpisodeLog]:
    dataset = resolve_dataset(config.run, config.env.scenes_dir)
    env = build_env(config, dataset)
    agent = build_agent(config)
    outcome = run_episode(env, agent, dataset.episodes[index], seed=0)
    env.close()
    assert outcome.error is None, outcome.error
    assert outcome.log is not None
    return outcome, outcome.log


def test_the_agent_imports_no_environment() -> None:
    root = Path(himemvln.agent.__file__).parent
    for path in root.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert not name.startswith(("himemvln.envs", "himemvln.eval")), (path, name)


def test_full_agent_records_both_memories_each_step(mini_split: dict[str, Path]) -> None:
    outcome, log = _run(_config(mini_split))
    steps = log.steps
    assert 1 <= len(steps) <= 6
    for step in steps:
        assert step.localer_text
        assert step.globaler_text is not None
        assert step.globaler_text.startswith("Review the direction you came from")
        assert step.localization is not None and step.localization.node >= 0
        assert step.candidates, "the depth predictor found candidates"
    assert log.localer is not None and log.localer.graph["num_nodes"] >= 1
    assert log.globaler is not None and log.globaler.schema is not None
    assert log.globaler.schema["FinalTarget"]
    record = outcome.record
    assert record.steps == len(steps)
    assert len(record.decision_indices) == len(steps) + 1


@pytest.mark.parametrize(
    ("switch", "key"),
    [("localer.enabled=false", "localer_text"), ("globaler.enabled=false", "globaler_text")],
)
def test_ablations_remove_their_memory(mini_split: dict[str, Path], switch: str, key: str) -> None:
    _, log = _run(_config(mini_split, switch))
    assert all(getattr(step, key) is None for step in log.steps)
    other = "globaler_text" if key == "localer_text" else "localer_text"
    assert all(getattr(step, other) for step in log.steps)


def test_fixed_protocol_moves_exactly_n_times_and_ignores_early_stop(
    mini_split: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    config = _config(
        mini_split,
        "agent.stop_protocol=fixed",
        "agent.fixed_steps=3",
        "navigator.kind=llm",
        "env.max_decision_steps=10",
    )
    # a navigator that wants to STOP at once: the fixed protocol has no early stop
    with ScriptedServer(default=Reply(json_answer("STOP"))) as server:
        config = config.model_copy(
            update={"navigator": config.navigator.model_copy(update={"url": server.url})}
        )
        _, log = _run(config)
    actions = [type(s.action).__name__ for s in log.steps]
    assert actions == ["MoveTo", "MoveTo", "MoveTo", "Stop"]


def test_llm_navigator_gets_both_memories_in_a_cache_friendly_prompt(
    mini_split: dict[str, Path],
) -> None:
    # the format pinned, as a run's workers get it after negotiation: no probe is sent
    config = _config(
        mini_split,
        "navigator.kind=llm",
        "env.max_decision_steps=4",
        "navigator.response_format=json_schema",
    )
    with ScriptedServer(default=Reply(json_answer(0))) as server:
        config = config.model_copy(
            update={"navigator": config.navigator.model_copy(update={"url": server.url})}
        )
        _, log = _run(config)
        prompts = [r.body["messages"] for r in server.chat_requests()]
    assert len(prompts) == len(log.steps) >= 2
    assert log.llm_usage is not None
    assert log.llm_usage.calls == log.llm_usage.attempts == len(prompts)
    assert log.counters.fallbacks == log.llm_usage.fallbacks == 0
    last_user = prompts[1][-1]["content"]
    text = last_user if isinstance(last_user, str) else json.dumps(last_user)
    assert "Review the direction you came from" in text  # the Globaler
    assert str(log.steps[1].localer_text).splitlines()[0] in text  # the Localer
    # the episode part (system + instruction + schema) leads, identical at every step
    users = [p[-1]["content"] for p in prompts]
    prefix = os.path.commonprefix(users)
    assert all(p[0] == prompts[0][0] for p in prompts)
    assert log.instruction in prefix
    assert log.globaler is not None and log.globaler.schema is not None
    assert log.globaler.schema["FinalTarget"] in prefix
    system = len(prompts[0][0]["content"])
    assert (system + len(prefix)) >= 0.3 * (system + max(len(u) for u in users))


def test_a_dead_end_turns_instead_of_stopping(mini_split: dict[str, Path]) -> None:
    config = _config(mini_split)
    agent = build_agent(config)
    dataset = resolve_dataset(config.run, config.env.scenes_dir)
    env = build_env(config, dataset)
    obs = env.reset(dataset.episodes[0])
    agent.reset(dataset.episodes[0], seed=0)

    class NoWaypoints:
        max_candidates = 5

        def predict(self, panorama: Any, came_from: float | None = None) -> list[Any]:
            return []

    agent.waypoints = NoWaypoints()  # type: ignore[assignment]
    action = agent.act(obs)
    assert isinstance(action, MoveTo) and action.distance == 0.0
    assert not isinstance(action, Stop)
    assert agent.episode_log().counters.dead_ends == 1
    env.close()


class _Recording:
    """The real depth predictor, recording the way back the agent hands it each step."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.max_candidates, self.came_from = inner, inner.max_candidates, []

    def predict(self, panorama: Any, came_from: float | None = None) -> list[Any]:
        self.came_from.append(came_from)
        return self.inner.predict(panorama, came_from=came_from)


def test_the_predictor_is_told_the_way_back_after_each_move(mini_split: dict[str, Path]) -> None:
    config = _config(mini_split, "env.max_decision_steps=5")
    dataset = resolve_dataset(config.run, config.env.scenes_dir)
    env = build_env(config, dataset)
    agent = build_agent(config)
    recording = _Recording(agent.waypoints)
    agent.waypoints = recording  # type: ignore[assignment]
    outcome = run_episode(env, agent, dataset.episodes[0], seed=0)
    env.close()
    assert outcome.log is not None
    steps = outcome.log.steps
    assert recording.came_from[0] is None  # the start heading says nothing of the route
    assert len(recording.came_from) == len(steps) >= 2
    moved = 0
    for before, after in zip(steps, recording.came_from[1:], strict=False):
        assert before.executed is not None
        if before.executed.travelled > 0:
            assert after == pytest.approx(math.pi)
            moved += 1
    assert moved >= 1


def test_a_turn_on_the_spot_carries_the_way_back_round(mini_split: dict[str, Path]) -> None:
    agent = build_agent(_config(mini_split))
    agent.start("e", "walk ahead")
    state = agent._state
    state.pending_move = MoveTo(math.pi / 2, 0.0)
    agent.report_executed(math.pi / 2, 0.0)  # a turn at the start: still no way back
    assert state.came_from is None
    state.pending_move = MoveTo(0.3, 1.0)
    agent.report_executed(0.3, 0.75)
    assert state.came_from == pytest.approx(math.pi)
    state.pending_move = MoveTo(math.pi / 2, 0.0)
    agent.report_executed(math.pi / 2, 0.0)  # turned left on the spot: the way back is right
    assert state.came_from == pytest.approx(math.pi / 2)
    agent.start("f", "walk ahead")
    assert agent._state.came_from is None
