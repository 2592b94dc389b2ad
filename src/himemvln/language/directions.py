"""The one direction vocabulary: turn keys, their angles, and how text names them.

A turn key is one of :data:`TURNS`. The episode writer (``datasets/route.py``) picks the key of a
heading change with :func:`turn_of_angle` and the bands below; the readers give a key its angle
with :data:`TURN_ANGLES_DEG`, the middle of the writer's band (45 degrees for "slight", where the
writer says "slight" from 35 up to 60), so an instruction the writer made is read back as the turn
it was made from. Angles are degrees counter-clockwise (left positive), as everywhere in the
project.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Literal

Turn = Literal[
    "straight", "slight_left", "slight_right", "left", "right", "sharp_left", "sharp_right",
    "around",
]  # fmt: skip
TURNS: tuple[Turn, ...] = (
    "straight", "slight_left", "slight_right", "left", "right", "sharp_left", "sharp_right",
    "around",
)  # fmt: skip

# The writer's bands (|heading change| in degrees): below STRAIGHT_BELOW no turn is said,
# below SLIGHT_BELOW "slight", below SHARP_FROM a plain turn, from SHARP_FROM on "sharp" (or
# "around" for the first turn, made on the spot). These are the values every cached house
# split was written with; changing them changes the episodes.
STRAIGHT_BELOW_DEG = 35.0
SLIGHT_BELOW_DEG = 60.0
SHARP_FROM_DEG = 135.0

TURN_ANGLES_DEG: Mapping[Turn, float] = {
    "straight": 0.0,
    "slight_left": 45.0,
    "left": 90.0,
    "sharp_left": 150.0,
    "around": 180.0,
    "sharp_right": -150.0,
    "right": -90.0,
    "slight_right": -45.0,
}


def turn_angle(key: Turn) -> float:
    """The angle of a turn key in radians, counter-clockwise (left positive), in (-pi, pi]."""
    return math.radians(TURN_ANGLES_DEG[key])


def turn_words(key: str) -> str:
    """How a key reads in a schema's PrimaryDir: "slight_left" -> "slight left"."""
    return key.replace("_", " ")


def turn_of_angle(
    degrees: float,
    *,
    initial: bool = False,
    straight_below: float = STRAIGHT_BELOW_DEG,
    slight_below: float = SLIGHT_BELOW_DEG,
    sharp_from: float = SHARP_FROM_DEG,
) -> Turn:
    """The key of a heading change (degrees, CCW positive, already wrapped to [-180, 180])."""
    mag = abs(degrees)
    left = degrees > 0
    if mag < straight_below:
        return "straight"
    if mag < slight_below:
        return "slight_left" if left else "slight_right"
    if mag < sharp_from:
        return "left" if left else "right"
    if initial:
        return "around"
    return "sharp_left" if left else "sharp_right"


# -- how text names a direction ----------------------------------------------------------------
SLIGHT_WORDS = frozenset("slight slightly soft bear veer curve curving angle diagonal".split())
SHARP_WORDS = frozenset("sharp sharply hard".split())
SIDES: tuple[Turn, ...] = ("left", "right")
# Verbs after which "left"/"right" is a way to go ("turn left", "make a hard right").
TURN_VERBS = (
    "turn turning turns take make hang go head bear veer curve walk move proceed continue exit "
    "then veering bearing heading going walking moving face spin swing step"
).split()
# Words allowed between such a verb and the side ("take a sharp left", "turn 90 degrees left").
_TURN_GAP = (
    "a an the to your slight slightly sharp sharply hard soft immediate immediately quick "
    "first second third next little another again 90 ninety 45 forty-five degree degrees "
    "off over around back yourself toward towards and"
).split()
_TURN = re.compile(
    r"\b(" + "|".join(TURN_VERBS) + r")\b((?:\s+(?:" + "|".join(_TURN_GAP) + r"))*)"
    r"\s+(left|right)\b(?!\s+(?:of|side|hand side|wall|door|doorway|hallway|hall)\b)"
)
_BARE_TURN = re.compile(r"(?:^|[.,;:]\s*)(left|right)\b")  # "... stairs, left, then ..."
# "head down the corridor to the left": a way to go, unless it says of what ("to the left of").
_TO_SIDE = re.compile(
    r"\b(?:go|goes|head|walk|turn|continue|proceed|move|step|veer|bear|curve|exit|leave)\b"
    r"(?:\s+[a-z0-9'\-]+){0,5}?\s+(?:to|towards|toward)\s+(?:the|your)\s+(left|right)\b"
    r"(?!\s+(?:of|side|hand side)\b)"
)
# "walk right by the chairs" is "walk just by them", not a turn.
_JUST = frozenset(
    "by next in before after behind beside there here up outside inside at where".split()
)
_PLAIN_MOTION = frozenset(
    "walk go step move head proceed continue then walking going moving heading".split()
)
_AROUND = re.compile(
    r"\b(?:turn|turning|spin|spinning|swing|face|facing|go|head|walk)\s+(?:yourself\s+|"
    r"all the way\s+|back\s+)?around\b(?!\s+(?:the|a|an|this|that|it|them|to the)\b)"
    r"|\bu-?turn\b|\babout[- ]face\b|\bface the other way\b|\bturn back\b|\b180\b"
)
_STRAIGHT = re.compile(r"\b(straight|forward|forwards|ahead)\b(?!\s+of\b)")
# Up to three words between the verb and the stairs, none of them another way to go.
_STAIR_GAP = (
    r"(?:\s+(?!(?:and|then|turn|hall|hallway|corridor|room|passage|path|walkway|aisle|ramp"
    r"|until|past|at|toward|towards|into|to|before|after|by)\b)[a-z0-9'\-]+){0,4}?"
)
_STAIRS = re.compile(
    r"\b(up|down|climb|climbing|descend|descending|ascend|ascending)"
    + _STAIR_GAP
    + r"\s+(?:stairs|stair|steps|step|staircase|stairway|stairwell)\b|\b(upstairs|downstairs)\b"
    r"|\b(climb|climbing|descend|descending|ascend|ascending)\s+(?:them|it)\b"
)
_AROUND_NEEDLES = ("around", "turn", "face", "180")  # cheap tests before the regex
_STAIR_NEEDLES = ("stair", "step", "climb", "scend")
_UP_WORDS = frozenset("up climb climbing ascend ascending upstairs".split())


