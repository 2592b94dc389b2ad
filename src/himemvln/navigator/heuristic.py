"""HeuristicNavigator: the embedded default navigator, no LLM.

The paper's "without MLLM" ablation made a real baseline. It reads the instruction once
(:func:`himemvln.language.parse_instruction`) into ordered sub-instructions and the FinalTarget
it stops at (the Globaler's rule schema reads the same), then at every step:

1. advances over the sub-instructions already done — a turn once a move in its direction was
   made, a landmark once it is close (a room once the agent is in it), anything after a small
   step budget;
2. stops when it is on the last sub-instruction and the final target is among the objects
   within ``stop_distance`` (or is the room it is in, for "stop in the bathroom");
3. otherwise scores every candidate by landmark match (MiniLM similarity, so couch ~ sofa, and
   the object and room tables, so cooker = stove; a room landmark by the room the candidate
   leads into where perception names it),
   the current direction cue, the next landmark, a penalty for looking visited (Localer), the
   Globaler's schema consistency and a penalty for leading back, and takes the best (ties to
   the smaller id). Everything is deterministic.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from himemvln.core import angle_difference
from himemvln.errors import ConfigError
from himemvln.language import ParsedInstruction, SubInstruction, landmarks_of, parse_instruction
from himemvln.language.lexicon import ADJECTIVES
from himemvln.language.objects import object_kind
from himemvln.language.rooms import room_kind
from himemvln.navigator.base import (
    CandidateInfo,
    ChatModel,
    Decision,
    EpisodeContext,
    Reasoning,
    StepContext,
    StepRecord,
    priority_value,
)
from himemvln.navigator.text_similarity import TextSimilarity, make_similarity

# Relations under which being in the room named by the landmark means having reached it.
ROOM_RELATIONS = frozenset({"in", "into", "inside"})
LEAVE_VERBS = frozenset({"leave", "exit"})
MAX_MOVE = 3.0  # m: the longest candidate move (the CWP grid's last distance)


@dataclass(frozen=True)
class HeuristicConfig:
    """Thresholds and weights. Similarities are MiniLM cosines: synonyms (couch/sofa) score
    ~0.86, related objects (bed/couch) ~0.5, unrelated ones ~0.3. w_distance, the two stop
    rules and the memory weights (w_priority, w_novelty, w_revisit; w_consistency and w_back
    kept: setting both to 0 lost SR -4 on house-train) have house-train measurements; the
    others were not re-checked on house-train."""

    match_low: float = 0.5  # a landmark starts to count at this similarity ...
    match_high: float = 0.8  # ... and counts fully here
    reach_similarity: float = 0.75  # "this object is the landmark" for advancing/stopping
    stop_distance: float = 1.75  # m; VLN-CE success needs < 3 m, so stop well inside it
    advance_distance: float = 2.0  # m; a landmark this close counts as reached/passed
    sub_step_budget: int = 3  # decision steps on one sub-instruction before moving on
    turn_tolerance_deg: float = 60.0  # a move within this of the cue executed the turn
    cue_width_deg: float = 45.0  # direction score falls to 1/e at this angle off the cue
    w_landmark: float = 1.0
    w_turn: float = 1.0
    w_side: float = 0.4  # a side a landmark is on ("the door on your left"), not a turn
    w_forward: float = 0.15  # with no cue, keep going roughly ahead
    w_next: float = 0.3
    # The Localer's priority rescaled over the step's candidates, and its novelty: off, they
    # favoured short moves (a view into a near wall looks new) and kept routes from reaching
    # the goal's room; w_revisit reads the priority instead (house-train, see w_revisit).
    w_priority: float = 0.0
    w_novelty: float = 0.0
    w_consistency: float = 0.3
    w_back: float = 0.6
    # x how visited a candidate looks (1 - its Localer priority, not rescaled per step). 50
    # spread house-train episodes against w_priority 0.3 / w_novelty 0.2: SR 50 -> 60 %, SPL 33
    # -> 40 %, revisit rate 27 -> 20 %; no memory at all: SR 56 %, revisit 28 %, 2.0 loops
    w_revisit: float = 0.3
    w_distance: float = 0.3  # x the share of a 3 m move: house-train SR 35 -> 40 %, SPL 20 -> 23 %
    # Stop near the target only in the instruction's last room, when the env names rooms, and
    # stop after a move towards a visible final target that ends within stop_distance of it.
    # Both with room synonyms, house-train first 40: SR +-0, NE -0.71 m, stopped early 6 -> 2.
    room_gate: bool = True
    approach_stop: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.match_low < self.match_high <= 1.0:
            raise ConfigError(
                f"HeuristicConfig: need 0 <= match_low < match_high <= 1, got match_low="
                f"{self.match_low}, match_high={self.match_high}"
            )
        if self.stop_distance <= 0 or self.advance_distance <= 0 or self.sub_step_budget < 1:
            raise ConfigError(
                "HeuristicConfig: stop_distance and advance_distance must be > 0 and "
                f"sub_step_budget >= 1, got {self.stop_distance}, {self.advance_distance}, "
                f"{self.sub_step_budget}"
            )

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def stop_targets(parsed: ParsedInstruction) -> tuple[str, ...]:
    """What the navigator stops near: the FinalTarget's landmarks (the schema's FinalTarget)."""
    return parsed.stop_terms


def goal_rooms(parsed: ParsedInstruction) -> tuple[str, ...]:
    """The last room the route goes into ("enter the bedroom", "into the kitchen"): its
    landmarks, or () when no step enters a room."""
    for sub in reversed(parsed.subs):
        if (
            sub.landmarks
            and not sub.is_stop
            and (sub.verb == "enter" or sub.relation in ROOM_RELATIONS)
        ):
            return sub.landmarks
    return ()


def landmark_variants(landmark: str) -> tuple[str, ...]:
    """The phrase, and without leading adjectives ("white double doors" -> "doors")."""
    words = landmark.split()
    bare = [w for w in words if w not in ADJECTIVES]
    if bare and len(bare) < len(words):
        return (landmark, " ".join(bare))
    return (landmark,)


class HeuristicNavigator:
    """Rule-based navigator over sub-instructions; ``llm`` is None."""

    name = "heuristic"

    def __init__(
        self, similarity: TextSimilarity | str = "minilm", config: HeuristicConfig | None = None
    ) -> None:
        self.similarity = make_similarity(similarity) if isinstance(similarity, str) else similarity
        self.config = config or HeuristicConfig()
        self.parsed = ParsedInstruction("")
        self._final_targets: tuple[str, ...] = ()
        self._goal_rooms: tuple[str, ...] = ()
        self._approached: str | None = None
        self._sub = 0
        self._steps_on_sub = 0
        self._last_angle: float | None = None

    @classmethod
    def from_options(cls, **options: Any) -> HeuristicNavigator:
        allowed = {"similarity", *HeuristicConfig.field_names()}
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise ConfigError(
                f"navigator 'heuristic': unknown option(s) {', '.join(unknown)}; "
                f"allowed: {', '.join(sorted(allowed))}"
            )
        similarity = options.pop("similarity", "minilm")
        return cls(similarity, HeuristicConfig(**options))

    @property
    def llm(self) -> ChatModel | None:
        return None

    @property
    def current_sub(self) -> int:
        return self._sub

    def reset(self, ctx: EpisodeContext) -> None:
        self.parsed = parse_instruction(ctx.instruction)
        targets = list(stop_targets(self.parsed))
        for key, value in (ctx.schema or {}).items():  # an LLM's FinalTarget may name more
            if key.lower().replace("_", "") == "finaltarget" and value:
                targets.extend(t for t in landmarks_of(value) if t not in targets)
        self._final_targets = tuple(targets)
        self._goal_rooms = goal_rooms(self.parsed)
        self._approached = None
        self._sub, self._steps_on_sub, self._last_angle = 0, 0, None

    # ------------------------------------------------------------------ decide

    def decide(self, step: StepContext) -> Decision:
        t0 = time.perf_counter()
        self._prefetch(step)
        advanced = self._advance(step)
        stop_why = self._stop_reason(step)
        if stop_why is not None:
            return self._decision(None, f"STOP: {stop_why}", advanced, t0)
        scores = [self._score(step, c) for c in step.candidates]
        best = max(
            range(len(scores)), key=lambda k: (round(scores[k][0], 9), -step.candidates[k].id)
        )
        chosen = step.candidates[best]
        self._approached = self._target_ahead(chosen)
        self._last_angle = chosen.angle
        self._steps_on_sub += 1
        parts = ", ".join(f"{k} {v:.2f}" for k, v in scores[best][1].items() if v)
        thought = f"candidate {chosen.id} ({chosen.direction}) scores {scores[best][0]:.2f}" + (
            f" [{parts}]" if parts else ""
        )
        return self._decision(chosen.id, thought, advanced, t0)

    def _decision(self, choice: int | None, why: str, advanced: list[str], t0: float) -> Decision:
        subs = self.parsed.subs
        n = max(1, len(subs))
        sub = subs[self._sub] if subs else None
        lead = f"on {self._sub + 1}/{n} '{sub.text}'" if sub else "no sub-instructions"
        done = "; done: " + " | ".join(advanced) if advanced else ""
        progress = 1.0 if choice is None else self._sub / n
        reasoning = Reasoning(
            tuple(s.text for s in subs), self._sub, progress, f"{lead}{done}; {why}"
        )
        record = StepRecord(parse_status="no_llm", decide_s=time.perf_counter() - t0)
        return Decision(choice, reasoning, record)

    def _prefetch(self, step: StepContext) -> None:
        """Embed this step's new strings in one batch (one MiniLM pass instead of dozens)."""
        queries = {
            v for sub in self.parsed.subs for lm in sub.landmarks for v in landmark_variants(lm)
        }
        queries |= {v for lm in self._final_targets for v in landmark_variants(lm)} | {"stairs"}
        keys = {label for c in step.candidates for label, _ in c.objects}
        keys |= {c.room for c in step.candidates if c.room}
        # A candidate's text line stands in only when it names no object and no room (see
        # _landmark_score); it differs every step, so embedding it otherwise was a wasted
        # MiniLM pass (20-40 ms) on most steps.
        keys |= {c.text for c in step.candidates if c.text and not c.objects and not c.room}
        keys |= {label for label, _ in step.visible_objects}
        if step.current_room:
            keys.add(step.current_room)
        if keys:
            self.similarity.matrix(sorted(queries), sorted(keys))

    # ------------------------------------------------------------------ tracking

    def _sub_done(self, sub: SubInstruction, step: StepContext) -> str | None:
        """Why the current sub-instruction counts as done, or None."""
        cfg = self.config
        if sub.turn and sub.angle is not None:
            if (
                self._last_angle is not None
                and math.degrees(angle_difference(self._last_angle, sub.angle))
                <= cfg.turn_tolerance_deg
            ):
                return "turn made"
            return "budget spent" if self._steps_on_sub >= cfg.sub_step_budget else None
        if not sub.landmarks:
            if sub.direction is None and sub.vertical is None:
                return "nothing to look for"
            return "moved" if self._steps_on_sub >= 1 else None
        if sub.verb in LEAVE_VERBS and sub.relation is None:  # "leave the bathroom"
            if self._steps_on_sub >= 1 and not self._in_room(sub.landmarks, step):
                return "left it"
        elif self._landmark_near(
            sub.landmarks,
            step,
            cfg.advance_distance,
            use_room=True,  # in the room it names: reached, whatever the verb ("until you reach")
        ):
            return "landmark reached"
        return "budget spent" if self._steps_on_sub >= cfg.sub_step_budget else None

    def _advance(self, step: StepContext) -> list[str]:
        advanced = []
        while self._sub < len(self.parsed.subs) - 1:
            sub = self.parsed.subs[self._sub]
            why = self._sub_done(sub, step)
            if why is None:
                break
            advanced.append(f"'{sub.text}' ({why})")
            self._sub += 1
            self._steps_on_sub = 0
            self._last_angle = None  # one move executes one turn, not the next one too
        return advanced

    def _in_room(self, landmarks: tuple[str, ...], step: StepContext) -> bool:
        if not step.current_room:
            return False
        here = room_kind(step.current_room)
        kinds = {room_kind(lm) for lm in landmarks} - {None}
        if here is not None and kinds:  # MiniLM puts lounge/living room at 0.36, study/office 0.30
            return here in kinds
        queries = [v for lm in landmarks for v in landmark_variants(lm)]
        sim = float(self.similarity.matrix(queries, [step.current_room]).max())
        return sim >= self.config.reach_similarity

    def _landmark_near(
        self, landmarks: tuple[str, ...], step: StepContext, within: float, use_room: bool
    ) -> bool:
        """A landmark is among the objects within ``within`` m (or is the current room)."""
        near = [label for label, dist in step.visible_objects if dist <= within]
        queries = [v for lm in landmarks for v in landmark_variants(lm)]
        if near and float(self._match(queries, near).max()) >= self.config.reach_similarity:
            return True
        return use_room and self._in_room(landmarks, step)

    def _stop_reason(self, step: StepContext) -> str | None:
        if not step.candidates:
            return "no candidates"
        if step.step >= step.max_steps - 1:
            return "decision-step limit"
        if not self.parsed.subs or self._sub < len(self.parsed.subs) - 1:
            return None
        last = self.parsed.subs[-1]
        if not self._final_targets:
            return None
        if not self._in_goal_room(step):
            return None
        use_room = last.relation in ROOM_RELATIONS or last.verb == "enter"
        if self._landmark_near(self._final_targets, step, self.config.stop_distance, use_room):
            return f"final target {self._final_targets[0]!r} is close"
        if self.config.approach_stop and self._approached is not None:
            return f"moved up to the final target {self._approached!r}"
        return None

    def _in_goal_room(self, step: StepContext) -> bool:
        """In the instruction's last room, or rooms unknown (env or instruction names none)."""
        if not self.config.room_gate or not self._goal_rooms or not step.current_room:
            return True
        return self._in_room(self._goal_rooms, step)

    def _target_ahead(self, c: CandidateInfo) -> str | None:
        """A final target seen towards ``c`` that a move of ``c.distance`` brings within
        stop_distance, so the next decision stands by it even if it is then out of view."""
        if not self._final_targets or self._sub < len(self.parsed.subs) - 1:
            return None
        reach = c.distance + self.config.stop_distance
        near = [label for label, dist in c.objects if dist <= reach]
        if not near:
            return None
        queries = [v for lm in self._final_targets for v in landmark_variants(lm)]
        sims = self._match(queries, near)
        k = int(np.argmax(np.max(sims, axis=0)))
        return near[k] if float(np.max(sims)) >= self.config.reach_similarity else None

    def _match(self, queries: list[str], keys: list[str]) -> np.ndarray:
        """MiniLM similarities, 1 where both name the same object kind (cooker = stove)."""
        sims = np.array(self.similarity.matrix(queries, keys), dtype=float)
        q_kinds = [object_kind(q) for q in queries]
        k_kinds = [object_kind(k) for k in keys]
        for i, qk in enumerate(q_kinds):
            for j, kk in enumerate(k_kinds):
                if qk is not None and qk == kk:
                    sims[i, j] = 1.0
        return sims

    # ------------------------------------------------------------------ scoring

    def _landmark_score(
        self, landmarks: tuple[str, ...], c: CandidateInfo, vertical: str | None
    ) -> float:
        """How well ``c`` shows a landmark, in [0, 1]. A room landmark is judged by the room the
        candidate leads into where perception names it (a bedroom's armchair and rug are no
        living room); objects by MiniLM and the object table."""
        cfg = self.config
        kinds = {room_kind(lm) for lm in landmarks} - {None}
        here = room_kind(c.room) if c.room else None
        room_score = 0.0
        if kinds and here is not None:
            room_score = 1.0 if here in kinds else 0.0
            landmarks = tuple(lm for lm in landmarks if room_kind(lm) is None)
        queries = [v for lm in landmarks for v in landmark_variants(lm)]
        if vertical is not None:
            queries.append("stairs")
        keys = [label for label, _ in c.objects] + ([c.room] if c.room else [])
        if not keys and c.text:
            keys = [c.text]
        if not queries or not keys:
            return room_score
        sim = float(np.max(self._match(queries, keys)))
        score = float(np.clip((sim - cfg.match_low) / (cfg.match_high - cfg.match_low), 0.0, 1.0))
        return max(room_score, score)

    def _direction_score(self, sub: SubInstruction | None, c: CandidateInfo) -> tuple[str, float]:
        cfg = self.config
        if sub is None or sub.angle is None:
            diff = math.degrees(angle_difference(c.angle, 0.0))
            return "forward", cfg.w_forward * math.exp(-((diff / 60.0) ** 2))
        diff = math.degrees(angle_difference(c.angle, sub.angle))
        weight = cfg.w_turn if sub.turn else cfg.w_side
        return "direction", weight * math.exp(-((diff / cfg.cue_width_deg) ** 2))

    def _score(self, step: StepContext, c: CandidateInfo) -> tuple[float, dict[str, float]]:
        cfg = self.config
        subs = self.parsed.subs
        sub = subs[self._sub] if subs else None
        nxt = subs[self._sub + 1] if self._sub + 1 < len(subs) else None
        parts: dict[str, float] = {}
        if sub is not None:
            parts["landmark"] = cfg.w_landmark * self._landmark_score(
                sub.landmarks, c, sub.vertical
            )
        key, value = self._direction_score(sub, c)
        parts[key] = value
        if nxt is not None:
            parts["next"] = cfg.w_next * self._landmark_score(nxt.landmarks, c, nxt.vertical)
        if cfg.w_priority:
            parts["priority"] = cfg.w_priority * _normalised_priority(step, c)
        if cfg.w_revisit and c.priority is not None and math.isfinite(c.priority):
            parts["revisit"] = -cfg.w_revisit * (1.0 - min(1.0, max(0.0, c.priority)))
        if c.novelty is not None and math.isfinite(c.novelty):
            parts["novelty"] = cfg.w_novelty * min(1.0, max(0.0, c.novelty))
        if step.consistency and c.id in step.consistency:
            parts["consistency"] = cfg.w_consistency * float(step.consistency[c.id])
        if cfg.w_distance:
            parts["distance"] = cfg.w_distance * min(c.distance, MAX_MOVE) / MAX_MOVE
        if c.points_back and not (sub is not None and sub.direction == "around"):
            parts["back"] = -cfg.w_back
        return sum(parts.values()), parts


def _normalised_priority(step: StepContext, c: CandidateInfo) -> float:
    """The candidate's priority scaled to [0, 1] over this step's candidates."""
    values = [priority_value(x) for x in step.candidates]
    finite = [v for v in values if math.isfinite(v)]
    p = priority_value(c)
    if not finite or not math.isfinite(p):
        return 0.0
    lo, hi = min(finite), max(finite)
    return 0.0 if hi <= lo else (p - lo) / (hi - lo)
