"""Episode sessions: one agent per live episode, one step at a time, and a log on disk.

* **Agents.** A live episode holds its own light agent (its memory and navigator state) around
  the server's one set of models (:class:`~himemvln.serve.agents.SharedModels`). At most
  ``max_episodes`` are live at once: a create reserves a slot and turns the reservation into
  the registered session in one step, so concurrent creates never exceed the limit.
* **One step at a time.** Each session has a lock taken without waiting: a second step (or a
  report, or a DELETE) while one runs is refused (:class:`Busy`, HTTP 409) instead of queued,
  because a queued step would be decided on a stale panorama.
* **The log.** Every event — start, step (the reply and the agent's full record, prompts
  included), executed, end — is appended to ``<log_dir>/<episode_id>.jsonl`` and flushed to
  disk before the reply is sent, so a restart loses no history; ``state`` always reads the
  log, for live episodes and for those of an earlier server process alike (the latter are
  ``interrupted``: their memory was in that process's RAM).
* **Retries.** A step that carries its index (``meta.step``) and repeats the last one is
  answered with the same reply, so a client may retry after a timeout without the agent
  deciding twice.
* **Transactions.** A step (and a report) commits everything — the agent's memory, the log
  lines, the reply — or nothing: the agent is checkpointed before it acts and put back when
  anything fails, and the log is cut back to its length before the failed write, so a retry
  of the same step index is decided on the unchanged memory.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from himemvln.core import (
    FORWARD_STEP,
    MAX_DECISION_STEPS,
    Action,
    MoveTo,
    Observation,
    Panorama,
    Pose,
    Stop,
    direction_word,
)
from himemvln.errors import HiMemVLNError
from himemvln.eval.results import append_durably
from himemvln.serve.models import (
    ActionModel,
    CandidateModel,
    DecisionModel,
    DeleteResponse,
    EpisodeSettings,
    EpisodeState,
    EpisodeStatus,
    ExecutedRequest,
    ExecutedResponse,
    GlobalerSummary,
    HistoryEntry,
    LocalerSummary,
    ReasoningModel,
    StepMeta,
    StepResponse,
    StepTimings,
)

if TYPE_CHECKING:
    from himemvln.agent.records import AgentStep, EpisodeLog
    from himemvln.memory.localer import Localization

log = logging.getLogger(__name__)


class ServedAgent(Protocol):
    """What a session needs of an agent (``HiMemVLNAgent`` implements it)."""

    def start(self, episode_id: str, instruction: str, *, seed: int = 0) -> None: ...

    def act(self, observation: Observation) -> Action: ...

    def report_executed(self, turned: float, travelled: float) -> None: ...

    def episode_log(self) -> EpisodeLog: ...


AgentFactory = Callable[[], ServedAgent]


class AgentSource(Protocol):
    """Where sessions get their agents (``SharedModels`` implements it)."""

    def new_agent(self) -> ServedAgent: ...

    def checkpoint(self, agent: ServedAgent) -> ServedAgent: ...


@dataclass(frozen=True)
class FactoryAgents:
    """An :class:`AgentSource` from a plain factory (tests); checkpoints are deep copies."""

    factory: AgentFactory

    def new_agent(self) -> ServedAgent:
        return self.factory()

    def checkpoint(self, agent: ServedAgent) -> ServedAgent:
        return copy.deepcopy(agent)


# -- errors (each maps to one HTTP status) ------------------------------------------------------
class SessionError(HiMemVLNError):
    status = 409
    code = "conflict"


class NotFound(SessionError):
    status, code = 404, "not_found"


class Busy(SessionError):
    status, code = 409, "busy"


class NotActive(SessionError):
    status, code = 409, "not_active"


class StepMismatch(SessionError):
    status, code = 409, "step_mismatch"


class NoPendingMove(SessionError):
    status, code = 409, "no_pending_move"


class TooManyEpisodes(SessionError):
    status, code = 503, "too_many_episodes"


class NotRecorded(SessionError):
    """The step or report could not be written to the log; nothing of it was kept."""

    status, code = 500, "not_recorded"


class AgentFailed(SessionError):
    """The agent raised; the step did not count (502 when its LLM failed, else 500)."""

    status, code = 500, "agent_error"


# -- the log ------------------------------------------------------------------------------------
class EventLog:
    """An episode's append-only JSONL file of events (start, step, executed, end)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def append(self, *records: Mapping[str, Any]) -> None:
        """Write ``records`` in one fsynced write; on failure the file is cut back to its
        length before, so the log holds all of them or none."""
        append_durably(self.path, records, compact=False)

    def read(self) -> list[dict[str, Any]]:
        """Every complete record; a torn last line (a crash mid-write) is skipped."""
        records = []
        with self.path.open(encoding="utf-8") as handle:
            for number, line in enumerate(handle, 1):
                if not line.strip():
                    continue
                try:
                    records.append(json.loads(line))
                except json.JSONDecodeError:
                    log.warning("%s:%d: unreadable log line skipped", self.path, number)
        return records