def _turn_key(modifiers: str, side: str) -> Turn:
    words = set(modifiers.split())
    if words & SLIGHT_WORDS:
        return "slight_left" if side == "left" else "slight_right"
    if words & SHARP_WORDS:
        return "sharp_left" if side == "left" else "sharp_right"
    return "left" if side == "left" else "right"


def _side_events(text: str) -> list[tuple[int, str]]:
    """The left/right turns of a text: verb + side, "to the left" after a verb, a bare side."""
    events: list[tuple[int, str]] = []
    covered: list[tuple[int, int]] = []
    for m in _TURN.finditer(text):
        after = text[m.end() :].split(maxsplit=1)
        if m.group(1) in _PLAIN_MOTION and not m.group(2).strip() and m.group(3) == "right":
            if after and after[0] in _JUST:
                continue
        events.append((m.start(), _turn_key(m.group(1) + " " + m.group(2), m.group(3))))
        covered.append((m.start(), m.end()))
    for m in _TO_SIDE.finditer(text):
        if not any(a <= m.start(1) < b for a, b in covered):
            events.append((m.start(1), m.group(1)))
            covered.append((m.start(1), m.end(1)))
    for m in _BARE_TURN.finditer(text):
        if not any(a <= m.start(1) < b for a, b in covered):
            events.append((m.start(1), m.group(1)))
    return events


def direction_events(text: str) -> list[tuple[int, str]]:
    """(character offset, key) of every direction normalised ``text`` names, in order.

    Keys are turn keys or "up the stairs" / "down the stairs". A side a thing is on ("the door
    on your left") is not a direction to take.
    """
    events: list[tuple[int, str]] = []
    if "left" in text or "right" in text:
        events += _side_events(text)
    if any(w in text for w in _AROUND_NEEDLES):
        events += [(m.start(), "around") for m in _AROUND.finditer(text)]
    if "straight" in text or "forward" in text or "ahead" in text:
        events += [(m.start(), "straight") for m in _STRAIGHT.finditer(text)]
    for m in _STAIRS.finditer(text) if any(w in text for w in _STAIR_NEEDLES) else ():
        word = m.group(1) or m.group(2) or m.group(3)
        events.append((m.start(), "up the stairs" if word in _UP_WORDS else "down the stairs"))
    return sorted(events)


def primary_directions(text: str) -> tuple[str, ...]:
    """The directions of an instruction in order, as PrimaryDir words; a repeated turn is kept
    ("left, left, left" is three turns), a repeated straight, around or stairs merged."""
    out: list[str] = []
    for _, key in direction_events(text):
        word = turn_words(key)
        if out and out[-1] == word and (key not in TURNS[1:] or key == "around"):
            continue
        out.append(word)
    return tuple(out)


def clause_direction(text: str) -> tuple[Turn | None, bool, str | None]:
    """(turn key, whether it is a turn to make, "up"/"down" for stairs) of one clause.

    A turn the clause tells the walker to make comes first; else a side a landmark is on ("past
    the cabinet on your left": ``left``, not a turn); else "straight" for straight/forward/ahead.
    """
    events = direction_events(text)
    vertical = next((k.split()[0] for _, k in events if k.endswith("stairs")), None)
    turns = [k for _, k in events if k in TURNS and k != "straight"]
    if turns:
        return turns[0], True, vertical
    for side in SIDES:
        if re.search(rf"\b{side}(?:most)?\b", text):
            return side, False, vertical
    if any(k == "straight" for _, k in events):
        return "straight", False, vertical
    return None, False, vertical
