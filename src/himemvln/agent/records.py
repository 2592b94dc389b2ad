"""The agent's records: one :class:`AgentStep` per decision step and the :class:`EpisodeLog`.

They are the ``log`` of an ``episodes.jsonl`` line and the ``record`` of a robot server's step
event; the runner, the summary, the plots and the server read their fields instead of digging
in dicts. ``to_json`` writes the line format as it was before these classes existed (version
1), so old runs read with ``from_json`` and new lines read with old readers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from himemvln.core import Action, MoveTo, Pose, Stop
from himemvln.errors import TrajectoryError
from himemvln.memory.globaler import GlobalerStats
from himemvln.memory.localer import Localization
from himemvln.navigator.base import Decision
from himemvln.navigator.llm_client import LLMUsage

LOG_FORMAT_VERSION = 1


@dataclass(frozen=True)
class CandidateRecord:
    """A candidate as the navigator saw it (``angle`` rounded to 4 decimals in the record)."""

    id: int
    angle: float
    distance: float
    text: str
    novelty: float | None
    priority: float | None
    points_back: bool

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "angle": self.angle,
            "distance": self.distance,
            "text": self.text,
            "novelty": self.novelty,
            "priority": self.priority,
            "points_back": self.points_back,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> CandidateRecord:
        return cls(
            id=int(data["id"]),
            angle=float(data["angle"]),
            distance=float(data["distance"]),
            text=str(data["text"]),
            novelty=_optional_float(data["novelty"]),
            priority=_optional_float(data["priority"]),
            points_back=bool(data["points_back"]),
        )


@dataclass(frozen=True)
class ExecutedMove:
    """What the environment or robot did with the step's move: radians turned, metres walked."""

    turned: float
    travelled: float

    def to_json(self) -> dict[str, Any]:
        return {"turned": self.turned, "travelled": self.travelled}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> ExecutedMove:
        return cls(turned=float(data["turned"]), travelled=float(data["travelled"]))


@dataclass(frozen=True)
class AgentStep:
    """One decision step: where the agent stood, what it saw, what it was told and decided.

    ``localization`` is None with the Localer off, ``localer_text``/``globaler_text`` None
    with that memory off; ``timings`` are seconds per stage (``waypoints_s``, ``describe_s``,
    ``encode_s``, ``memory_s``, ``navigator_s``); ``executed`` is None until the move is
    reported, and stays None for a STOP; ``view_strip`` names the saved image of what the
    agent saw (relative to the run folder; None when none was saved).
    """

    step: int
    pose: Pose
    candidates: tuple[CandidateRecord, ...]
    localization: Localization | None
    localer_text: str | None
    globaler_text: str | None
    decision: Decision
    action: Action
    timings: Mapping[str, float]
    executed: ExecutedMove | None = None
    view_strip: str | None = None

    def with_executed(self, turned: float, travelled: float) -> AgentStep:
        return replace(self, executed=ExecutedMove(turned, travelled))

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "step": self.step,
            "pose": {"position": list(self.pose.position), "heading": self.pose.heading},
            "candidates": [c.to_json() for c in self.candidates],
            "localization": self.localization.to_json() if self.localization else None,
            "localer_text": self.localer_text,
            "globaler_text": self.globaler_text,
            "decision": self.decision.to_json(),
            "action": action_to_json(self.action),
            "timings": dict(self.timings),
        }
        if self.executed is not None:  # version 1 has no key before the report
            out["executed"] = self.executed.to_json()
        if self.view_strip is not None:
            out["view_strip"] = self.view_strip
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> AgentStep:
        pose = data["pose"]
        x, y, z = (float(v) for v in pose["position"])
        localization = data["localization"]
        executed = data.get("executed")
        return cls(
            step=int(data["step"]),
            pose=Pose((x, y, z), float(pose["heading"])),
            candidates=tuple(CandidateRecord.from_json(c) for c in data["candidates"]),
            localization=Localization(**localization) if localization else None,
            localer_text=data["localer_text"],
            globaler_text=data["globaler_text"],
            decision=Decision.from_json(data["decision"]),
            action=action_from_json(data["action"]),
            timings={str(k): float(v) for k, v in data["timings"].items()},
            executed=ExecutedMove.from_json(executed) if executed is not None else None,
            view_strip=data.get("view_strip"),
        )


