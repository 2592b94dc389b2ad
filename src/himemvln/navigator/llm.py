"""LLMNavigator: one chat call per decision step against an OpenAI-compatible server.

An episode never dies of a bad answer: an unusable answer (no decision, a decision that is not
a candidate, a cut-off answer) gets one repair call, then the deterministic fallback (the
Localer's highest-priority candidate). A server that keeps failing within a step also falls
back, but ``max_consecutive_failures`` such steps in a row raise LLMError — a dead server
must not quietly turn an evaluation into a run of the fallback policy — and an
:class:`LLMFatalError` (a refused key) is raised at once.

With ``response_format="auto"`` and ``check_on_start`` the navigator negotiates with the
server when it is built; an evaluation negotiates once in its driver instead and pins the
result in the configuration (``eval.llm_start``), so its workers only check the server.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, fields
from typing import Any, Literal

from himemvln.errors import ConfigError, LLMError, LLMFatalError
from himemvln.navigator.base import (
    ChatModel,
    Decision,
    EpisodeContext,
    ParseStatus,
    Reasoning,
    StepContext,
    StepRecord,
    fallback_choice,
)
from himemvln.navigator.llm_client import (
    Completion,
    LLMClient,
    LLMConfig,
    LLMUsage,
    Negotiation,
)
from himemvln.navigator.parsing import AnswerError, ParsedAnswer, decision_schema, parse_answer
from himemvln.navigator.prompting import Message, PromptBuilder, redact_images

logger = logging.getLogger(__name__)


@dataclass
class NavigatorStats:
    """Counters over the navigator's life (per-episode ones: ``usage``)."""

    decisions: int = 0
    ok: int = 0
    pattern_parses: int = 0  # decisions read from prose rather than JSON
    repairs: int = 0  # repair calls made
    repaired: int = 0  # decisions that came from a repair call
    fallbacks: int = 0
    llm_errors: int = 0

    def to_json(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class _Calls:
    """What the LLM calls of one step cost."""

    latency_s: float = 0.0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    llm_calls: int = 0
    attempts: int = 0

    def add(self, c: Completion) -> None:
        self.latency_s += c.elapsed_s
        self.prompt_tokens += c.prompt_tokens
        self.completion_tokens += c.completion_tokens
        self.llm_calls += 1
        self.attempts += c.attempts

    def add_failed(self, usage: LLMUsage, before: tuple[int, float]) -> None:
        """A call that raised: its attempts and their time, read off the client's counters."""
        self.attempts += usage.attempts - before[0]
        self.latency_s += usage.latency_s - before[1]


class LLMNavigator:
    """The MLLM navigator of the paper, over any OpenAI-compatible chat endpoint."""

    name = "llm"

    def __init__(
        self,
        config: LLMConfig,
        *,
        client: LLMClient | None = None,
        repair: bool = True,
        max_consecutive_failures: int = 3,
    ) -> None:
        self.config = config
        self.client = client or LLMClient(config)
        self.prompts = PromptBuilder(config.vision, config.image_size, config.jpeg_quality)
        self.repair = repair
        self.max_consecutive_failures = max_consecutive_failures
        self.stats = NavigatorStats()
        self._ctx: EpisodeContext | None = None
        self._consecutive_failures = 0
        self.negotiation: Negotiation | None = None
        if config.check_on_start and config.response_format == "auto":
            self.negotiation = self.client.negotiate()
        elif config.check_on_start:
            self.client.check_server()

    @classmethod
    def from_options(cls, **options: Any) -> LLMNavigator:
        """Build from flat options: LLMConfig fields plus ``repair``/``max_consecutive_failures``."""
        nav_keys = {"repair", "max_consecutive_failures"}
        allowed = set(LLMConfig.field_names()) | nav_keys
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise ConfigError(
                f"navigator 'llm': unknown option(s) {', '.join(unknown)}; "
                f"allowed: {', '.join(sorted(allowed))}"
            )
        nav = {k: v for k, v in options.items() if k in nav_keys}
        cfg = LLMConfig(**{k: v for k, v in options.items() if k not in nav_keys})
        return cls(cfg, **nav)

    @property
    def llm(self) -> ChatModel:
        return self.client

    @property
    def usage(self) -> LLMUsage:
        """This episode's LLM counters (the client's, shared with the Globaler)."""
        return self.client.usage

    def reset(self, ctx: EpisodeContext) -> None:
        self._ctx = ctx
        self._consecutive_failures = 0

    def build_messages(self, step: StepContext) -> list[Message]:
        """The chat prompt of a step (the episode part first, for the prefix cache)."""
        if self._ctx is None:
            raise RuntimeError("LLMNavigator.decide/build_messages called before reset(ctx)")
        return self.prompts.messages(self._ctx, step)

    def decide(self, step: StepContext) -> Decision:
        t0 = time.perf_counter()
        messages = self.build_messages(step)
        self.stats.decisions += 1
        if not step.candidates:
            return self._fallback(step, messages, "", None, "no candidates", _Calls(), t0)
        calls = _Calls()
        schema = decision_schema(step.candidate_ids)
        before = (self.usage.attempts, self.usage.latency_s)
        try:
            first = self.client.chat(messages, json_schema=schema)
        except LLMFatalError:
            raise
        except LLMError as exc:
            calls.add_failed(self.usage, before)
            return self._llm_failed(step, messages, exc, calls, t0)
        calls.add(first)
        self._consecutive_failures = 0
        try:
            parsed = parse_answer(
                first.text, step.candidate_ids, truncated=first.finish_reason == "length"
            )
            return self._accepted(parsed, "ok", messages, first.text, None, None, calls, t0)
        except AnswerError as exc:
            problem = str(exc)
        if not self.repair:
            return self._fallback(step, messages, first.text, None, problem, calls, t0)
        repair_msgs = self.prompts.repair_messages(
            messages, first.text, problem, step.candidate_ids
        )
        self.stats.repairs += 1
        self.usage.repair_attempts += 1
        before = (self.usage.attempts, self.usage.latency_s)
        try:
            second = self.client.chat(repair_msgs, json_schema=schema)
        except LLMFatalError:
            raise
        except LLMError as exc:
            calls.add_failed(self.usage, before)
            return self._fallback(
                step,
                repair_msgs,
                first.text,
                None,
                f"{problem}; repair call failed: {exc}",
                calls,
                t0,
            )
        calls.add(second)
        try:
            parsed = parse_answer(
                second.text, step.candidate_ids, truncated=second.finish_reason == "length"
            )
        except AnswerError as exc:
            return self._fallback(
                step,
                repair_msgs,
                first.text,
                second.text,
                f"{problem}; after repair: {exc}",
                calls,
                t0,
            )
        return self._accepted(
            parsed, "repaired", repair_msgs, first.text, second.text, problem, calls, t0
        )

    # ------------------------------------------------------------------ outcomes

    def _record(
        self,
        messages: list[Message],
        raw: str,
        repair: str | None,
        status: ParseStatus,
        error: str | None,
        fallback_reason: str | None,
        calls: _Calls,
        t0: float,
    ) -> StepRecord:
        own = max(0.0, time.perf_counter() - t0 - calls.latency_s)
        return StepRecord(
            messages=redact_images(messages),
            raw_output=raw,
            repair_output=repair,
            parse_status=status,
            error=error,
            fallback_reason=fallback_reason,
            latency_s=calls.latency_s,
            prompt_tokens=calls.prompt_tokens,
            completion_tokens=calls.completion_tokens,
            llm_calls=calls.llm_calls,
            attempts=calls.attempts,
            decide_s=own,
        )

    def _accepted(
        self,
        parsed: ParsedAnswer,
        status: Literal["ok", "repaired"],
        messages: list[Message],
        raw: str,
        repair: str | None,
        problem: str | None,
        calls: _Calls,
        t0: float,
    ) -> Decision:
        if status == "ok":
            self.stats.ok += 1
        else:
            self.stats.repaired += 1
            self.usage.repair_successes += 1
        if parsed.method == "pattern":
            self.stats.pattern_parses += 1
        record = self._record(messages, raw, repair, status, problem, None, calls, t0)
        return Decision(parsed.choice, parsed.reasoning, record)

    def _fallback(
        self,
        step: StepContext,
        messages: list[Message],
        raw: str,
        repair: str | None,
        reason: str,
        calls: _Calls,
        t0: float,
    ) -> Decision:
        self.stats.fallbacks += 1
        self.usage.fallbacks += 1
        choice = fallback_choice(step)
        logger.info(
            "navigator fallback at step %d: %s -> %s",
            step.step,
            reason,
            "STOP" if choice is None else choice,
        )
        thought = f"fallback ({reason}): " + (
            "STOP" if choice is None else f"highest-priority candidate {choice}"
        )
        record = self._record(messages, raw, repair, "fallback", reason, reason, calls, t0)
        return Decision(choice, Reasoning(thought=thought), record)

    def _llm_failed(
        self, step: StepContext, messages: list[Message], exc: LLMError, calls: _Calls, t0: float
    ) -> Decision:
        self.stats.llm_errors += 1
        self._consecutive_failures += 1
        if self._consecutive_failures >= self.max_consecutive_failures:
            raise LLMError(
                f"{exc} — {self._consecutive_failures} decision steps in a row "
                "failed; giving up on this server"
            ) from None
        return self._fallback(step, messages, "", None, f"llm error: {exc}", calls, t0)
