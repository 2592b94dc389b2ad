"""The navigation schema S = {PrimaryDir, FinalTarget, NavPattern} and its rule-based extractor.

The rule extractor is the Globaler's embedded default and its fallback when the LLM's answer is
unusable, so it must read real human R2R instructions: lower case, missing articles ("stop at
rug"), typos ("passed the table", "door way"), the stop verb far from the place ("Stop when you
get to the corner of the bar. That's where you will wait."), the place named before a bare
"wait there", and a stop that is not the end ("stop next to the bed. Then go into the
bathroom").

FinalTarget: the object of the last stop clause (stop / wait / stand / halt / "you are
next to"); with no object there ("wait there", "stop before going outside") the place of the
clause before it; "this room" resolved to the place named before; a motion into a new place
after the stop wins. With no stop clause at all: the destination of the last motion
("...into the bedroom to your left"). PrimaryDir: the turn/straight/stairs words in order.
NavPattern: the landmarks in order, shortened.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

NOT_SPECIFIED = "not specified"

# -- the small lexicon the rules run on -------------------------------------------------------
DETS = frozenset("the a an this that these those your another its their my".split())
PREPS = frozenset(
    "to into towards toward through past passed by at near in on onto inside outside across "
    "along alongside around between behind beside besides before after under over up down from "
    "of with off out front beyond until till via against underneath above below within "
    "thru".split()
)
MULTI_PREPS: tuple[tuple[str, ...], ...] = (
    ("in", "front", "of"), ("on", "top", "of"), ("outside", "of"), ("out", "of"),
    ("next", "to"), ("in", "between"), ("up", "to"), ("in", "to"), ("close", "to"),
    ("right", "next", "to"), ("just", "inside"), ("just", "outside"), ("just", "past"),
)  # fmt: skip
VERBS = frozenset(
    "walk walks go goes turn take make stop wait stand enter exit leave head continue follow "
    "keep pass move cross face climb proceed step veer bear travel descend ascend stay remain "
    "halt hang reach get arrive come see look use run approach pause exiting leading "
    "going walking entering heading keeping following facing turning passing is are be will "
    "says has have find found stopping waiting standing".split()
)
MOTION_VERBS = frozenset(
    "walk go turn take make enter exit leave head continue follow keep pass move cross climb "
    "proceed step veer bear travel descend ascend approach".split()
)
DIRECTIONS = frozenset(
    "left right straight forward forwards ahead around back slightly slight sharp hard".split()
)
BREAK = frozenset(
    "when once until where which who so as if while then and or but because whereupon that's "
    "it's there's you'll you're you've we'll".split()
)
FILLER = frozenset(
    "you it there here all way again also just immediately directly little bit more "
    "yourself me them one ones thing things".split()
)
# -ing words that are nouns in houses (the rest of -ing words longer than 5 letters are verbs).
NOUN_ING = frozenset(
    "landing ceiling painting paintings railing railings building opening dining living sitting "
    "seating clothing lighting molding moulding paneling flooring carpeting drawing drawings "
    "awning string spring siding ironing washing dressing changing waiting".split()
)
# Verbs that are also nouns inside a phrase: "the animal head", "the first step".
NOUN_VERBS = frozenset("head step face".split())
# FinalTarget placeholders that point back to a place named earlier.
ANAPHORA_NOUNS = frozenset("room area place spot one".split())
STRONG_INTROS = frozenset(
    "into to towards toward onto inside enter entering reach get arrive up_to in_to".split()
)
MEDIUM_INTROS = frozenset("through thru in at across take in_front_of".split())

STRONG_STOP = re.compile(r"\b(stop|stopping|wait|waiting|stand|halt|remain|stay)\b")
WEAK_STOP = re.compile(
    r"\b(you are|you're|you will (?:then )?be|you'll be|you should (?:now )?be|you have arrived"
    r"|you've arrived|you will find yourself|you (?:will |'ll )?arrive)\b"
)
TYPOS: tuple[tuple[str, str], ...] = (
    (r"\bint he\b", "in the"), (r"\bdoor way\b", "doorway"), (r"\bstrait\b", "straight"),
    (r"\bdinning\b", "dining"), (r"\bend up\b", "arrive"), (r"\bwlk\b", "walk"), (r"\bthe the\b", "the"),
)  # fmt: skip
_VERB_SPLIT = re.compile(
    r"\s+(?:and then|and|then)\s+(?=(?:" + "|".join(sorted(VERBS | {"then"})) + r")\b)"
)

_TURN = re.compile(
    r"\b(?:turn|turning|take|make|bear|veer|hang|go|head|keep)\b"
    r"((?:\s+(?:a|an|the|to|your|slight|slightly|sharp|hard|immediate|quick|first|second|next"
    r"|little|another|again|90|degree|degrees|soft))*)\s+(left|right)\b"
)
_AROUND = re.compile(
    r"\b(?:turn|turning|spin)\s+(?:yourself\s+)?around\b|\bu-turn\b|\babout face\b"
)
_STRAIGHT = re.compile(r"\b(straight|forward|forwards|ahead)\b")
_STAIRS = re.compile(
    r"\b(up|down)\s+(?:the\s+|a\s+|one\s+)?(?:short\s+|small\s+|long\s+)?(?:flight of\s+)?"
    r"(?:the\s+)?(?:stairs|steps|staircase|stairway)\b|\b(upstairs|downstairs)\b"
)

DIRECTION_ANGLES: Mapping[str, float] = {
    "straight": 0.0,
    "slight left": math.radians(30.0),
    "left": math.radians(90.0),
    "sharp left": math.radians(120.0),
    "around": math.pi,
    "sharp right": math.radians(-120.0),
    "right": math.radians(-90.0),
    "slight right": math.radians(-30.0),
}


@dataclass(frozen=True)
class NavigationSchema:
    """S = {PrimaryDir, FinalTarget, NavPattern}, plus the parsed parts the navigator can use.

    ``directions`` holds the turn words of ``primary_dir`` in order (keys of
    ``DIRECTION_ANGLES`` or "up the stairs"/"down the stairs"); ``source`` says who made it:
    "rules", "llm" or "llm-cache".
    """

    primary_dir: str
    final_target: str
    nav_pattern: str
    directions: tuple[str, ...] = ()
    landmarks: tuple[str, ...] = ()
    source: str = "rules"

    def to_json(self) -> dict[str, Any]:
        return {
            "PrimaryDir": self.primary_dir,
            "FinalTarget": self.final_target,
            "NavPattern": self.nav_pattern,
            "directions": list(self.directions),
            "landmarks": list(self.landmarks),
            "source": self.source,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> NavigationSchema:
        return cls(
            primary_dir=str(data["PrimaryDir"]),
            final_target=str(data["FinalTarget"]),
            nav_pattern=str(data["NavPattern"]),
            directions=tuple(str(d) for d in data.get("directions", ())),
            landmarks=tuple(str(x) for x in data.get("landmarks", ())),
            source=str(data.get("source", "rules")),
        )


# -- text preparation -------------------------------------------------------------------------
def normalize_instruction(text: str) -> str:
    t = text.lower().replace("\u2019", "'").replace("\u201c", '"').replace("\u201d", '"')
    for pattern, repl in TYPOS:
        t = re.sub(pattern, repl, t)
    return re.sub(r"\s+", " ", t).strip()


def split_clauses(text: str) -> list[str]:
    """Sentences, then commas, then 'and'/'then' before a verb: one action per clause."""
    clauses: list[str] = []
    for sentence in re.split(r"[.!?;:]+", normalize_instruction(text)):
        for part in sentence.split(","):
            for clause in _VERB_SPLIT.split(part):
                clause = clause.strip(" \"'()-")
                if clause:
                    clauses.append(clause)
    return clauses


def tokenize(clause: str) -> list[str]:
    return re.findall(r"[a-z0-9][a-z0-9'\-]*", clause)


# -- noun-phrase chunking ---------------------------------------------------------------------
@dataclass(frozen=True)
class Phrase:
    """A noun phrase of a clause: the word that introduced it, its tokens and its span."""

    intro: str | None
    tokens: tuple[str, ...]
    start: int
    end: int  # exclusive, including attachments (of-chains, "on the left")

    @property
    def text(self) -> str:
        return " ".join(self.tokens)

    @property
    def strength(self) -> int:
        """2: a destination (into, to, enter), 1: a place (through, in, at), 0: passed by."""
        if self.intro in STRONG_INTROS:
            return 2
        return 1 if self.intro in MEDIUM_INTROS else 0


def _match_multi(tokens: Sequence[str], i: int) -> tuple[str, int] | None:
    for words in MULTI_PREPS:
        if tuple(tokens[i : i + len(words)]) == words:
            return "_".join(w for w in words if w not in ("right", "just")) or words[-1], len(words)
    return None


def _is_gerund(tok: str) -> bool:
    return tok.endswith("ing") and len(tok) > 5 and tok not in NOUN_ING


def _nounish(tok: str) -> bool:
    return not (
        tok in PREPS
        or tok in VERBS
        or tok in BREAK
        or tok in DIRECTIONS
        or tok in FILLER
        or tok in DETS
        or _is_gerund(tok)
        or tok in ("s", "'s")
    )


def _direction_attachment(tokens: Sequence[str], i: int) -> int:
    """Length of 'on the left' / 'to your right' / '(directly) in front of you' / 'ahead' at i."""
    t = list(tokens[i : i + 5])
    if len(t) >= 2 and t[0] in ("on", "to") and t[1] in ("left", "right"):  # "on left"
        return 2
    sides = ("left", "right")
    if len(t) >= 3 and t[0] in ("on", "to") and t[1] in ("the", "your", "you") and t[2] in sides:
        # "to the left of" ends in "of": the caller attaches the landmark after it
        return 3 + (1 if len(t) >= 4 and t[3] in ("side", "of") else 0)
    k = 1 if t and t[0] in ("directly", "straight", "right", "just", "immediately") else 0
    if t[k : k + 2] in (["left", "of"], ["right", "of"]):
        return k + 2  # "the doorway directly left of the staircase"
    if t[k : k + 4] == ["in", "front", "of", "you"]:
        return k + 4
    if t[k : k + 1] == ["ahead"]:
        return k + 1
    return 0


def _np_body(tokens: Sequence[str], i: int) -> int:
    """End index of the noun phrase whose first word is at i (determiner and coordination)."""
    n = len(tokens)
    j = i + 1 if tokens[i] in DETS else i
    while j < n:
        tok = tokens[j]
        if _nounish(tok) or tok.isdigit():
            j += 1
        elif (
            tok in ("left", "right")
            and j > 0
            and tokens[j - 1] in DETS
            and j + 1 < n
            and (_nounish(tokens[j + 1]))
        ):
            j += 1  # "the right doorway"
        elif _is_gerund(tok) and tok not in VERBS and j + 1 < n and _nounish(tokens[j + 1]):
            j += 1  # "the mirror sliding closet doors"
        elif tok in ("little", "more") and j + 1 < n and _nounish(tokens[j + 1]):
            j += 1  # "the little room"
        elif tok in NOUN_VERBS and j > i and (j + 1 >= n or tokens[j + 1] not in DETS):
            j += 1  # "the animal head on the floor"
        elif tok == "and" and j + 1 < n and _nounish(tokens[j + 1]):
            j += 1  # "the tub and sink"
        elif tok == "and" and j + 2 < n and tokens[j + 1] in DETS and _nounish(tokens[j + 2]):
            j += 2  # "the closet and the sink"
        else:
            break
    return j


def chunk(tokens: Sequence[str]) -> list[Phrase]:
    """Noun phrases in order, each with the preposition or verb that introduced it."""
    phrases: list[Phrase] = []
    intro: str | None = None
    i, n = 0, len(tokens)
    while i < n:
        tok = tokens[i]
        multi = _match_multi(tokens, i)
        if multi is not None:
            intro, i = multi[0], i + multi[1]
            continue
        if tok in PREPS or tok in VERBS:
            intro, i = tok, i + 1
            continue
        if tok in BREAK:
            intro, i = None, i + 1
            continue
        if tok in DETS or _nounish(tok):
            j = _np_body(tokens, i)
            words = [w for w in tokens[i:j] if w not in DETS and w != "and"]
            if not words or all(w in FILLER for w in words):
                i = max(j, i + 1)
                continue
            end = j
            while (
                end + 1 < n
                and tokens[end] == "of"
                and (tokens[end + 1] in DETS or _nounish(tokens[end + 1]))
            ):
                end = _np_body(tokens, end + 1)  # "the corner of the bar"
            end += _direction_attachment(tokens, end)
            if (
                end < n
                and tokens[end - 1] == "of"
                and (tokens[end] in DETS or _nounish(tokens[end]))
            ):
                end = _np_body(tokens, end)
            phrases.append(Phrase(intro, tuple(tokens[i:end]), i, end))
            intro, i = None, end
            continue
        i += 1
    return phrases


# -- the extractor ----------------------------------------------------------------------------
@dataclass(frozen=True)
class _Clause:
    text: str
    tokens: tuple[str, ...]
    phrases: tuple[Phrase, ...]
    stop: int  # 2: stop/wait/stand, 1: "you are ...", 0: none
    cue_end: int  # token index after the stop cue (0 when none)


def _analyse(clause: str) -> _Clause:
    tokens = tuple(tokenize(clause))
    stop, cue_end = 0, 0
    strong = list(STRONG_STOP.finditer(clause))
    weak = list(WEAK_STOP.finditer(clause))
    match = strong[-1] if strong else (weak[-1] if weak else None)
    if match is not None:
        stop = 2 if strong else 1
        cue_end = len(tokenize(clause[: match.end()]))
    return _Clause(clause, tokens, tuple(chunk(tokens)), stop, cue_end)


def _destination(clause: _Clause) -> Phrase | None:
    """The place a motion clause leads to: the last of its strongest phrases."""
    if not clause.phrases:
        return None
    best = max(p.strength for p in clause.phrases)
    return [p for p in clause.phrases if p.strength == best][-1]


def _stop_object(clause: _Clause) -> Phrase | None:
    after = [p for p in clause.phrases if p.start >= clause.cue_end]
    return after[0] if after else None


def _display(clause: _Clause, phrase: Phrase, max_words: int = 9) -> str:
    """The phrase and the prepositional chain right after it: 'the table under the mirror'."""
    end = phrase.end
    for nxt in clause.phrases:
        gap = clause.tokens[end : nxt.start]
        if nxt.start < end:
            continue
        if (
            0 < len(gap) <= 3
            and all(g in PREPS for g in gap)
            and nxt.end - phrase.start <= max_words
        ):
            end = nxt.end
        else:
            break
    return " ".join(clause.tokens[phrase.start : end])


def _is_anaphora(clause: _Clause, phrase: Phrase) -> bool:
    """'this room', or a bare 'the room' ending the clause: the place named before."""
    words = phrase.tokens
    if len(words) != 2 or words[1] not in ANAPHORA_NOUNS:
        return False
    return words[0] in ("this", "that") or (words[0] == "the" and phrase.end == len(clause.tokens))


def _place_before(clauses: Sequence[_Clause], index: int) -> tuple[_Clause, Phrase] | None:
    """The stop object or destination of the nearest earlier clause that names a place."""
    for k in range(index - 1, max(index - 4, -1), -1):
        c = clauses[k]
        phrase = _stop_object(c) if c.stop else None
        phrase = phrase or _destination(c)
        if phrase is not None:
            return _resolve_anaphora(clauses, k, phrase)
    return None


def _resolve_anaphora(
    clauses: Sequence[_Clause], index: int, phrase: Phrase
) -> tuple[_Clause, Phrase]:
    if _is_anaphora(clauses[index], phrase):
        for k in range(index - 1, -1, -1):
            c = clauses[k]
            if c.phrases and not _is_anaphora(c, c.phrases[-1]):
                return c, c.phrases[-1]
    return clauses[index], phrase


# A goal named up front and referred back to by the stop ("Your destination is the office
# chair in the study. ... stop when you reach it."): "it" is the goal, not the last room.
_GOAL_STATEMENT = re.compile(
    r"^\s*(?:your (?:goal|destination|target) is|find|go to|head to|make your way to)\s+"
    r"((?:the|a|an) [^.,;]+)",
    re.IGNORECASE,
)


def _goal_statement(instruction: str) -> str | None:
    first = normalize_instruction(instruction).split(".", 1)[0]
    match = _GOAL_STATEMENT.match(first)
    return match.group(1).strip() if match else None


def extract_final_target(instruction: str) -> str:
    """The place where the instruction ends, as a short phrase ("the corner of the bar")."""
    clauses = [_analyse(c) for c in split_clauses(instruction)]
    if not clauses:
        return NOT_SPECIFIED
    level = max(c.stop for c in clauses)
    chosen: tuple[_Clause, Phrase] | None = None
    last_stop = -1
    if level > 0:
        last_stop = max(i for i, c in enumerate(clauses) if c.stop == level)
        obj = _stop_object(clauses[last_stop])
        goal = _goal_statement(instruction)
        if obj is None and goal is not None and "it" in clauses[last_stop].tokens:
            return goal
        if obj is not None and not _is_gerund(obj.tokens[-1]):
            chosen = _resolve_anaphora(clauses, last_stop, obj)
        else:
            chosen = _place_before(clauses, last_stop)
    # A motion into a new place after the stop (or with no stop at all) is where it ends.
    for c in clauses[last_stop + 1 :]:
        dest = _destination(c)
        moving = c.tokens and (c.tokens[0] in MOTION_VERBS or c.tokens[0] in STRONG_INTROS)
        if dest is not None and (last_stop < 0 or (moving and dest.strength >= 1)):
            chosen = (c, dest)
    if chosen is None:
        chosen = _place_before(clauses, len(clauses))
    if chosen is None:
        return NOT_SPECIFIED
    return _display(*chosen)


def extract_directions(instruction: str) -> tuple[str, ...]:
    """Turn, straight and stairs words in the order they occur, repeats merged."""
    text = normalize_instruction(instruction)
    events: list[tuple[int, str]] = []
    for m in _TURN.finditer(text):
        mods = m.group(1).split()
        side = m.group(2)
        if any(w in ("slight", "slightly", "soft") for w in mods):
            events.append((m.start(), f"slight {side}"))
        elif any(w in ("sharp", "hard") for w in mods):
            events.append((m.start(), f"sharp {side}"))
        else:
            events.append((m.start(), side))
    events += [(m.start(), "around") for m in _AROUND.finditer(text)]
    events += [(m.start(), "straight") for m in _STRAIGHT.finditer(text)]
    for m in _STAIRS.finditer(text):
        word = m.group(1) or ("up" if m.group(2) == "upstairs" else "down")
        events.append((m.start(), f"{word} the stairs"))
    out: list[str] = []
    for _, word in sorted(events):
        if not out or out[-1] != word:
            out.append(word)
    return tuple(out)


def _short(text: str, max_words: int = 4) -> str:
    words = [w for w in text.split() if w not in DETS]
    return " ".join(words[:max_words])


def extract_landmarks(instruction: str) -> tuple[str, ...]:
    """Every named place or object in order, without determiners, repeats dropped."""
    seen: list[str] = []
    for clause in split_clauses(instruction):
        for phrase in chunk(tokenize(clause)):
            text = _short(phrase.text)
            if text and text not in seen:
                seen.append(text)
    return tuple(seen)


def format_directions(directions: Sequence[str], max_items: int = 5) -> str:
    if not directions:
        return NOT_SPECIFIED
    items = list(directions[:max_items]) + (["..."] if len(directions) > max_items else [])
    return ", then ".join(items)


def format_pattern(landmarks: Sequence[str], final_target: str, max_items: int = 6) -> str:
    items = list(landmarks)
    final = _short(final_target) if final_target != NOT_SPECIFIED else ""
    if final:
        while items and items[-1] in final:  # "toilet" is part of "little room with toilet"
            items.pop()
        items = [x for x in items if x != final] + [final]
    if len(items) > max_items:
        items = items[:2] + ["..."] + items[-(max_items - 3) :]
    return " -> ".join(items) if items else NOT_SPECIFIED


def rule_schema(instruction: str) -> NavigationSchema:
    """The rule-based schema: no model, deterministic, microseconds."""
    directions = extract_directions(instruction)
    target = extract_final_target(instruction)
    landmarks = extract_landmarks(instruction)
    return NavigationSchema(
        primary_dir=format_directions(directions),
        final_target=target,
        nav_pattern=format_pattern(landmarks, target),
        directions=directions,
        landmarks=landmarks,
        source="rules",
    )