# -- sessions -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class SessionConfig:
    log_dir: Path
    idle_timeout_s: float = 900.0
    max_episodes: int = 8
    max_decision_steps: int = MAX_DECISION_STEPS
    keep_ended: int = 256  # ended sessions kept in RAM (for retried final steps)
    max_concurrent_steps: int = 2  # steps decoded and decided at once; others queue


@dataclass(eq=False)
class Session:
    episode_id: str
    instruction: str
    settings: EpisodeSettings
    created_at: float
    log: EventLog
    agent: ServedAgent | None
    last_active: float = 0.0
    status: EpisodeStatus = "active"
    steps: int = 0
    pending: MoveTo | None = None
    last_reply: StepResponse | None = None
    last_executed: ExecutedResponse | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)


@dataclass(frozen=True)
class StepInput:
    """A validated panorama and its metadata, plus when the request arrived."""

    panorama: Panorama
    meta: StepMeta
    received_at: float  # time.perf_counter() at the start of the request
    read_s: float  # receiving the body
    decode_s: float  # parsing, decoding and validating it
    cpu_started: float | None = None  # time.thread_time() when this thread began the request
    queue_s: float = 0.0  # waiting for a decision slot (other steps hold them: see decision_slot)


class SessionManager:
    """The live episodes of one server process, their agents and their logs."""

    def __init__(self, agents: AgentSource, config: SessionConfig) -> None:
        self.agents = agents
        self.config = config
        self.config.log_dir.mkdir(parents=True, exist_ok=True)
        self._sessions: OrderedDict[str, Session] = OrderedDict()
        self._reserved = 0
        self._mutex = threading.Lock()
        self._decision_slots = threading.BoundedSemaphore(config.max_concurrent_steps)

    @property
    def active_count(self) -> int:
        with self._mutex:
            return sum(s.status == "active" for s in self._sessions.values())

    # -- lookup -------------------------------------------------------------------------------
    def log_path(self, episode_id: str) -> Path:
        return self.config.log_dir / f"{episode_id}.jsonl"

    def session(self, episode_id: str) -> Session:
        """The session held by this process (live or recently ended)."""
        with self._mutex:
            session = self._sessions.get(episode_id)
        if session is not None:
            return session
        if self.log_path(episode_id).is_file():
            raise NotActive(
                f"episode {episode_id} is not held by this server (it ended, expired, or an "
                "earlier server process ran it): GET it for its history, start a new episode "
                "to go on"
            )
        raise NotFound(f"no episode {episode_id}")

    @contextmanager
    def decision_slot(self) -> Iterator[None]:
        """One of ``max_concurrent_steps`` slots for decoding and deciding a step (waits).

        Queued steps hold only their request body, not a decoded panorama, and the steps being
        worked on do not compete with the queued ones for the cores. A slot is held for the
        decode, the decision and the log write, so a queued step waits for those of others.
        """
        with self._decision_slots:
            yield

    @contextmanager
    def locked(self, session: Session) -> Iterator[Session]:
        """Hold the session's lock, or raise :class:`Busy` at once if another request does."""
        if not session.lock.acquire(blocking=False):
            raise Busy(
                f"episode {session.episode_id}: another request (a step, a report or a "
                "DELETE) is being handled; retry when it has returned"
            )
        try:
            yield session
        finally:
            session.lock.release()

    # -- create ---------------------------------------------------------------------------------
    def create(self, instruction: str, settings: EpisodeSettings) -> Session:
        """Start an episode (blocking: the Globaler may ask its LLM). Raises TooManyEpisodes.

        The slot is reserved first and the reservation becomes the registered session under
        the same lock, so concurrent creates never exceed ``max_episodes``.
        """
        with self._mutex:
            live = sum(s.status == "active" for s in self._sessions.values()) + self._reserved
            if live >= self.config.max_episodes:
                raise TooManyEpisodes(
                    f"{live} episodes are active, the most this server runs at once "
                    f"({self.config.max_episodes}); DELETE finished ones or wait for idle "
                    f"ones to expire ({self.config.idle_timeout_s:g} s)"
                )
            self._reserved += 1
        registered = False
        try:
            agent = self.agents.new_agent()
            episode_id = uuid.uuid4().hex
            agent.start(episode_id, instruction, seed=settings.seed)
            now = time.time()
            session = Session(
                episode_id,
                instruction,
                settings,
                now,
                EventLog(self.log_path(episode_id)),
                agent,
                last_active=now,
            )
            try:
                session.log.append(
                    {
                        "event": "start",
                        "episode_id": episode_id,
                        "instruction": instruction,
                        "settings": settings.model_dump(mode="json"),
                        "time": now,
                        "max_decision_steps": self.config.max_decision_steps,
                    }
                )
            except OSError as exc:
                raise NotRecorded(f"the episode could not be started: its log: {exc}") from exc
            with self._mutex:
                self._reserved -= 1
                self._sessions[episode_id] = session
                registered = True
        finally:
            if not registered:
                with self._mutex:
                    self._reserved -= 1
        log.info("episode %s started (seed %d)", episode_id, settings.seed)
        return session

    # -- step -----------------------------------------------------------------------------------
    def step(self, session: Session, data: StepInput) -> StepResponse:
        """One decision, all or nothing (blocking; the caller holds the session's lock)."""
        replay = _replay(session, data.meta.step)
        if replay is not None:
            return replay
        agent = self._require_active(session)
        if data.meta.step is not None and data.meta.step != session.steps:
            raise StepMismatch(
                f"episode {session.episode_id}: this is step {session.steps}, the request "
                f"says step {data.meta.step}"
            )
        t_checkpoint = time.perf_counter()
        before = self.agents.checkpoint(agent)
        checkpoint_s = time.perf_counter() - t_checkpoint
        try:
            reply, action, end, episode_log, agent_s = self._decide(session, agent, data)
        except BaseException:
            session.agent = before  # the memory as it was: a retry decides on it
            raise
        session.steps = reply.step + 1
        session.pending = action if isinstance(action, MoveTo) else None
        session.last_reply = reply
        session.last_active = time.time()
        if end is not None:
            self._close(session, end)
        log.debug(
            "episode %s step %d: checkpoint %.1f ms, agent %.1f ms",
            session.episode_id,
            reply.step,
            checkpoint_s * 1e3,
            agent_s * 1e3,
        )
        return reply

    def _decide(
        self, session: Session, agent: ServedAgent, data: StepInput
    ) -> tuple[StepResponse, Action, EpisodeStatus | None, EpisodeLog, float]:
        """The step's decision and its log lines, written; changes only ``agent``."""
        lines: list[dict[str, Any]] = []
        if session.pending is not None:
            lines.append(_assume_executed(session, agent))
        pose = data.meta.pose
        observation = Observation(
            panorama=data.panorama,
            instruction=session.instruction,
            pose=Pose(pose.position, pose.heading) if pose else Pose((0.0, 0.0, 0.0), 0.0),
            step=session.steps,
        )
        t0, cpu0 = time.perf_counter(), time.thread_time()
        try:
            action = agent.act(observation)
        except Exception as exc:
            raise _agent_failure(session, exc) from exc
        agent_s, agent_cpu_s = time.perf_counter() - t0, time.thread_time() - cpu0
        queue_s = data.queue_s
        episode_log = agent.episode_log()
        record = episode_log.steps[-1]
        index = session.steps
        end: EpisodeStatus | None = None
        if isinstance(action, Stop):
            end = "stopped"
        elif index + 1 >= self.config.max_decision_steps:
            end = "truncated"
        reply = build_step_response(
            session.episode_id,
            index,
            action,
            record,
            episode_log,
            semantics=data.panorama.semantic is not None,
            end_reason=end,
        )
        total_s = time.perf_counter() - data.received_at
        reply.timings = StepTimings(
            read_ms=_ms(data.read_s),
            decode_ms=_ms(data.decode_s),
            agent_ms=_ms(agent_s),
            server_ms=_ms(total_s - agent_s - queue_s - data.read_s),
            queue_ms=_ms(queue_s),
            total_ms=_ms(total_s),
            server_cpu_ms=_ms(
                time.thread_time() - data.cpu_started - agent_cpu_s
                if data.cpu_started is not None
                else 0.0
            ),
            agent=dict(record.timings),
        )
        lines.append(
            {
                "event": "step",
                "step": index,
                "time": time.time(),
                "pose": pose.model_dump(mode="json") if pose else None,
                "response": reply.model_dump(mode="json"),
                "record": record.to_json(),
            }
        )
        if end is not None:
            lines.append(_end_record(session, end, index + 1, episode_log))
        self._write(session, lines, f"step {index}")
        return reply, action, end, episode_log, agent_s

    def _write(self, session: Session, lines: list[dict[str, Any]], what: str) -> None:
        try:
            session.log.append(*lines)
        except (OSError, TypeError, ValueError) as exc:
            log.error("episode %s: %s not recorded: %s", session.episode_id, what, exc)
            raise NotRecorded(
                f"episode {session.episode_id}: {what} could not be written to the server's "
                f"log ({type(exc).__name__}: {exc}); nothing of it was kept: retry it"
            ) from exc

    def _require_active(self, session: Session) -> ServedAgent:
        if session.status != "active" or session.agent is None:
            raise NotActive(
                f"episode {session.episode_id} has ended ({session.status}); start a new one"
            )
        return session.agent

    # -- executed -------------------------------------------------------------------------------
    def executed(self, session: Session, report: ExecutedRequest) -> ExecutedResponse:
        """What the robot did with the last move, all or nothing (the caller holds the lock)."""
        done = session.last_executed
        if done is not None and report.step is not None and report.step == done.step:
            return done  # a retried report
        agent = self._require_active(session)
        if session.pending is None:
            what = "no step has been taken" if session.steps == 0 else "it was already reported"
            raise NoPendingMove(f"episode {session.episode_id}: no move awaits a report ({what})")
        index = session.steps - 1
        if report.step is not None and report.step != index:
            raise StepMismatch(
                f"episode {session.episode_id}: the move awaiting a report is step {index}, "
                f"the report says step {report.step}"
            )
        before = self.agents.checkpoint(agent)
        now = time.time()
        try:
            agent.report_executed(report.turned, report.travelled)
            self._write(
                session,
                [
                    {
                        "event": "executed",
                        "step": index,
                        "turned": report.turned,
                        "travelled": report.travelled,
                        "assumed": False,
                        "time": now,
                    }
                ],
                f"the report of step {index}",
            )
        except BaseException:
            session.agent = before
            raise
        session.pending = None
        session.last_active = now
        session.last_executed = ExecutedResponse(
            episode_id=session.episode_id,
            step=index,
            turned=report.turned,
            travelled=report.travelled,
        )
        return session.last_executed

    # -- end ------------------------------------------------------------------------------------
    def _end(self, session: Session, reason: EpisodeStatus) -> None:
        """Write the end record and drop the agent (caller holds the lock)."""
        data = session.agent.episode_log() if session.agent is not None else None
        self._write(session, [_end_record(session, reason, session.steps, data)], "the end")
        self._close(session, reason)

    def _close(self, session: Session, reason: EpisodeStatus) -> None:
        session.status = reason
        session.agent = None
        session.pending = None
        with self._mutex:
            self._sessions.move_to_end(session.episode_id)
            ended = [k for k, s in self._sessions.items() if s.status != "active"]
            for key in ended[: max(0, len(ended) - self.config.keep_ended)]:
                del self._sessions[key]
        log.info("episode %s ended: %s after %d steps", session.episode_id, reason, session.steps)

    def delete(self, episode_id: str, *, purge: bool = False) -> DeleteResponse:
        """End an episode (its log stays unless ``purge``)."""
        with self._mutex:
            session = self._sessions.get(episode_id)
        path = self.log_path(episode_id)
        if session is None and not path.is_file():
            raise NotFound(f"no episode {episode_id}")
        status: EpisodeStatus
        if session is not None:
            with self.locked(session):
                if session.status == "active":
                    self._end(session, "deleted")
                status = session.status
        else:
            status = _status_from_log(EventLog(path).read())
        if purge:
            with self._mutex:
                self._sessions.pop(episode_id, None)
            path.unlink(missing_ok=True)
        return DeleteResponse(episode_id=episode_id, status=status, purged=purge)

    def expire_idle(self, now: float | None = None) -> list[str]:
        """End active episodes idle for longer than ``idle_timeout_s``; their ids."""
        now = time.time() if now is None else now
        with self._mutex:
            stale = [
                s
                for s in self._sessions.values()
                if s.status == "active" and now - s.last_active > self.config.idle_timeout_s
            ]
        expired = []
        for session in stale:
            if not session.lock.acquire(blocking=False):
                continue  # a request is running: it is not idle
            try:
                if session.status == "active":
                    self._end(session, "expired")
                    expired.append(session.episode_id)
            finally:
                session.lock.release()
        return expired

    # -- state ----------------------------------------------------------------------------------
    def state(self, episode_id: str, *, records: bool = False) -> EpisodeState:
        """State and history, read from the log (so it also works after a restart)."""
        path = self.log_path(episode_id)
        if not path.is_file():
            raise NotFound(f"no episode {episode_id}")
        events = EventLog(path).read()
        start = next((e for e in events if e.get("event") == "start"), None)
        if start is None:
            raise NotFound(f"episode {episode_id}: its log {path.name} has no start record")
        history: dict[int, HistoryEntry] = {}
        last_active = float(start.get("time", 0.0))
        for event in events:
            last_active = max(last_active, float(event.get("time", 0.0)))
            _apply_event(history, event, records)
        with self._mutex:
            session = self._sessions.get(episode_id)
        end = next((e for e in reversed(events) if e.get("event") == "end"), None)
        status = session.status if session is not None else _status_from_log(events)
        return EpisodeState(
            episode_id=episode_id,
            instruction=start["instruction"],
            settings=EpisodeSettings.model_validate(start.get("settings", {})),
            status=status,
            live=session is not None and session.status == "active",
            steps=len(history),
            created_at=float(start.get("time", 0.0)),
            last_active=last_active,
            awaiting_executed=session is not None and session.pending is not None,
            history=[history[k] for k in sorted(history)],
            summary=end.get("summary") if end else None,
        )