@dataclass(frozen=True)
class EpisodeCounters:
    """Per-episode counts: decisions the navigator's fallback took, repaired answers, and
    dead ends (no candidate: the agent turned round)."""

    fallbacks: int = 0
    repairs: int = 0
    dead_ends: int = 0

    def to_json(self) -> dict[str, int]:
        return {"fallbacks": self.fallbacks, "repairs": self.repairs, "dead_ends": self.dead_ends}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> EpisodeCounters:
        return cls(
            fallbacks=int(data["fallbacks"]),
            repairs=int(data["repairs"]),
            dead_ends=int(data["dead_ends"]),
        )


@dataclass(frozen=True)
class LocalerState:
    """The Short-Term Localer at the end of the episode: revisits, the visual graph (as
    ``VisualGraphMemory.to_json``: ``nodes`` with ``position``/``visit_count``, ``edges``)
    and the per-step localisations."""

    enabled: bool
    revisits: int
    graph: Mapping[str, Any]
    steps: tuple[Localization, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "enabled": self.enabled,
            "revisits": self.revisits,
            "graph": dict(self.graph),
            "steps": [s.to_json() for s in self.steps],
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> LocalerState:
        return cls(
            enabled=bool(data["enabled"]),
            revisits=int(data["revisits"]),
            graph=data["graph"],
            steps=tuple(Localization(**s) for s in data["steps"]),
        )

    def graph_nodes(self) -> list[Mapping[str, Any]]:
        return list(self.graph.get("nodes", []))


@dataclass(frozen=True)
class Origin:
    """Where the start is, seen from the agent: direction word, metres, radians CCW."""

    direction: str
    distance: float
    angle: float

    def to_json(self) -> dict[str, Any]:
        return {"direction": self.direction, "distance": self.distance, "angle": self.angle}


@dataclass(frozen=True)
class GlobalerState:
    """The Long-Term Globaler at the end of the episode: the schema (as
    ``NavigationSchema.to_json``, None when none was extracted), CameFrom, the origin, the
    last k moves as (angle, metres), the number of moves and the schema-extraction counts."""

    enabled: bool
    schema: Mapping[str, Any] | None
    came_from: str | None
    origin: Origin
    recent_moves: tuple[tuple[float, float], ...]
    moves: int
    stats: GlobalerStats = field(default_factory=GlobalerStats)

    def to_json(self) -> dict[str, Any]:
        return {
            "enabled": self.enabled,
            "schema": dict(self.schema) if self.schema is not None else None,
            "came_from": self.came_from,
            "origin": self.origin.to_json(),
            "recent_moves": [[a, d] for a, d in self.recent_moves],
            "moves": self.moves,
            "stats": self.stats.to_json(),
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> GlobalerState:
        origin = data["origin"]
        return cls(
            enabled=bool(data["enabled"]),
            schema=data["schema"],
            came_from=data["came_from"],
            origin=Origin(
                str(origin["direction"]), float(origin["distance"]), float(origin["angle"])
            ),
            recent_moves=tuple((float(a), float(d)) for a, d in data["recent_moves"]),
            moves=int(data["moves"]),
            stats=GlobalerStats(**data["stats"]),
        )


@dataclass(frozen=True)
class EpisodeLog:
    """An episode as the agent saw it: its steps, counters, LLM usage (None without an LLM)
    and the memories' final state (None when switched off)."""

    episode_id: str
    instruction: str
    steps: tuple[AgentStep, ...]
    counters: EpisodeCounters
    llm_usage: LLMUsage | None
    localer: LocalerState | None
    globaler: GlobalerState | None

    def with_view_strips(self, names: Sequence[str]) -> EpisodeLog:
        """The steps in order name their saved images (``names[k]`` for step k)."""
        steps = tuple(
            replace(s, view_strip=names[i]) if i < len(names) else s
            for i, s in enumerate(self.steps)
        )
        return replace(self, steps=steps)

    def to_json(self) -> dict[str, Any]:
        return {
            "episode_id": self.episode_id,
            "instruction": self.instruction,
            "steps": [s.to_json() for s in self.steps],
            "counters": self.counters.to_json(),
            "llm_usage": self.llm_usage.to_json() if self.llm_usage is not None else None,
            "localer": self.localer.to_json() if self.localer is not None else None,
            "globaler": self.globaler.to_json() if self.globaler is not None else None,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any], *, where: str = "the episode log") -> EpisodeLog:
        """Read :meth:`to_json` (version 1); a missing or malformed field is a
        ``TrajectoryError`` naming ``where`` and the field."""
        try:
            usage = data["llm_usage"] if "llm_usage" in data else _release_0_1_usage(data)
            localer = data["localer"]
            globaler = data["globaler"]
            return cls(
                episode_id=str(data["episode_id"]),
                instruction=str(data["instruction"]),
                steps=tuple(AgentStep.from_json(s) for s in data["steps"]),
                counters=EpisodeCounters.from_json(data["counters"]),
                llm_usage=LLMUsage(**usage) if usage is not None else None,
                localer=LocalerState.from_json(localer) if localer is not None else None,
                globaler=GlobalerState.from_json(globaler) if globaler is not None else None,
            )
        except (KeyError, TypeError, ValueError) as exc:
            what = f"field {exc}" if isinstance(exc, KeyError) else f"{type(exc).__name__}: {exc}"
            raise TrajectoryError(
                f"{where}: not an agent episode log of format version {LOG_FORMAT_VERSION} "
                f"({what} missing or malformed); it was written by another program or edited"
            ) from exc


def _release_0_1_usage(data: Mapping[str, Any]) -> dict[str, Any] | None:
    """The LLM usage of a log written by release 0.1.0 (commit 320ad8f), which kept its LLM
    counts in ``counters`` and had no ``llm_usage``: None when it made no LLM call. That release
    counted answered calls only, so attempts, failed attempts and repair attempts read as 0."""
    counters = data["counters"]
    calls = int(counters.get("llm_calls", 0))
    if calls == 0:
        return None
    return {
        "calls": calls,
        "fallbacks": int(counters.get("fallbacks", 0)),
        "prompt_tokens": int(counters.get("prompt_tokens", 0)),
        "completion_tokens": int(counters.get("completion_tokens", 0)),
        "latency_s": float(counters.get("llm_latency_s", 0.0)),
    }


def line_log(line: Mapping[str, Any]) -> EpisodeLog | None:
    """The agent's log of an ``episodes.jsonl`` line; None for an episode that failed before
    it had one (``"log": {}``)."""
    data = line.get("log")
    if not data:
        return None
    return EpisodeLog.from_json(data, where=f"episode {line.get('episode_id')}: its log")


def action_to_json(action: Action) -> dict[str, Any]:
    if isinstance(action, MoveTo):
        return {"type": "move_to", "angle": action.angle, "distance": action.distance}
    return {"type": "stop"}


def action_from_json(data: Mapping[str, Any]) -> Action:
    if data["type"] == "move_to":
        return MoveTo(float(data["angle"]), float(data["distance"]))
    if data["type"] == "stop":
        return Stop()
    raise ValueError(f"action type {data['type']!r} is neither 'move_to' nor 'stop'")


def _optional_float(value: Any) -> float | None:
    return None if value is None else float(value)
