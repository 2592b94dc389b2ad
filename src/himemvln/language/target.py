"""FinalTarget: the place where an instruction ends, as the instruction names it.

The object of the last stop clause (stop / wait / stand / halt / "you are next to"); with no object
there ("wait there", "stop before going outside") the place of the clause before it; "this room"
resolved to the place named before; a motion into a new place after the stop wins. With no stop
clause at all: the destination of the last motion ("...into the bedroom to your left"). A stop
place keeps its own words when it is generic or relational ("the doorway of the bathroom" is a
doorway, qualified by the bathroom); amounts ("take a step in and stop"), turns ("a hard left")
and bare position words ("the end", "the middle") are never the target when a place is named.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from himemvln.language.lexicon import ANAPHORA_NOUNS, DETS, MOTION_VERBS, POSITION_WORDS, PREPS
from himemvln.language.objects import nameable
from himemvln.language.phrases import (
    ORDINAL,
    STRONG_INTROS,
    Phrase,
    chunk,
    head_noun,
    is_amount,
    is_gerund,
    is_turn_phrase,
    landmark_problem,
    phrase_landmarks,
)

STRONG_STOP = re.compile(r"\b(stop|stopping|wait|waiting|stand|halt|remain|stay|hold)\b")
WEAK_STOP = re.compile(
    r"\b(you are|you're|you will (?:then )?be|you'll be|you should (?:now )?be|you have arrived"
    r"|you've arrived|you will find yourself|you (?:will |'ll )?arrive)\b"
)
STOP_CUE_WORDS = frozenset("stop wait stand halt remain stay hold".split())
# A goal named up front and referred back to by the stop ("Your destination is the office
# chair in the study. ... stop when you reach it."): "it" is the goal, not the last room.
_GOAL_STATEMENT = re.compile(
    r"^\s*(?:your (?:goal|destination|target) is|find|go to|head to|make your way to)\s+"
    r"((?:the|a|an) [^.,;]+)"
)


@dataclass(frozen=True)
class Clause:
    """One step of the instruction with what the target rules need of it."""

    tokens: tuple[str, ...]
    phrases: tuple[Phrase, ...]
    stop: int  # 2: stop/wait/stand, 1: "you are ...", 0: none
    cue_end: int  # token index after the stop cue (0 when none)

    @property
    def text(self) -> str:
        return " ".join(self.tokens)


@dataclass(frozen=True)
class Target:
    """The FinalTarget: its words, head noun, the place qualifying it and what to look for.

    ``terms`` are the landmarks the phrase names, head first ("the corner of the bar" ->
    ("bar",); "the doorway of the bathroom" -> ("doorway", "bathroom")); when the phrase names
    nothing a camera could match, its head noun itself ("the room" -> ("room",)). ``clause`` is
    the index of the clause the phrase is in.
    """

    text: str
    head: str
    qualifier: str | None
    terms: tuple[str, ...]
    clause: int


def analyse(tokens: Sequence[str]) -> Clause:
    text = " ".join(tokens)
    phrases = tuple(p for p in chunk(tokens) if _is_place(p))
    strong = list(STRONG_STOP.finditer(text))
    cues = strong or list(WEAK_STOP.finditer(text))
    if not cues:
        return Clause(tuple(tokens), phrases, 0, 0)
    ends = [len(text[: m.end()].split()) for m in cues]
    # "stop at the corner of the bar that's where you will wait": the cue with a place after it
    with_object = [e for e in ends if any(p.start >= e for p in phrases)]
    cue_end = with_object[-1] if with_object else ends[-1]
    return Clause(tuple(tokens), phrases, 2 if strong else 1, cue_end)


def _is_place(phrase: Phrase) -> bool:
    """Not an amount ("a few steps") or a turn ("a hard left")."""
    words = [w for w in phrase.tokens if w not in DETS]
    return (
        bool(words)
        and not is_amount(phrase.tokens, phrase.intro)
        and not is_turn_phrase(phrase.tokens)
    )


def _bare_position(phrase: Phrase) -> bool:
    """'the end', 'the middle', 'the top': a position with no place it is the position of."""
    words = [w for w in phrase.tokens if w not in DETS]
    return bool(words) and all(w in POSITION_WORDS for w in words)


def _destination(clause: Clause) -> Phrase | None:
    """The place a motion clause leads to: the last of its strongest phrases."""
    # "a door with the number two on it": a "with" phrase describes, it is not where one goes
    places = [p for p in clause.phrases if not _bare_position(p) and p.intro != "with"]
    places = places or list(clause.phrases)
    if not places:
        return None
    best = max(p.strength for p in places)
    return [p for p in places if p.strength == best][-1]


def _stop_object(clause: Clause) -> Phrase | None:
    after = [p for p in clause.phrases if p.start >= clause.cue_end]
    return after[0] if after else None


def _is_anaphora(clause: Clause, phrase: Phrase) -> bool:
    """'this room', or a bare 'the room' ending the clause: the place named before."""
    words = phrase.tokens
    if len(words) != 2 or words[1] not in ANAPHORA_NOUNS:
        return False
    return words[0] in ("this", "that") or (words[0] == "the" and phrase.end == len(clause.tokens))


def _place_before(clauses: Sequence[Clause], index: int) -> tuple[int, Phrase] | None:
    """The stop object or destination of the nearest earlier clause that names a place."""
    for k in range(index - 1, max(index - 4, -1), -1):
        c = clauses[k]
        phrase = _stop_object(c) if c.stop else None
        phrase = phrase or _destination(c)
        if phrase is not None:
            return _resolve_anaphora(clauses, k, phrase)
    return None


def _resolve_anaphora(clauses: Sequence[Clause], index: int, phrase: Phrase) -> tuple[int, Phrase]:
    if _is_anaphora(clauses[index], phrase):
        for k in range(index - 1, -1, -1):
            c = clauses[k]
            if c.phrases and not _is_anaphora(c, c.phrases[-1]):
                # "go to the end (of the hall). Stop once you enter the room": a new room
                before = c.phrases[-1]
                position = _bare_position(before) or head_noun(before.text) in POSITION_WORDS
                # "past the sink ... go into the room": a room is one gone into, not passed
                return (index, phrase) if position or before.strength < 1 else (k, before)
    return index, phrase


def _goal_statement(text: str) -> str | None:
    first = text.split(".", 1)[0]
    match = _GOAL_STATEMENT.match(first)
    return match.group(1).strip() if match else None


def _display(clause: Clause, phrase: Phrase, max_words: int = 9) -> str:
    """The phrase and the prepositional chain right after it: 'the table under the mirror'."""
    end = phrase.end
    for nxt in clause.phrases:
        if nxt.start < end:
            continue
        gap = clause.tokens[end : nxt.start]
        if (
            0 < len(gap) <= 3
            and all(g in PREPS or g == "next" for g in gap)
            and nxt.end - phrase.start <= max_words
        ):
            end = nxt.end
        else:
            break
    return " ".join(clause.tokens[phrase.start : end])


def _choose(clauses: Sequence[Clause], normalised_text: str) -> tuple[int, Phrase] | str | None:
    level = max(c.stop for c in clauses)
    chosen: tuple[int, Phrase] | None = None
    last_stop = -1
    if level > 0:
        last_stop = max(i for i, c in enumerate(clauses) if c.stop == level)
        stop_clause = clauses[last_stop]
        obj = _stop_object(stop_clause)
        goal = _goal_statement(normalised_text)
        if obj is None and goal is not None and "it" in stop_clause.tokens:
            return goal
        qualified = obj is not None and any(p.start == obj.end + 1 for p in stop_clause.phrases)
        if obj is not None and _bare_position(obj) and not qualified:
            before = _place_before(clauses, last_stop)
            obj = None if before is not None and not _bare_position(before[1]) else obj
        before_cue = [p for p in stop_clause.phrases if p.end <= stop_clause.cue_end - 1]
        if obj is not None and not is_gerund(obj.tokens[-1]):
            chosen = _resolve_anaphora(clauses, last_stop, obj)
        elif before_cue and stop_clause.tokens[0] not in STOP_CUE_WORDS:
            # "go to the first door on your left before stopping"
            chosen = last_stop, before_cue[-1]
        else:
            chosen = _place_before(clauses, last_stop)
    # A motion into a new place after the stop (or with no stop at all) is where it ends.
    for k in range(last_stop + 1, len(clauses)):
        c = clauses[k]
        dest = _destination(c)
        moving = c.tokens and (c.tokens[0] in MOTION_VERBS or c.tokens[0] in STRONG_INTROS)
        if dest is not None and (last_stop < 0 or (moving and dest.strength >= 1)):
            chosen = (k, dest)
    if chosen is None:
        chosen = _place_before(clauses, len(clauses))
    return chosen


def final_target(clauses: Sequence[Clause], normalised_text: str) -> Target | None:
    """The FinalTarget of analysed clauses (None when the instruction names no place that
    perception could name: "that is the end of the route" names a route, not a place)."""
    if not clauses:
        return None
    chosen = _choose(clauses, normalised_text)
    if chosen is None:
        return None
    if isinstance(chosen, str):  # the goal statement
        phrases = chunk(chosen.split())
        terms = _nameable(lm for p in phrases[:1] for lm in phrase_landmarks(p))
        head = head_noun(chosen)
        terms = terms or _nameable((head,))
        return Target(chosen, head, None, terms, 0) if terms else None
    k, phrase = chosen
    text = _display(clauses[k], phrase)
    terms = _nameable(phrase_landmarks(phrase, keep_places=True))
    head = head_noun(text)
    qualifier = next((t for t in terms if head not in t.split()), None)
    if not terms and _matchable(head) and nameable(head):
        terms = (head,)  # a generic place keeps its own word ("the next room")
    if not terms:
        # "the circle on the hallway floor": the place is found by what qualifies it
        end = phrase.start + len(text.split())
        chain = [p for p in clauses[k].phrases if p.start >= phrase.end and p.end <= end]
        terms = _nameable(lm for p in chain for lm in phrase_landmarks(p, keep_places=True))
    if not terms:
        terms = _terms_before(clauses, k, phrase)  # "the third one" looks back
    return Target(text, head, qualifier, terms, k) if terms else None


def _nameable(terms: Iterable[str]) -> tuple[str, ...]:
    """The terms perception could name, in order ("destination", "sofa" -> "sofa")."""
    return tuple(t for t in terms if nameable(t))


def _matchable(word: str) -> bool:
    return bool(word) and landmark_problem(word) is None and not ORDINAL.match(word)


def _terms_before(clauses: Sequence[Clause], index: int, phrase: Phrase) -> tuple[str, ...]:
    """The landmarks of the nearest phrase before ``phrase`` that names any."""
    for k in range(index, -1, -1):
        for p in reversed(clauses[k].phrases):
            if k == index and p.start >= phrase.start:
                continue
            terms = _nameable(phrase_landmarks(p, keep_places=True))
            if terms:
                return terms
    return ()
