"""One episode: the only place where an agent and an environment meet (habitat-lab style).

Kept small on purpose, like habitat-lab's ``Benchmark.local_evaluate``: reset both, then
act/step until the environment says the episode ended.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Protocol

from himemvln.core import Action, Episode, MoveTo, Observation, StepResult, Stop, TrajectoryRecord
from himemvln.envs.base import NavEnv


class EpisodeAgent(Protocol):
    """What the runner needs of an agent (``HiMemVLNAgent`` implements it)."""

    def reset(self, episode: Episode, *, seed: int) -> None: ...

    def act(self, observation: Observation) -> Action: ...

    def observe(self, result: StepResult) -> None:
        """Told what the environment did with the last action (e.g. a move cut short)."""
        ...

    def episode_log(self) -> dict[str, Any]:
        """JSON-serialisable decision-step records, memory state and counters."""
        ...


@dataclass
class EpisodeOutcome:
    episode_id: str
    record: TrajectoryRecord | None
    log: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    error: dict[str, str] | None = None


def run_episode(env: NavEnv, agent: EpisodeAgent, episode: Episode, *, seed: int) -> EpisodeOutcome:
    """Run one episode to its end. An exception is caught and recorded, never raised: one bad
    episode must not end a 100-episode run."""
    start = time.perf_counter()
    try:
        observation = env.reset(episode, seed=seed)
        agent.reset(episode, seed=seed)
        while True:
            action = agent.act(observation)
            if not isinstance(action, MoveTo | Stop):
                raise TypeError(f"agent returned {action!r}, expected MoveTo or Stop")
            result = env.step(action)
            agent.observe(result)
            if result.done:
                break
            observation = result.observation
        return EpisodeOutcome(
            episode.episode_id,
            env.trajectory(),
            agent.episode_log(),
            time.perf_counter() - start,
        )
    except Exception as exc:  # noqa: BLE001 - recorded with its traceback, the run goes on
        log: dict[str, Any] = {}
        try:
            log = agent.episode_log()
        except Exception:  # noqa: BLE001 - the log is best effort after a failure
            log = {}
        return EpisodeOutcome(
            episode.episode_id,
            None,
            log,
            time.perf_counter() - start,
            {"type": type(exc).__name__, "message": str(exc), "traceback": traceback.format_exc()},
        )
