"""One episode: the only place where an agent and an environment meet (habitat-lab style).

Kept small on purpose, like habitat-lab's ``Benchmark.local_evaluate``: reset both, then
act/step until the environment says the episode ended.
"""

from __future__ import annotations

import hashlib
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from himemvln.agent.records import EpisodeLog
from himemvln.core import Action, Episode, MoveTo, Observation, StepResult, Stop, TrajectoryRecord
from himemvln.envs.base import NavEnv, NavigabilityQuery


class EpisodeAgent(Protocol):
    """What the runner needs of an agent (``HiMemVLNAgent`` implements it)."""

    def reset(self, episode: Episode, *, seed: int) -> None: ...

    def act(self, observation: Observation) -> Action: ...

    def observe(self, result: StepResult) -> None:
        """Told what the environment did with the last action (e.g. a move cut short)."""
        ...

    def episode_log(self) -> EpisodeLog:
        """The decision-step records, memory state and counters."""
        ...


@dataclass
class EpisodeOutcome:
    """How an episode ended: a ``record`` (finished, scored) or an ``error`` (not scored).

    ``walked`` is what an errored episode walked before the exception, when the environment
    could still say (``None`` if it failed before or during ``reset``).
    """

    episode_id: str
    record: TrajectoryRecord | None
    log: EpisodeLog | None = None
    wall_s: float = 0.0
    error: dict[str, Any] | None = None
    walked: TrajectoryRecord | None = None


def error_info(exc: BaseException) -> dict[str, Any]:
    """The ``error`` of an errored episode: reason, full traceback and a digest of it.

    The digest hashes the frames (file, function) and the exception type, not the message or
    line numbers, so the same failure in different episodes has the same digest.
    """
    frames = traceback.extract_tb(exc.__traceback__)
    where = "|".join(f"{Path(f.filename).name}:{f.name}" for f in frames)
    digest = hashlib.sha256(f"{type(exc).__name__}|{where}".encode()).hexdigest()[:12]
    return {
        "type": type(exc).__name__,
        "message": str(exc),
        "fatal": bool(getattr(exc, "fatal", False)),
        "traceback_digest": digest,
        "traceback": "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)),
    }


class StepObserver(Protocol):
    """Sees each observation the agent acts on (e.g. to save what it saw); changes nothing."""

    files: list[str]

    def begin(self, episode_id: str) -> None: ...

    def record(self, observation: Observation) -> None: ...


def run_episode(
    env: NavEnv,
    agent: EpisodeAgent,
    episode: Episode,
    *,
    seed: int,
    observer: StepObserver | None = None,
) -> EpisodeOutcome:
    """Run one episode to its end. An exception is caught and returned as the outcome's
    ``error``, never raised: one bad episode must not end a 100-episode run, and the runner
    decides whether the run goes on (its circuit breaker)."""
    start = time.perf_counter()
    reset_done = False
    if observer is not None:
        observer.begin(episode.episode_id)
    try:
        observation = env.reset(episode, seed=seed)
        reset_done = True
        agent.reset(episode, seed=seed)
        if hasattr(agent, "set_navigability"):  # the env's floor test, where it has one
            agent.set_navigability(env.is_navigable if isinstance(env, NavigabilityQuery) else None)
        while True:
            if observer is not None:
                observer.record(observation)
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
            _with_step_images(agent.episode_log(), observer),
            time.perf_counter() - start,
        )
    except Exception as exc:  # noqa: BLE001 - MemoryError included: recorded, not scored
        log: EpisodeLog | None = None
        try:
            log = agent.episode_log()
        except Exception:  # noqa: BLE001 - the log is best effort after a failure
            log = None
        log = _with_step_images(log, observer)
        walked = None
        if reset_done:
            try:
                walked = env.trajectory()
            except Exception:  # noqa: BLE001 - what it walked is best effort too
                walked = None
        return EpisodeOutcome(
            episode.episode_id, None, log, time.perf_counter() - start, error_info(exc), walked
        )


def _with_step_images(log: EpisodeLog | None, observer: StepObserver | None) -> EpisodeLog | None:
    """Each step record names its image (``view_strip``, relative to the run folder)."""
    if observer is None or log is None:
        return log
    return log.with_view_strips(observer.files)
