"""The navigator contract: what it is told each step, and what it answers.

The navigator imports only ``himemvln.core``, so its inputs are plain data the agent fills
from perception and memory: an :class:`EpisodeContext` once per episode and a
:class:`StepContext` per decision step. The answer is a :class:`Decision` — a candidate id or
STOP, the structured reasoning, and a :class:`StepRecord` in the spirit of smolagents' step
records (prompt messages, raw output, parse status, timing, token usage) so an episode can be
replayed and its prompts read offline.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np

from himemvln.core.priority import PRIORITY_RANKS

if TYPE_CHECKING:
    from himemvln.navigator.llm_client import LLMUsage

ParseStatus = Literal["ok", "repaired", "fallback", "no_llm"]


@dataclass(frozen=True)
class EpisodeContext:
    """What stays constant within an episode (and so leads the prompt, for prefix caching).

    ``schema`` is the Globaler's navigation schema (``PrimaryDir``, ``FinalTarget``,
    ``NavPattern``, ...) or None when the Globaler is off.
    """

    episode_id: str
    instruction: str
    schema: Mapping[str, str] | None = None


@dataclass(frozen=True)
class CandidateInfo:
    """One candidate waypoint as the navigator sees it.

    ``angle`` radians CCW from the current heading in [0, 2pi) and ``direction`` its prompt
    word (core.geometry.direction_word); ``objects`` are (label, metres from the agent) seen
    towards it; ``image`` is the view image (HxWx3 uint8) sent to vision models only.
    ``novelty``/``priority``/``priority_word`` come from the Localer (higher priority = more
    worth exploring); ``points_back`` is True when it leads to where the agent came from.
    """

    id: int
    angle: float
    distance: float
    direction: str
    text: str = ""
    objects: tuple[tuple[str, float], ...] = ()
    room: str | None = None
    image: np.ndarray | None = field(default=None, compare=False, repr=False)
    novelty: float | None = None
    priority: float | None = None
    priority_word: str | None = None
    points_back: bool = False


@dataclass(frozen=True)
class StepContext:
    """Everything one decision step needs; texts are already bounded by the memory windows.

    ``step`` counts decision steps taken so far (0 at the first decision); ``max_steps`` is
    the decision-step limit. ``consistency`` maps candidate id -> the Globaler's schema
    consistency in [0, 1] (None when the Globaler is off). ``visible_objects`` are (label,
    metres) around the current position.
    """

    step: int
    candidates: tuple[CandidateInfo, ...]
    max_steps: int
    localer_text: str | None = None
    globaler_text: str | None = None
    last_moves: tuple[str, ...] = ()
    came_from: str | None = None
    consistency: Mapping[int, float] | None = None
    current_room: str | None = None
    visible_objects: tuple[tuple[str, float], ...] = ()

    @property
    def candidate_ids(self) -> tuple[int, ...]:
        return tuple(c.id for c in self.candidates)

    def candidate(self, cid: int) -> CandidateInfo:
        for c in self.candidates:
            if c.id == cid:
                return c
        raise KeyError(f"no candidate {cid}; candidates are {list(self.candidate_ids)}")


@dataclass(frozen=True)
class Reasoning:
    """The structured reasoning every navigator gives with its decision."""

    subgoals: tuple[str, ...] = ()
    current_subgoal: int = 0
    progress: float = 0.0  # estimated fraction of the instruction done, in [0, 1]
    thought: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            "subgoals": list(self.subgoals),
            "current_subgoal": self.current_subgoal,
            "progress": self.progress,
            "thought": self.thought,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Reasoning:
        return cls(
            subgoals=tuple(str(g) for g in data["subgoals"]),
            current_subgoal=int(data["current_subgoal"]),
            progress=float(data["progress"]),
            thought=str(data["thought"]),
        )


@dataclass(frozen=True)
class StepRecord:
    """One decision step, replayable: the prompt, what came back, how it was read.

    ``messages`` is the chat prompt with images replaced by size placeholders (never image
    bytes); when a repair call was made it includes the bad answer and the repair request.
    ``llm_calls`` counts chat requests that returned (first call plus repair), ``attempts``
    every HTTP try including retried failures.
    """

    messages: tuple[Mapping[str, Any], ...] = ()
    raw_output: str = ""
    repair_output: str | None = None
    parse_status: ParseStatus = "no_llm"
    error: str | None = None
    fallback_reason: str | None = None
    latency_s: float = 0.0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    llm_calls: int = 0
    attempts: int = 0
    decide_s: float = 0.0  # the navigator's own time in decide(), LLM latency excluded

    def to_json(self) -> dict[str, Any]:
        return {
            "messages": [dict(m) for m in self.messages],
            "raw_output": self.raw_output,
            "repair_output": self.repair_output,
            "parse_status": self.parse_status,
            "error": self.error,
            "fallback_reason": self.fallback_reason,
            "latency_s": self.latency_s,
            "prompt_tokens": self.prompt_tokens,
            "completion_tokens": self.completion_tokens,
            "llm_calls": self.llm_calls,
            "attempts": self.attempts,
            "decide_s": self.decide_s,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> StepRecord:
        """Read :meth:`to_json`; a field missing from a line written before it existed
        (``attempts``, ``decide_s``, ...) reads as its default, which is what those runs did."""
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        values["messages"] = tuple(values.get("messages", ()))
        return cls(**values)


@dataclass(frozen=True)
class Decision:
    """A candidate id to move to, or ``choice=None`` for STOP."""

    choice: int | None
    reasoning: Reasoning = field(default_factory=Reasoning)
    record: StepRecord = field(default_factory=StepRecord)

    @property
    def is_stop(self) -> bool:
        return self.choice is None

    def to_json(self) -> dict[str, Any]:
        return {
            "decision": "STOP" if self.choice is None else self.choice,
            "reasoning": self.reasoning.to_json(),
            "record": self.record.to_json(),
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Decision:
        choice = data["decision"]
        return cls(
            choice=None if choice == "STOP" else int(choice),
            reasoning=Reasoning.from_json(data["reasoning"]),
            record=StepRecord.from_json(data["record"]),
        )


@runtime_checkable
class ChatModel(Protocol):
    """The one LLM method other layers need (the Globaler's once-per-episode schema call)."""

    @property
    def model_name(self) -> str: ...

    def complete(self, messages: Sequence[Mapping[str, Any]]) -> str:
        """Plain chat completion: the assistant's text."""
        ...

    def complete_schema(
        self, messages: Sequence[Mapping[str, Any]], json_schema: Mapping[str, Any]
    ) -> str:
        """A completion answered as JSON of ``json_schema`` (the server's negotiated format)."""
        ...

    @property
    def usage(self) -> LLMUsage:
        """This episode's LLM counters (the agent resets them when an episode starts)."""
        ...


@runtime_checkable
class Navigator(Protocol):
    """Chooses a candidate or STOP at each decision step of an episode."""

    name: str

    @property
    def llm(self) -> ChatModel | None:
        """The chat model the navigator talks to (shared with the Globaler), or None."""
        ...

    def reset(self, ctx: EpisodeContext) -> None:
        """Start an episode: forget the previous one."""
        ...

    def decide(self, step: StepContext) -> Decision:
        """The decision for this step; never raises on a bad model answer."""
        ...


def priority_value(c: CandidateInfo) -> float:
    """A candidate's Localer priority as a number (word mapped when no number is given)."""
    if c.priority is not None and math.isfinite(c.priority):
        return float(c.priority)
    if c.priority_word is not None:
        return PRIORITY_RANKS.get(c.priority_word.strip().lower(), -math.inf)
    return -math.inf


def fallback_choice(step: StepContext) -> int | None:
    """The deterministic answer when a model's output is unusable.

    The Localer's highest-priority candidate, ties broken by the smallest id; STOP only when
    there is no candidate at all (without priorities every candidate ties, so the smallest
    id wins).
    """
    if not step.candidates:
        return None
    best = min(step.candidates, key=lambda c: (-priority_value(c), c.id))
    return best.id
