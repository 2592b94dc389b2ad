"""``HiMemVLNAgent``: one decision step = perception -> memory -> navigator -> an action.

Built from injected parts so every piece can be swapped or switched off (the paper's
ablations): a waypoint predictor, an image encoder, a tagger, the Localer, the Globaler and a
navigator. It imports no environment; the runner or the robot server feeds it observations.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from himemvln.agent.records import (
    AgentStep,
    CandidateRecord,
    EpisodeCounters,
    EpisodeLog,
    GlobalerState,
    LocalerState,
)
from himemvln.core import (
    FORWARD_STEP,
    MAX_DECISION_STEPS,
    NUM_VIEWS,
    Action,
    Episode,
    MoveTo,
    Observation,
    Panorama,
    StepResult,
    Stop,
    Waypoint,
)
from himemvln.memory import CandidateMemory, Globaler, Localer
from himemvln.memory.depth_signature import depth_thumbnail
from himemvln.memory.localer import Localization
from himemvln.navigator.base import (
    CandidateInfo,
    Decision,
    EpisodeContext,
    Navigator,
    StepContext,
    fallback_choice,
)
from himemvln.perception import (
    CandidateDescription,
    ImageEncoder,
    ObjectLister,
    Tagger,
    WaypointPredictor,
    describe_candidates,
)
from himemvln.perception.waypoints.base import FloorQuery, on_floor

StopProtocol = Literal["navigator", "fixed"]


@dataclass(frozen=True)
class AgentConfig:
    """Switches of the agent (the memory's own settings live in Localer/GlobalerConfig).

    ``stop_protocol``: ``navigator`` — the navigator decides STOP, the environment's
    decision-step limit ends runaways (VLN-CE); ``fixed`` — Open-Nav's protocol: exactly
    ``fixed_steps`` moves, a STOP from the navigator is replaced by its fallback candidate.
    """

    stop_protocol: StopProtocol = "navigator"
    fixed_steps: int = 6
    max_decision_steps: int = MAX_DECISION_STEPS
    max_objects_per_candidate: int = 4
    # With no candidate at all (a dead end) the agent turns around instead of stopping.
    dead_end_turn: float = math.pi
    # drop candidates whose landing point the environment's is_navigable rejects (where the
    # runner hands one over: set_navigability). Off: on 25 spread house-train episodes (#21)
    # SR was the same, NE -0.5 m, but SPL -1.8 [-4.9, +0.3] and TL +1.0 m
    navigable_candidates: bool = False


@dataclass
class _EpisodeState:
    episode_id: str = ""
    instruction: str = ""
    seed: int = 0
    step: int = 0
    steps: list[AgentStep] = field(default_factory=list)
    pending_move: MoveTo | None = None
    # The way back (radians CCW from the heading) for the waypoint predictor: None at the
    # start, pi after a move that went anywhere, carried round by a turn on the spot.
    came_from: float | None = None
    counters: EpisodeCounters = field(default_factory=EpisodeCounters)


class HiMemVLNAgent:
    """The HiMemVLN agent. One instance serves many episodes (``reset`` between them)."""

    def __init__(
        self,
        waypoints: WaypointPredictor,
        encoder: ImageEncoder | None,
        tagger: Tagger | None,
        localer: Localer | None,
        globaler: Globaler | None,
        navigator: Navigator,
        config: AgentConfig | None = None,
    ) -> None:
        if localer is not None and localer.config.enabled and encoder is None:
            raise ValueError("the Localer needs an image encoder (or disable the Localer)")
        self.waypoints = waypoints
        self.encoder = encoder
        self.tagger = tagger
        self.localer = localer if localer is not None and localer.config.enabled else None
        self.globaler = globaler if globaler is not None and globaler.config.enabled else None
        self.navigator = navigator
        self.config = config or AgentConfig()
        self._state = _EpisodeState()
        self._navigable: FloorQuery | None = None

    def set_navigability(self, query: FloorQuery | None) -> None:
        """The environment's floor test (``NavigabilityQuery.is_navigable``), used when
        ``config.navigable_candidates``; None: none (a robot)."""
        self._navigable = query

    # -- episode ----------------------------------------------------------------------------------
    def reset(self, episode: Episode, *, seed: int = 0) -> None:
        self.start(episode.episode_id, episode.instruction.text, seed=seed)

    def start(self, episode_id: str, instruction: str, *, seed: int = 0) -> None:
        """Start an episode from its instruction alone (what a robot server has)."""
        self._state = _EpisodeState(episode_id=episode_id, instruction=instruction, seed=seed)
        llm = self.navigator.llm
        if llm is not None:
            llm.usage.reset()  # per-episode LLM counters; the schema call below is counted
        if self.localer is not None:
            self.localer.reset()
        schema: Mapping[str, str] | None = None
        if self.globaler is not None:
            nav_schema = self.globaler.reset(instruction)
            schema = _schema_fields(nav_schema.to_json()) if nav_schema is not None else None
        self.navigator.reset(EpisodeContext(episode_id, instruction, schema))

    # -- one decision step --------------------------------------------------------------------------
    def act(self, observation: Observation) -> Action:
        state = self._state
        timings: dict[str, float] = {}
        pano = observation.panorama
        t0 = time.perf_counter()
        waypoints = self.waypoints.predict(pano, came_from=state.came_from)
        if self.config.navigable_candidates and self._navigable is not None:
            waypoints = on_floor(waypoints, observation.pose, self._navigable)
        timings["waypoints_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        descriptions = describe_candidates(pano, waypoints, self.tagger)
        room, visible = self._surroundings(pano)
        timings["describe_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        view_embeddings = self.encoder.encode(pano.rgb) if self.encoder is not None else None
        timings["encode_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        memories, localization, localer_text = self._localer_step(
            observation, descriptions, view_embeddings
        )
        globaler_text, came_from_idx, consistency = self._globaler_step(descriptions)
        timings["memory_s"] = time.perf_counter() - t0

        candidates = tuple(
            self._candidate_info(d, memories[i] if memories else None, i == came_from_idx)
            for i, d in enumerate(descriptions)
        )
        context = StepContext(
            step=state.step,
            candidates=candidates,
            max_steps=self._step_budget(),
            localer_text=localer_text,
            globaler_text=globaler_text,
            # last moves and the way back are in the Globaler's own lines
            consistency=consistency,
            current_room=room,
            visible_objects=visible,
        )
        t0 = time.perf_counter()
        if self._fixed_budget_spent():
            decision = Decision(choice=None)
        else:
            decision = self.navigator.decide(context)
        timings["navigator_s"] = time.perf_counter() - t0
        action = self._to_action(decision, context)
        self._record(observation, context, decision, action, localization, timings)
        return action

    def observe(self, result: StepResult) -> None:
        """What the environment did with the last move: the memory follows reality."""
        move = self._state.pending_move
        if move is None:
            return
        self.report_executed(move.angle, result.forward_steps_taken * FORWARD_STEP)

    def report_executed(self, turned: float, travelled: float) -> None:
        """The move as executed (a robot may be cut short); call once per decided move."""
        state = self._state
        if state.pending_move is None:
            return
        if self.globaler is not None:
            self.globaler.record_move(turned, travelled)
        if travelled > 0.0:
            state.came_from = math.pi  # the agent turned, then walked: the way back is behind
        elif state.came_from is not None:
            state.came_from = (state.came_from - turned) % (2.0 * math.pi)
        if state.steps:
            state.steps[-1] = state.steps[-1].with_executed(turned, travelled)
        state.pending_move = None

    # -- pieces of a step -------------------------------------------------------------------------
    def _surroundings(self, pano: Panorama) -> tuple[str | None, tuple[tuple[str, float], ...]]:
        """The room (from the front view) and the nearest sighting of each object around."""
        if self.tagger is None:
            return None, ()
        front = self.tagger.tag(pano, 0, Waypoint(0.0, 1.0))
        # Only the front view's room is used: a tagger that lists objects alone skips the
        # other views' rooms (for the simulator's tagger, most of tagging all 12 views).
        lister = self.tagger if isinstance(self.tagger, ObjectLister) else None
        nearest: dict[str, float] = {}
        for view in range(NUM_VIEWS):
            if view == 0:
                objects = front.objects
            elif lister is not None:
                objects = lister.view_objects(pano, view)
            else:
                target = Waypoint(view * 2 * math.pi / NUM_VIEWS, 1.0)
                objects = self.tagger.tag(pano, view, target).objects
            for obj in objects:
                if obj.distance is not None:
                    nearest[obj.category] = min(obj.distance, nearest.get(obj.category, math.inf))
        return front.room, tuple(sorted(nearest.items(), key=lambda kv: (kv[1], kv[0])))

    def _localer_step(
        self,
        observation: Observation,
        descriptions: list[CandidateDescription],
        view_embeddings: np.ndarray | None,
    ) -> tuple[list[CandidateMemory] | None, Localization | None, str | None]:
        if self.localer is None or view_embeddings is None:
            return None, None, None
        depth = None
        if self.localer.config.depth_weight > 0:  # a thumbnail costs milliseconds: only if read
            depth = depth_thumbnail(observation.panorama.depth, observation.panorama.max_depth)
        localization, memories = self.localer.step(
            self._state.step,
            view_embeddings,
            [d.view for d in descriptions],
            position=observation.pose.position,
            depth_thumbnail=depth,
        )
        text = self.localer.prompt_text(memories, [d.id for d in descriptions])
        return memories, localization, text

    def _globaler_step(
        self, descriptions: list[CandidateDescription]
    ) -> tuple[str | None, int | None, dict[int, float] | None]:
        if self.globaler is None:
            return None, None, None
        angles = [d.angle for d in descriptions]
        back = self.globaler.came_from_candidate(angles) if angles else None
        consistency = {d.id: self.globaler.consistency(d.angle) for d in descriptions}
        return self.globaler.prompt_text(angles), back, consistency

    def _candidate_info(
        self, d: CandidateDescription, memory: CandidateMemory | None, points_back: bool
    ) -> CandidateInfo:
        objects = tuple(
            (o.category, float(o.distance)) for o in d.objects if o.distance is not None
        )
        return CandidateInfo(
            id=d.id,
            angle=d.angle,
            distance=d.distance,
            direction=d.direction,
            text=d.text(self.config.max_objects_per_candidate),
            objects=objects,
            room=d.room,
            image=d.image,
            novelty=memory.novelty if memory is not None else None,
            priority=memory.priority if memory is not None else None,
            priority_word=memory.priority_word if memory is not None else None,
            points_back=points_back,
        )

    def _step_budget(self) -> int:
        if self.config.stop_protocol == "fixed":
            return self.config.fixed_steps + 1  # the moves, then the final stop
        return self.config.max_decision_steps

    def _fixed_budget_spent(self) -> bool:
        return self.config.stop_protocol == "fixed" and self._state.step >= self.config.fixed_steps

    def _to_action(self, decision: Decision, context: StepContext) -> Action:
        choice = decision.choice
        if self._fixed_budget_spent():
            return Stop()
        if choice is None and self.config.stop_protocol == "fixed":
            choice = fallback_choice(context)  # Open-Nav's protocol has no early STOP
        if not context.candidates:
            return self._dead_end()  # nothing to choose: look the other way, don't give up
        if choice is None:
            return Stop()
        chosen = context.candidate(choice)
        return MoveTo(chosen.angle, chosen.distance)

    def _dead_end(self) -> MoveTo:
        counters = self._state.counters
        self._state.counters = replace(counters, dead_ends=counters.dead_ends + 1)
        return MoveTo(self.config.dead_end_turn, 0.0)

    def _record(
        self,
        observation: Observation,
        context: StepContext,
        decision: Decision,
        action: Action,
        localization: Localization | None,
        timings: dict[str, float],
    ) -> None:
        state = self._state
        rec = decision.record
        counters = state.counters
        state.counters = replace(
            counters,
            fallbacks=counters.fallbacks + int(rec.parse_status == "fallback"),
            repairs=counters.repairs + int(rec.parse_status == "repaired"),
        )
        candidates = tuple(
            CandidateRecord(
                c.id, round(c.angle, 4), c.distance, c.text, c.novelty, c.priority, c.points_back
            )
            for c in context.candidates
        )
        state.steps.append(
            AgentStep(
                step=state.step,
                pose=observation.pose,
                candidates=candidates,
                localization=localization,
                localer_text=context.localer_text,
                globaler_text=context.globaler_text,
                decision=decision,
                action=action,
                timings={k: round(v, 5) for k, v in timings.items()},
            )
        )
        state.pending_move = action if isinstance(action, MoveTo) else None
        state.step += 1

    def last_step(self) -> AgentStep | None:
        """The record of the latest decision step (None before the first)."""
        return self._state.steps[-1] if self._state.steps else None

    def episode_log(self) -> EpisodeLog:
        state = self._state
        llm = self.navigator.llm
        return EpisodeLog(
            episode_id=state.episode_id,
            instruction=state.instruction,
            steps=tuple(state.steps),
            counters=state.counters,
            llm_usage=replace(llm.usage) if llm is not None else None,
            localer=LocalerState.from_json(self.localer.to_json())
            if self.localer is not None
            else None,
            globaler=GlobalerState.from_json(self.globaler.to_json())
            if self.globaler is not None
            else None,
        )


def _schema_fields(schema_json: Mapping[str, Any]) -> dict[str, str]:
    """The three schema fields as the navigator's prompt names them."""
    keys = {"PrimaryDir": "primary_dir", "FinalTarget": "final_target", "NavPattern": "nav_pattern"}
    out = {}
    for name, key in keys.items():
        value = schema_json.get(key, schema_json.get(name))
        if value is not None:
            out[name] = str(value)
    return out