def _assume_executed(session: Session, agent: ServedAgent) -> dict[str, Any]:
    """No report came: the move counts as executed in full, as decided (its log line)."""
    move = session.pending
    assert move is not None
    travelled = move.forward_steps * FORWARD_STEP
    agent.report_executed(move.angle, travelled)
    return {
        "event": "executed",
        "step": session.steps - 1,
        "turned": move.angle,
        "travelled": travelled,
        "assumed": True,
        "time": time.time(),
    }


def _end_record(
    session: Session, reason: EpisodeStatus, steps: int, data: EpisodeLog | None
) -> dict[str, Any]:
    summary = {
        "counters": data.counters.to_json() if data is not None else None,
        "localer": data.localer.to_json() if data is not None and data.localer else None,
        "globaler": data.globaler.to_json() if data is not None and data.globaler else None,
    }
    return {
        "event": "end",
        "reason": reason,
        "time": time.time(),
        "steps": steps,
        "summary": summary,
    }


def _agent_failure(session: Session, exc: Exception) -> AgentFailed:
    if isinstance(exc, HiMemVLNError):  # e.g. the LLM server kept failing
        log.warning("episode %s: the agent failed: %s", session.episode_id, exc)
        failure = AgentFailed(f"the agent failed: {exc}")
        failure.status = 502
        return failure
    log.error("episode %s: the agent crashed", session.episode_id, exc_info=exc)
    return AgentFailed(f"the agent crashed: {type(exc).__name__}: {exc}")


