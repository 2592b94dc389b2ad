"""Split an R2R instruction into ordered sub-instructions with direction cues and landmarks.

Rules, not a parser: R2R instructions are short imperative chains ("Walk past the sofa, turn
left into the hallway and stop at the bed"), so clauses start at sentence ends, at commas,
at "and"/"then" before a motion verb or path preposition, and at a motion verb that follows a
content word without a conjunction ("At the top of the stairs turn right"). Landmarks are the
runs of content words between function words ("past the large clock" -> "large clock");
relational nouns (end, corner, side, ...) and generic ones (room, area) are dropped, because
what the agent can match against perception is the object or room they are attached to.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from himemvln.core import wrap_angle_positive

# Typos and split compounds seen in R2R; applied to the lowercased text.
_FIXES: tuple[tuple[str, str], ...] = (
    (r"\bpassed\b", "past"), (r"\bwlk\b", "walk"), (r"\bstrait\b", "straight"),
    (r"\bdinning\b", "dining"), (r"\bint he\b", "in the"), (r"\bdoor way\b", "doorway"),
    (r"\bbed room\b", "bedroom"), (r"\bbath room\b", "bathroom"), (r"\bentry way\b", "entryway"),
    (r"\bstair well\b", "stairwell"), (r"\bwash room\b", "washroom"), (r"\bup stairs\b", "upstairs"),
    (r"\bdown stairs\b", "downstairs"), (r"\bt\.v\.", "tv"), (r"\bleft-?most\b", "leftmost"),
    (r"\bright-?most\b", "rightmost"),
)  # fmt: skip

MOTION_VERBS = frozenset(
    "walk go turn take make stop wait enter exit leave head continue follow keep pass proceed "
    "climb descend move stand travel cross face veer bear step approach circle".split()
)
# Verbs that start a new clause even without "and"/"," before them ("...bar turn left").
STRONG_VERBS = frozenset(
    "walk go turn take make stop wait enter exit leave continue follow climb stand proceed "
    "travel cross".split()
)
STOP_VERBS = frozenset({"stop", "wait", "stand"})
TURN_VERBS = frozenset({"turn", "take", "make", "go", "head", "bear", "veer", "face"})
# Words after which a verb form is a noun ("a right turn", "the exit").
_NOUN_CONTEXT = frozenset(
    "a an the this that right left sharp slight hard first second third next last u".split()
)
# Verbs after these are not imperatives ("once you enter the room", "there will be").
_NO_SPLIT_AFTER = frozenset({"you", "will", "can", "to", "should", "would"})
CLAUSE_CONNECTORS = frozenset({"and", "then", "now", "once", "immediately", "again", "also"})
PATH_PREPOSITIONS = frozenset(
    "past through towards toward into onto to across along around down up by near beside "
    "between inside outside under over behind in at on out from alongside until opposite "
    "beyond".split()
)
DIRECTION_WORDS = frozenset(
    "left right straight forward forwards ahead around back leftmost rightmost upstairs "
    "downstairs".split()
)
# Relational and generic nouns: not matchable landmarks on their own.
RELATIONAL = frozenset(
    "end corner side top bottom edge middle front center centre inside outside way entrance "
    "threshold part direction set flight level foot half rest edge front".split()
)
GENERIC = frozenset("room area place spot thing one space location level".split())
TRAILING_GENERIC = frozenset("area space section part level".split())  # "kitchen area"
STOPWORDS = frozenset(
    """a an the this that these those your you you'll you're it its it's there here their
    them they we i me my of for with and or but then so if when once until while as than
    is are be being been will would should can can't could do does don't get gets got see
    sees find reach reaching reached keep going all way just very really more much few
    some any each other another again also now immediately slightly slight little hard
    sharp first second third fourth next last final few several many two three four five
    where which who what whose there's that's is almost about directly right left
    straight forward forwards ahead around back up down over under near next to into
    onto towards toward past through across along by beside between inside outside in
    at on out from behind alongside before after far side anymore not no one's yourself
    way ready enter enters entered exit leave stop wait continue make take turn walk go
    head follow pass proceed climb descend move stand travel cross face veer bear step
    approach circle keeping walking going taking turning heading continuing following
    passing entering exiting leaving standing stopping waiting moving making so until
    front leftmost rightmost upstairs downstairs off even still only leading placed ends
    says opposite beyond which that bit""".split()
)
ADJECTIVES = frozenset(
    """white black red brown blue green yellow grey gray gold golden silver wooden wood
    glass metal large small big little long short tall wide narrow open closed double
    round square sliding french tiled tile carpeted dark light huge tiny low high
    glass-paneled bright marble stone brick lower upper""".split()
)

DIRECTION_ANGLES: dict[str, float] = {
    "straight": 0.0,
    "slight_left": math.radians(45),
    "left": math.radians(90),
    "around": math.pi,
    "right": math.radians(270),
    "slight_right": math.radians(315),
}


@dataclass(frozen=True)
class SubInstruction:
    """One step of the route: what to do, which way, and what to look for.

    ``direction`` is a key of :data:`DIRECTION_ANGLES`; ``turn`` says it is an explicit turn
    to execute ("turn left", "take a right") rather than a side a landmark is on ("the door
    on your left"). ``vertical`` is "up"/"down" for stairs. ``inherited`` marks a stop clause
    without a landmark of its own ("... and wait") that took the previous target.
    """

    text: str
    verb: str | None
    direction: str | None
    turn: bool
    landmarks: tuple[str, ...]
    relation: str | None = None
    is_stop: bool = False
    vertical: str | None = None
    inherited: bool = False

    @property
    def angle(self) -> float | None:
        """The cue's angle, radians CCW from the heading (left = pi/2), or None."""
        if self.direction is None:
            return None
        return wrap_angle_positive(DIRECTION_ANGLES[self.direction])


@dataclass(frozen=True)
class ParsedInstruction:
    text: str
    subs: tuple[SubInstruction, ...] = field(default_factory=tuple)

    @property
    def final_target(self) -> str | None:
        """The last landmark of the route: what the agent should stop at."""
        for sub in reversed(self.subs):
            if sub.landmarks:
                return sub.landmarks[-1]
        return None

    @property
    def landmarks(self) -> tuple[str, ...]:
        return tuple(lm for sub in self.subs for lm in sub.landmarks)


_TOKEN = re.compile(r"[a-z]+(?:['-][a-z]+)*|,|\d+")


def normalise(text: str) -> str:
    text = text.lower().replace("’", "'")
    text = re.sub(r"\.(?=[a-z])", ". ", text)  # "bed lamp.turn left"
    for pattern, repl in _FIXES:
        text = re.sub(pattern, repl, text)
    return text


def sentences(text: str) -> list[list[str]]:
    out = []
    for chunk in re.split(r"[.!?;:\n]+", text):
        tokens = _TOKEN.findall(chunk)
        if tokens:
            out.append(tokens)
    return out


def _starts_clause(tokens: list[str], i: int) -> bool:
    """Whether a clause starts at token ``i`` (not the first of its sentence)."""
    tok, prev = tokens[i], tokens[i - 1]
    if prev == ",":
        return tok != ","
    nxt = tokens[i + 1] if i + 1 < len(tokens) else ""
    if tok in ("and", "then"):
        after = (
            nxt if nxt not in ("then", "and") else (tokens[i + 2] if i + 2 < len(tokens) else "")
        )
        return after in MOTION_VERBS or (tok == "then" and bool(after))
    # "turn" after "a right" is a noun; "walk" after "and" was split at the "and".
    return tok in STRONG_VERBS and prev not in _NOUN_CONTEXT | _NO_SPLIT_AFTER | CLAUSE_CONNECTORS


def split_clauses(tokens: list[str]) -> list[list[str]]:
    clauses: list[list[str]] = [[]]
    for i, tok in enumerate(tokens):
        if i > 0 and _starts_clause(tokens, i) and clauses[-1]:
            clauses.append([])
        if tok != ",":
            clauses[-1].append(tok)
    return [c for c in clauses if c]


def _strip_connectors(words: list[str]) -> list[str]:
    while words and words[0] in CLAUSE_CONNECTORS:
        words = words[1:]
    while words and words[-1] in CLAUSE_CONNECTORS | {"to"}:
        words = words[:-1]
    return words


def _is_standalone(words: list[str]) -> bool:
    """A clause that can stand as a step: a verb or direction, or a path to a landmark
    ("through the den"); a bare "once out" is not one."""
    head = words[:3]
    if any(w in MOTION_VERBS or w in DIRECTION_WORDS for w in head):
        return True
    return (
        words[0] in PATH_PREPOSITIONS
        and words[0] not in ("in", "on", "at", "of")
        and any(_clean_landmark(p) for _, p in _phrases(words))
    )


def _direction(words: list[str]) -> tuple[str | None, bool, str | None]:
    """(direction key, explicit turn?, vertical) of a clause."""
    text = " ".join(words)
    vertical = None
    if re.search(r"\bup\b(?:\s+\w+){0,3}\s+(?:stairs|staircase|steps|stairway)|\bupstairs\b", text):
        vertical = "up"
    elif re.search(
        r"\bdown\b(?:\s+\w+){0,3}\s+(?:stairs|staircase|steps|stairway)|"
        r"\bdownstairs\b",
        text,
    ):
        vertical = "down"
    # "turn left", "take a sharp right", "go to your left" — not "walk through the left door".
    verb_near = (
        r"\b(?:turn|take|make|go|head|bear|veer|exit|walk|then)\s+"
        r"(?:(?:a|an|the|first|second|next|sharp|hard|quick|immediate|immediately)\s+)*"
        r"(?:to\s+(?:the|your)\s+)?"
    )
    # "turn around" is a U-turn; "walk around the corner" is not.
    if re.search(
        r"\b(?:turn|spin)\s+(?:back|around)\b|\b(?:go|head|walk)\s+back\b|\bu-?turn\b", text
    ):
        return "around", True, vertical
    for side in ("left", "right"):
        if re.search(rf"\b(?:slight|slightly|bear|veer)\s+(?:to\s+the\s+)?{side}\b", text):
            return f"slight_{side}", True, vertical
    for side in ("left", "right"):
        if re.search(verb_near + rf"{side}\b(?!\s+(?:of|side)\b)", text) or re.search(
            rf"^\s*{side}\b", text
        ):
            return side, True, vertical
    for side in ("left", "right"):
        if re.search(rf"\b{side}(?:most)?\b", text):
            return side, False, vertical
    if re.search(r"\b(?:straight|forward|forwards|ahead)\b", text):
        return "straight", False, vertical
    return None, False, vertical


def _phrases(words: list[str]) -> list[tuple[str | None, str]]:
    """(preposition before it, noun phrase) for each run of content words."""
    out: list[tuple[str | None, str]] = []
    run: list[str] = []
    prep: str | None = None
    last_prep: str | None = None
    for w in [*words, "."]:
        content = w not in STOPWORDS and w != "." and not w.isdigit() and "'" not in w
        if content:
            if not run:
                prep = last_prep
            run.append(w)
            continue
        if run:
            out.append((prep, " ".join(run)))
            run = []
        if w in PATH_PREPOSITIONS:
            last_prep = w
    return out


def _clean_landmark(phrase: str) -> str | None:
    words = [w for w in phrase.split() if w not in RELATIONAL]
    # "kitchen area" -> "kitchen", but "sitting area" stays a compound.
    while len(words) > 1 and words[-1] in TRAILING_GENERIC and not words[-2].endswith("ing"):
        words = words[:-1]
    if not words or (len(words) == 1 and words[0] in GENERIC):
        return None
    if all(w in ADJECTIVES for w in words):
        return None
    return " ".join(words)


def landmarks_of(text: str) -> tuple[str, ...]:
    """The landmarks of a free phrase (e.g. the Globaler's FinalTarget, "the piano")."""
    return parse_clause(_TOKEN.findall(normalise(text))).landmarks


def parse_clause(words: list[str]) -> SubInstruction:
    verb = next((w for w in words if w in MOTION_VERBS), None)
    direction, turn, vertical = _direction(words)
    landmarks: list[str] = []
    relation = None
    for prep, phrase in _phrases(words):
        lm = _clean_landmark(phrase)
        if lm and lm not in landmarks:
            landmarks.append(lm)
            relation = relation or prep
    is_stop = any(w in STOP_VERBS for w in words) or (verb is None and "there" in words)
    return SubInstruction(
        " ".join(words), verb, direction, turn, tuple(landmarks), relation, is_stop, vertical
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
    """The ordered sub-instructions of ``text`` (deterministic; never raises)."""
    pending: list[str] = []  # a verbless fragment waiting to be joined to the next clause
    clauses: list[list[str]] = []
    for sent in sentences(normalise(text)):
        for raw in split_clauses(sent):
            words = _strip_connectors(raw)
            if not words:
                continue
            if pending:
                words, pending = pending + words, []
            if _is_standalone(words) or not clauses:
                if not _is_standalone(words) and not any(w in MOTION_VERBS for w in words):
                    pending = words  # "at the top of the stairs" + "turn right"
                    continue
                clauses.append(words)
            else:
                clauses[-1] = clauses[-1] + words  # a list continued after a comma
    if pending:
        clauses.append(pending)
    subs = [parse_clause(c) for c in clauses]
    if len(subs) == 1:
        subs = _split_single(subs[0])
    for i, sub in enumerate(subs):
        if sub.is_stop and not sub.landmarks and i > 0:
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
    return ParsedInstruction(text, tuple(subs))
