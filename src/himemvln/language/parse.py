"""An instruction read once: its sub-instructions, FinalTarget and schema fields.

:func:`parse_instruction` is what the heuristic navigator follows and what the Globaler's rule
extractor reports: the same clauses, landmarks and FinalTarget for both, so the target the
navigator stops at *is* the schema's FinalTarget.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from himemvln.core.geometry import wrap_angle_positive
from himemvln.language.clauses import split_clauses
from himemvln.language.directions import Turn, clause_direction, primary_directions, turn_angle
from himemvln.language.lexicon import DETS, MOTION_VERBS, PREPS, STOP_WORDS
from himemvln.language.phrases import chunk, phrase_landmarks
from himemvln.language.target import Clause, Target, analyse, final_target
from himemvln.language.text import normalise, tokenize

NOT_SPECIFIED = "not specified"
_RELATION_NAMES = {"in_to": "into", "up_to": "to", "in_front_of": "in_front_of"}


@dataclass(frozen=True)
class SubInstruction:
    """One step of the route: what to do, which way, and what to look for.

    ``direction`` is a turn key (:data:`himemvln.language.directions.TURNS`); ``turn`` says it is
    an explicit turn to make ("turn left", "take a right") rather than a side a landmark is on
    ("the door on your left"). ``vertical`` is "up"/"down" for stairs. ``inherited`` marks a stop
    step without a place of its own ("... and wait") that took the FinalTarget named before.
    """

    text: str
    verb: str | None
    direction: Turn | None
    turn: bool
    landmarks: tuple[str, ...]
    relation: str | None = None
    is_stop: bool = False
    vertical: str | None = None
    inherited: bool = False

    @property
    def angle(self) -> float | None:
        """The cue's angle, radians CCW from the heading (left = pi/2) in [0, 2pi), or None."""
        if self.direction is None:
            return None
        return wrap_angle_positive(turn_angle(self.direction))


@dataclass(frozen=True)
class ParsedInstruction:
    """The sub-instructions, the FinalTarget and the PrimaryDir words of one instruction."""

    text: str
    subs: tuple[SubInstruction, ...] = field(default_factory=tuple)
    target: Target | None = None
    directions: tuple[str, ...] = ()

    @property
    def final_target(self) -> str:
        """The FinalTarget phrase ("the corner of the bar"), or "not specified"."""
        return self.target.text if self.target is not None else NOT_SPECIFIED

    @property
    def stop_terms(self) -> tuple[str, ...]:
        """What the heuristic navigator stops near: the FinalTarget's landmarks."""
        return self.target.terms if self.target is not None else ()

    @property
    def landmarks(self) -> tuple[str, ...]:
        out: list[str] = []
        for sub in self.subs:
            out.extend(lm for lm in sub.landmarks if lm not in out)
        return tuple(out)

    @property
    def primary_dir(self) -> str:
        return format_directions(self.directions)

    @property
    def nav_pattern(self) -> str:
        return format_pattern(self.landmarks, self.target)


def _relation(intro: str | None) -> str | None:
    if intro is None:
        return None
    name = _RELATION_NAMES.get(intro, intro)
    return name if name in PREPS or "_" in name or name == "into" else None


def parse_clause(words: Sequence[str], clause: Clause | None = None) -> SubInstruction:
    """One step from its tokens (``clause``: their analysis, when already made)."""
    words = list(words)
    text = " ".join(words)
    verb = next((w for w in words if w in MOTION_VERBS or w in STOP_WORDS), None)
    direction, turn, vertical = clause_direction(text)
    landmarks: list[str] = []
    relation = None
    for phrase in (clause or analyse(words)).phrases:
        for lm in phrase_landmarks(phrase):
            if lm not in landmarks:
                landmarks.append(lm)
                relation = relation or _relation(phrase.intro)
    is_stop = any(w in STOP_WORDS for w in words) or (verb is None and "there" in words)
    return SubInstruction(
        text, verb, direction, turn, tuple(landmarks), relation, is_stop, vertical
    )