def _apply_event(history: dict[int, HistoryEntry], event: Mapping[str, Any], records: bool) -> None:
    kind = event.get("event")
    if kind == "step":
        history[int(event["step"])] = HistoryEntry(
            step=int(event["step"]),
            pose=event.get("pose"),
            response=StepResponse.model_validate(event["response"]),
            record=event.get("record") if records else None,
        )
    elif kind == "executed" and int(event["step"]) in history:
        entry = history[int(event["step"])]
        entry.executed = ExecutedRequest(
            turned=event["turned"], travelled=event["travelled"], step=event["step"]
        )
        entry.executed_assumed = bool(event.get("assumed", False))


def _status_from_log(events: list[dict[str, Any]]) -> EpisodeStatus:
    end = next((e for e in reversed(events) if e.get("event") == "end"), None)
    return end["reason"] if end is not None else "interrupted"


def _replay(session: Session, step: int | None) -> StepResponse | None:
    last = session.last_reply
    if step is None or last is None or last.step != step:
        return None
    log.info("episode %s: step %d retried; answered from memory", session.episode_id, step)
    return last.model_copy(update={"replayed": True})


def _ms(seconds: float) -> float:
    return round(seconds * 1000.0, 3)


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


# -- replies ------------------------------------------------------------------------------------
def build_step_response(
    episode_id: str,
    index: int,
    action: Action,
    record: AgentStep,
    episode_log: EpisodeLog,
    *,
    semantics: bool,
    end_reason: str | None,
) -> StepResponse:
    """The reply of a step, from the action and the agent's record of the step."""
    decision = record.decision
    rec = decision.record
    localer, globaler = episode_log.localer, episode_log.globaler
    return StepResponse(
        episode_id=episode_id,
        step=index,
        action=_action_model(action),
        candidates=[
            CandidateModel(
                id=c.id,
                angle=c.angle,
                distance=c.distance,
                direction=direction_word(c.angle),
                text=c.text,
                novelty=_finite(c.novelty),
                priority=_finite(c.priority),
                points_back=c.points_back,
            )
            for c in record.candidates
        ],
        reasoning=ReasoningModel.model_validate(decision.reasoning.to_json()),
        decision=DecisionModel(
            choice=decision.choice,
            parse_status=rec.parse_status,
            fallback_reason=rec.fallback_reason,
            error=rec.error,
            llm_calls=rec.llm_calls,
            prompt_tokens=rec.prompt_tokens,
            completion_tokens=rec.completion_tokens,
            llm_latency_s=rec.latency_s,
        ),
        localer=LocalerSummary(
            enabled=localer is not None,
            text=record.localer_text,
            localization=_localization(record.localization),
            revisits=localer.revisits if localer is not None else 0,
        ),
        globaler=GlobalerSummary(
            enabled=globaler is not None,
            text=record.globaler_text,
            navigation_schema=(
                dict(globaler.schema)
                if globaler is not None and globaler.schema is not None
                else None
            ),
            came_from=globaler.came_from if globaler is not None else None,
            origin=globaler.origin.to_json() if globaler is not None else None,
            moves=globaler.moves if globaler is not None else 0,
        ),
        timings=StepTimings(read_ms=0.0, decode_ms=0.0, agent_ms=0.0, server_ms=0.0, total_ms=0.0),
        semantics=semantics,
        done=end_reason is not None,
        end_reason=end_reason,
    )


def _localization(localization: Localization | None) -> dict[str, Any] | None:
    if localization is None:
        return None
    out = localization.to_json()
    out["similarity"] = _finite(out["similarity"])
    if out["similarity"] is None:
        out["similarity"] = -1.0
    return out


def _action_model(action: Action) -> ActionModel:
    if isinstance(action, MoveTo):
        return ActionModel(
            type="move_to",
            angle=action.angle,
            distance=action.distance,
            forward_steps=action.forward_steps,
        )
    return ActionModel(type="stop")