def _split_single(sub: SubInstruction) -> list[SubInstruction]:
    """Split a one-clause instruction before the preposition of its last landmark."""
    words = sub.text.split()
    if len(sub.landmarks) < 2:
        return [sub]
    for i in range(len(words) - 1, 0, -1):
        if words[i] in ("to", "towards", "toward", "into", "until", "at", "near", "by"):
            left, right = parse_clause(words[:i]), parse_clause(words[i:])
            if left.landmarks and right.landmarks:
                return [left, right]
    return [sub]


def parse_instruction(text: str) -> ParsedInstruction:
    """The ordered sub-instructions, FinalTarget and directions of ``text`` (never raises)."""
    norm = normalise(text)
    clauses = split_clauses(norm, normalised=True)
    analysed = [analyse(c) for c in clauses]
    target = final_target(analysed, norm)
    subs = [parse_clause(c, a) for c, a in zip(clauses, analysed, strict=True)]
    if len(subs) == 1:
        subs = _split_single(subs[0])
    for i, sub in enumerate(subs[:-1]):
        if sub.is_stop and not sub.landmarks and i > 0:
            # "stop and wait by the desk": the first stop looks for what the step before did
            prev = next((s.landmarks[-1] for s in reversed(subs[:i]) if s.landmarks), None)
            if prev:
                subs[i] = SubInstruction(
                    sub.text,
                    sub.verb,
                    sub.direction,
                    sub.turn,
                    (prev,),
                    sub.relation,
                    True,
                    sub.vertical,
                    inherited=True,
                )
    if subs and target is not None and target.terms:
        last = subs[-1]
        inherited = not last.landmarks or (target.clause < len(clauses) - 1 and last.is_stop)
        # The last step looks for the FinalTarget first ("... and wait there": only for it).
        own = () if inherited else tuple(lm for lm in last.landmarks if lm not in target.terms)
        subs[-1] = SubInstruction(
            last.text,
            last.verb,
            last.direction,
            last.turn,
            target.terms + own,
            last.relation,
            last.is_stop,
            last.vertical,
            inherited=not last.landmarks,
        )
    return ParsedInstruction(text, tuple(subs), target, primary_directions(norm))


def landmarks_of(text: str) -> tuple[str, ...]:
    """The landmarks of a free phrase (e.g. a FinalTarget from an LLM, "the piano")."""
    out: list[str] = []
    for piece in re.split(r"[,.;:]|->", normalise(text)):
        for phrase in chunk(tokenize(piece)):
            out.extend(lm for lm in phrase_landmarks(phrase) if lm not in out)
    return tuple(out)


def format_directions(directions: Sequence[str], max_items: int = 5) -> str:
    if not directions:
        return NOT_SPECIFIED
    items = list(directions[:max_items]) + (["..."] if len(directions) > max_items else [])
    return ", then ".join(items)


def short_phrase(text: str, max_words: int = 6) -> str:
    """A phrase without determiners, cut after a noun (never after 'of' or a bare ordinal)."""
    words = [w for w in text.split() if w not in DETS]
    if len(words) > max_words:
        words = words[:max_words]
    while words and (words[-1] in PREPS or words[-1] in ("and", "next")):
        words = words[:-1]
    return " ".join(words)


def format_pattern(landmarks: Sequence[str], target: Target | None, max_items: int = 6) -> str:
    """NavPattern: the landmarks in order, ending at the FinalTarget."""
    items = list(landmarks)
    final = short_phrase(target.text) if target is not None else ""
    if final:
        while items and items[-1] in final:  # "toilet" is part of "little room with toilet"
            items.pop()
        items = [x for x in items if x != final] + [final]
    if len(items) > max_items:
        items = items[:2] + ["..."] + items[-(max_items - 3) :]
    return " -> ".join(items) if items else NOT_SPECIFIED
