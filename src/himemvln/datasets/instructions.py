"""R2R-style instructions from a structured description of a route.

A route is described by what a person giving directions would use: the rooms left and entered,
the turn at each decision point, landmarks seen along the way (and on which side) and the final
target object with its room and a spatial relation. :func:`write_instruction` turns that into
one of many phrasings, so a navigator cannot key on a template: verbs and nouns have synonyms,
segments join into one or several sentences, landmarks are named in several constructions and
the target sometimes comes first or is followed by a closing sentence ("That's where you will
wait."). The writer only says what the description holds, so an instruction is as true as its
description (``datasets.route`` builds that from the path geometry): it may leave a landmark or
a slight turn out, but never adds one.

Every word the writer can produce comes from the upper-case phrase tables below, which is what
lets :func:`vocabulary` be a fixed, global word list for ``instruction_tokens``.

The writer keeps itself to R2R's register: an instruction gets a word target drawn around
R2R's length and one of four registers (terse: rooms and turns only, up to landmark-rich); one
over its target is written again in the next terser register.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import cache
from typing import Literal

import numpy as np

from himemvln.language.directions import TURNS, Turn  # the one turn vocabulary
from himemvln.language.rooms import ROOM_NAMES  # the one room-name table

Side = Literal["left", "right", "ahead"]
Relation = Literal["next_to", "in_front_of", "between"]

RELATIONS: tuple[str, ...] = ("next_to", "in_front_of", "between")


@dataclass(frozen=True)
class Landmark:
    """An object seen from the path: its class, the side it is on while passing it (``ahead``:
    in front, at the end of the leg) and its closest distance to the path in metres."""

    category: str
    side: Side
    room: str = ""
    distance: float = 0.0


@dataclass(frozen=True)
class RouteSegment:
    """One leg between decision points.

    ``turn`` is made at the point that starts the leg (for the first leg: relative to the start
    heading). The leg runs in ``room`` and, when ``room_entered`` is set, ends by crossing a
    doorway into that room. ``turn_landmark`` is an object right at the turn ("turn left at
    the lamp"); ``landmarks`` are passed along the leg, in path order.
    """

    turn: Turn
    room: str
    length: float
    room_entered: str | None = None
    landmarks: tuple[Landmark, ...] = ()
    turn_landmark: Landmark | None = None

    def __post_init__(self) -> None:
        if self.turn not in TURNS:
            raise ValueError(f"RouteSegment.turn must be one of {TURNS}, got {self.turn!r}")
        if not self.room:
            raise ValueError("RouteSegment.room must name the room kind the leg runs in")

    @property
    def end_room(self) -> str:
        return self.room_entered if self.room_entered is not None else self.room


@dataclass(frozen=True)
class TargetDescription:
    """Where the route ends: ``relation`` the ``category`` object (in ``room``); ``between``
    needs ``other_category``."""

    category: str
    room: str
    relation: Relation = "next_to"
    other_category: str | None = None

    def __post_init__(self) -> None:
        if self.relation not in RELATIONS:
            raise ValueError(
                f"TargetDescription.relation must be one of {RELATIONS}, got {self.relation!r}"
            )
        if self.relation == "between" and not self.other_category:
            raise ValueError("TargetDescription: relation 'between' needs other_category")


@dataclass(frozen=True)
class RouteDescription:
    """What an instruction may say about a path, in order."""

    start_room: str
    segments: tuple[RouteSegment, ...]
    target: TargetDescription

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("RouteDescription.segments is empty: a route has at least one leg")
        room = self.start_room
        for i, seg in enumerate(self.segments):
            if seg.room != room:
                raise ValueError(
                    f"RouteDescription.segments[{i}].room is {seg.room!r} but the previous leg "
                    f"ends in {room!r}: legs must chain"
                )
            room = seg.end_room

    @property
    def end_room(self) -> str:
        return self.segments[-1].end_room

    def rooms(self) -> tuple[str, ...]:
        """Rooms in the order they are visited (start room first)."""
        out = [self.start_room]
        out += [s.room_entered for s in self.segments if s.room_entered is not None]
        return tuple(out)

    def landmarks(self) -> tuple[Landmark, ...]:
        out: list[Landmark] = []
        for seg in self.segments:
            if seg.turn_landmark is not None:
                out.append(seg.turn_landmark)
            out.extend(seg.landmarks)
        return tuple(out)


@dataclass(frozen=True)
class WrittenInstruction:
    """An instruction and the facts of the route it names (so tests can check it is true)."""

    text: str
    turns: tuple[str, ...] = ()
    landmarks: tuple[str, ...] = ()
    rooms: tuple[str, ...] = ()
    target: str = ""


# --- phrase tables: every word an instruction can contain is in one of these ---------------

HALLWAY_KINDS = frozenset({"hallway", "corridor", "hall"})

# The first name of each class is the class itself; synonyms never collide with another class.
CATEGORY_NAMES: dict[str, tuple[str, ...]] = {
    "sofa": ("sofa", "couch"),
    "armchair": ("armchair",),
    "tv": ("tv", "television"),
    "coffee table": ("coffee table",),
    "plant": ("plant", "potted plant"),
    "fridge": ("fridge", "refrigerator"),
    "stove": ("stove", "cooker"),
    "oven": ("oven",),
    "sink": ("sink",),
    "counter": ("counter", "kitchen counter"),
    "bed": ("bed",),
    "nightstand": ("nightstand", "bedside table"),
    "wardrobe": ("wardrobe",),
    "dresser": ("dresser", "chest of drawers"),
    "toilet": ("toilet",),
    "bathtub": ("bathtub", "tub"),
    "shower": ("shower",),
    "dining table": ("dining table",),
    "chair": ("chair",),
    "desk": ("desk",),
    "office chair": ("office chair",),
    "bookshelf": ("bookshelf", "bookcase"),
    "lamp": ("lamp", "floor lamp"),
    "rug": ("rug",),
    "cabinet": ("cabinet",),
    "washing machine": ("washing machine", "washer"),
    "dryer": ("dryer",),
    "mirror": ("mirror",),
    "piano": ("piano",),
    "fireplace": ("fireplace",),
    "shelf": ("shelf", "shelves"),
    "side table": ("side table", "end table"),
    "clock": ("clock",),
    "painting": ("painting", "picture"),
    "vase": ("vase",),
    "stool": ("stool",),
    "bench": ("bench",),
    "dishwasher": ("dishwasher",),
    "microwave": ("microwave",),
    "island": ("kitchen island", "island"),
    "trash can": ("trash can", "bin"),
    "tv stand": ("tv stand", "television stand"),
    "coat rack": ("coat rack",),
    "shoe rack": ("shoe rack",),
    "towel rack": ("towel rack",),
    "washbasin": ("washbasin", "basin"),
}

MOVE_VERBS = ("walk", "walk", "go", "head", "proceed", "move")  # "walk" twice: R2R's favourite
CONTINUE_VERBS = ("continue", "keep walking", "keep going", "walk", "go", "head")
STOP_VERBS = ("stop", "wait", "stand", "come to a stop", "stop and wait")

TURN_PHRASES: dict[str, tuple[str, ...]] = {
    "left": (
        "turn left",
        "take a left",
        "make a left",
        "turn to your left",
        "go left",
        "turn to the left",
        "make a left turn",
        "hang a left",
    ),
    "right": (
        "turn right",
        "take a right",
        "make a right",
        "turn to your right",
        "go right",
        "turn to the right",
        "make a right turn",
        "hang a right",
    ),
    "slight_left": (
        "bear left",
        "veer left",
        "turn slightly left",
        "go slightly left",
        "make a slight left",
        "turn slight left",
        "curve to the left",
    ),
    "slight_right": (
        "bear right",
        "veer right",
        "turn slightly right",
        "go slightly right",
        "make a slight right",
        "turn slight right",
        "curve to the right",
    ),
    "sharp_left": (
        "make a sharp left",
        "turn sharply left",
        "make a hard left",
        "take a sharp left",
        "turn hard left",
    ),
    "sharp_right": (
        "make a sharp right",
        "turn sharply right",
        "make a hard right",
        "take a sharp right",
        "turn hard right",
    ),
    "around": (
        "turn around",
        "turn all the way around",
        "turn back around",
        "turn around to face the other way",
        "face the other way",
        "spin around",
        "make a u-turn",
    ),
    "straight": (
        "go straight",
        "walk straight ahead",
        "head forward",
        "walk forward",
        "go forward",
        "move straight ahead",
    ),
}

TURN_AT_LANDMARK = (
    "{turn} at the {lm}",
    "{turn} when you reach the {lm}",
    "{turn} once you get to the {lm}",
    "{turn} by the {lm}",
)
TURN_INTO_ROOM = (
    "{turn} into the {room}",
    "{turn} and enter the {room}",
    "{turn} to go into the {room}",
    "{turn} and go into the {room}",
)
LEAD_AT_LANDMARK = (
    "when you reach the {lm}, {turn}",
    "at the {lm}, {turn}",
    "once you get to the {lm}, {turn}",
)
LEAD_IN_ROOM = (
    "once you are in the {room}, {turn}",
    "when you get to the {room}, {turn}",
    "once inside the {room}, {turn}",
    "when you enter the {room}, {turn}",
    "once in the {room}, {turn}",
)

THROUGH_ROOM = ("{verb} through the {room}", "{verb} across the {room}")
THROUGH_HALL = (
    "{verb} down the {room}",
    "{verb} along the {room}",
    "{verb} through the {room}",
    "follow the {room}",
)
FORWARD = (
    "{verb} forward",
    "{verb} straight",
    "{verb} straight ahead",
    "keep going straight",
    "continue forward",
    "{verb} ahead",
)
TOWARDS = (
    "{verb} towards the {lm}",
    "{verb} toward the {lm}",
    "{verb} in the direction of the {lm}",
)
EXIT_ROOM = (
    "exit the {room}",
    "leave the {room}",
    "go out of the {room}",
    "walk out of the {room}",
    "step out of the {room}",
    "head out of the {room}",
)
ENTER_ROOM = (
    "enter the {room}",
    "go into the {room}",
    "walk into the {room}",
    "head into the {room}",
    "step into the {room}",
    "make your way into the {room}",
)
INTO_ROOM = (
    " into the {room}",
    " through the doorway into the {room}",
    " through the door into the {room}",
    " into the {room}",
)
UNTIL_ROOM = (
    "{verb} until you reach the {room}",
    "{verb} until you get to the {room}",
    "{verb} straight until you are in the {room}",
)
EXIT_INTO = (
    "exit the {room} into the {next}",
    "leave the {room} and enter the {next}",
    "go out of the {room} and into the {next}",
    "leave the {room} for the {next}",
    "walk out of the {room} into the {next}",
)

PASS_ONE = (" past the {lm}", " by the {lm}", ", passing the {lm}", " past the {lm}")
PASS_SIDE = (
    " past the {lm} on your {side}",
    " past the {lm} on the {side}",
    ", keeping the {lm} on your {side}",
    " with the {lm} to your {side}",
    " with the {lm} on your {side}",
    ", passing the {lm} on your {side}",
)
PASS_TWO = (
    " past the {a} and the {b}",
    " past the {a} and {b}",
    " by the {a} and the {b}",
    ", passing the {a} and the {b}",
)
BETWEEN = (" between the {a} and the {b}", ", going between the {a} and the {b}")

RELATION_PHRASES: dict[str, tuple[str, ...]] = {
    "next_to": ("next to", "beside", "by", "near", "close to", "right next to", "right by"),
    "in_front_of": ("in front of", "right in front of", "just in front of"),
    "between": ("between",),
}
STOP_AT = (
    "{stop} {rel} the {obj}",
    "{stop} {rel} the {obj} in the {room}",
    "{stop} when you are {rel} the {obj}",
    "{stop} once you are {rel} the {obj}",
)
STOP_AT_BETWEEN = (
    "{stop} between the {obj} and the {other}",
    "{stop} in between the {obj} and the {other}",
)
STOP_REACH = (
    "{stop} when you reach the {obj}",
    "{stop} once you reach the {obj}",
    "{stop} when you get to the {obj}",
)
STOP_SENTENCE_AFTER = (
    "That's where you will wait.",
    "Wait there.",
    "This is your goal.",
    "That is the end of the route.",
    "You are done.",
    "That's your destination.",
)
TARGET_FIRST = (
    "Your goal is the {obj} in the {room}.",
    "Go to the {obj} in the {room}.",
    "Your destination is the {obj} in the {room}.",
    "You are looking for the {obj} in the {room}.",
    "Find the {obj} in the {room}.",
)
STOP_BETWEEN_IT = "{stop} between it and the {other}"
STOP_AT_IT = ("{stop} {rel} it", "{stop} when you reach it", "{stop} once you are {rel} it")
NEXT_ROOM = "next {room}"
AGAIN = " again"
JOINERS = (", ", " and ", ", then ", " and then ", ", and ")
SENTENCE_OPENERS = ("", "", "", "", "Then ", "Next, ", "After that, ", "Now ")
WORDS_EXTRA = ("<PAD>", "<UNK>")  # VLN-CE R2R vocabulary style


WORDS_MEAN, WORDS_SD = 24.0, 8.0  # R2R val-unseen: 25 words on average, 8-43
# (odds of naming a landmark where one could be, odds of leaving a slight turn out, most
# landmark phrases in one instruction)
REGISTERS: tuple[tuple[float, float, int], ...] = (
    (0.0, 0.4, 0),
    (0.5, 0.3, 1),
    (0.6, 0.2, 2),
    (0.8, 0.1, 3),
)


class _Pick:
    """Random choices from a numpy Generator (so one seed gives one instruction)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def choice(self, options: Sequence[str]) -> str:
        return options[int(self.rng.integers(len(options)))]

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)


def _canon(name: str) -> str:
    return name.strip().lower().replace("_", " ")


def room_names(kind: str) -> tuple[str, ...]:
    """Names a room kind goes by (the kind itself when it has no synonyms)."""
    key = _canon(kind)
    return ROOM_NAMES.get(key, (key,))


def category_names(category: str) -> tuple[str, ...]:
    """Names an object class goes by; the first is the class itself."""
    key = _canon(category)
    return CATEGORY_NAMES.get(key, (key,))


def _is_hallway(kind: str) -> bool:
    return _canon(kind) in HALLWAY_KINDS


@dataclass
class _Clause:
    text: str
    lead: bool = False  # starts with a subordinate ("when you ...,"): begins a sentence
    bare: bool = False  # a turn and nothing else, so "into the kitchen" may follow


@dataclass
class _Composer:
    """Builds the clauses of one instruction and records the facts it names."""

    route: RouteDescription
    pick: _Pick
    detail: float  # probability of naming an optional landmark (short vs long instructions)
    drop_slight: float = 0.15  # probability of leaving a slight turn unsaid
    budget: int = 2  # landmark phrases left to say (keeps instructions R2R-short)
    last_turn: str | None = None  # the turn said last, if nothing was said since
    turns: list[str] = field(default_factory=list)
    landmarks: list[str] = field(default_factory=list)
    rooms: list[str] = field(default_factory=list)
    names: dict[str, str] = field(default_factory=dict)  # one name per room kind / class

    def _name(self, key: str, options: Sequence[str]) -> str:
        if key not in self.names:
            self.names[key] = self.pick.choice(options)
        return self.names[key]

    def wants_landmark(self) -> bool:
        """Whether to name a landmark here: while the budget lasts, with ``detail`` odds."""
        if self.budget <= 0 or not self.pick.chance(self.detail):
            return False
        self.budget -= 1
        return True

    def room(self, kind: str) -> str:
        self.rooms.append(_canon(kind))
        return self._name("room:" + _canon(kind), room_names(kind))

    def next_room(self, left: str, kind: str) -> str:
        """The room entered from ``left``: 'next bedroom' when both are bedrooms."""
        name = self.room(kind)
        return NEXT_ROOM.format(room=name) if _canon(left) == _canon(kind) else name

    def obj(self, lm: Landmark) -> str:
        self.landmarks.append(_canon(lm.category))
        return self.category(lm.category)

    def category(self, category: str) -> str:
        return self._name("object:" + _canon(category), category_names(category))

    def turn(self, turn: str) -> str:
        self.turns.append(turn)
        phrase = self.pick.choice(TURN_PHRASES[turn])
        if self.last_turn == turn:
            phrase += AGAIN  # "turn right, and turn right again": no walking in between
        self.last_turn = turn
        return phrase

    # -- landmarks along a leg ---------------------------------------------------------------

    def passing(self, seg: RouteSegment) -> str:
        """A modifier naming landmarks passed on the leg ('' when none is named)."""
        side_lms = [lm for lm in seg.landmarks if lm.side in ("left", "right")]
        if not side_lms or not self.wants_landmark():
            return ""
        lefts = [lm for lm in side_lms if lm.side == "left"]
        rights = [lm for lm in side_lms if lm.side == "right"]
        if lefts and rights and self.pick.chance(0.4):
            a, b = (lefts[0], rights[0]) if self.pick.chance(0.5) else (rights[0], lefts[0])
            return self.pick.choice(BETWEEN).format(a=self.obj(a), b=self.obj(b))
        if len(side_lms) >= 2 and side_lms[0].category != side_lms[1].category:
            if self.pick.chance(0.4):
                a, b = side_lms[0], side_lms[1]
                return self.pick.choice(PASS_TWO).format(a=self.obj(a), b=self.obj(b))
        lm = side_lms[int(self.pick.rng.integers(len(side_lms)))]
        if self.pick.chance(0.55):
            return self.pick.choice(PASS_SIDE).format(lm=self.obj(lm), side=lm.side)
        return self.pick.choice(PASS_ONE).format(lm=self.obj(lm))

    # -- one leg -----------------------------------------------------------------------------

    def _says_where_to(self, seg: RouteSegment) -> bool:
        """A first leg that leaves the room or heads at something tells the way by itself."""
        return seg.room_entered is not None or any(lm.side == "ahead" for lm in seg.landmarks)

    def turn_clause(
        self, seg: RouteSegment, index: int, pending_room: tuple[str, str] | None
    ) -> _Clause | None:
        """The clause for the turn that starts a leg, or None if it is not said."""
        if seg.turn == "straight":
            if index == 0 and self.pick.chance(0.25):
                return _Clause(self.turn("straight"))
            return None
        if seg.turn.startswith("slight") and self.pick.chance(self.drop_slight):
            return None  # people often leave a slight bend out; leaving out is never false
        if index == 0 and self._says_where_to(seg) and self.pick.chance(0.4):
            return None  # "Exit the bathroom" needs no "turn around" first
        if pending_room is not None and self.pick.chance(0.6):
            text = self.pick.choice(LEAD_IN_ROOM).format(
                room=self.next_room(*pending_room), turn=self.turn(seg.turn)
            )
            return _Clause(text, lead=True)
        lm = seg.turn_landmark
        if lm is not None and self.wants_landmark():
            turn = self.turn(seg.turn)
            if self.pick.chance(0.3):
                return _Clause(
                    self.pick.choice(LEAD_AT_LANDMARK).format(lm=self.obj(lm), turn=turn), lead=True
                )
            return _Clause(self.pick.choice(TURN_AT_LANDMARK).format(turn=turn, lm=self.obj(lm)))
        return _Clause(self.turn(seg.turn), bare=True)

    def leg_clauses(
        self, seg: RouteSegment, index: int, pending_room: tuple[str, str] | None
    ) -> Iterator[_Clause]:
        """Clauses of one leg, in path order: turn, motion with landmarks, room change."""
        turn = self.turn_clause(seg, index, pending_room)
        short = seg.length < 2.5 and not seg.landmarks
        if (
            turn is not None
            and turn.bare
            and seg.room_entered is not None
            and short
            and self.pick.chance(0.6)
        ):
            yield _Clause(
                self.pick.choice(TURN_INTO_ROOM).format(
                    turn=turn.text, room=self.next_room(seg.room, seg.room_entered)
                )
            )
            return
        if turn is not None:
            yield turn
        for clause in self.motion(seg, index):
            self.last_turn = None
            yield clause

    def forward(self, index: int, verb: str) -> str:
        """'walk straight ahead'; no 'keep going' before anything has been done."""
        forms = FORWARD if index > 0 else tuple(f for f in FORWARD if f.startswith("{verb}"))
        return self.pick.choice(forms).format(verb=verb)

    def motion(self, seg: RouteSegment, index: int) -> Iterator[_Clause]:
        verbs = MOVE_VERBS if index == 0 else MOVE_VERBS + CONTINUE_VERBS
        verb = self.pick.choice(verbs)
        passing = self.passing(seg)
        ahead = [lm for lm in seg.landmarks if lm.side == "ahead"]
        if seg.room_entered is None:
            if ahead and self.wants_landmark():
                yield _Clause(
                    self.pick.choice(TOWARDS).format(verb=verb, lm=self.obj(ahead[0])) + passing
                )
            elif passing or (seg.length >= 3.0 and self.detail > 0 and self.pick.chance(0.5)):
                yield _Clause(self.forward(index, verb) + passing)
            return
        yield from self.crossing(seg, index, verb, passing)

    def crossing(self, seg: RouteSegment, index: int, verb: str, passing: str) -> Iterator[_Clause]:
        """Clauses for a leg that ends in a doorway into the next room."""
        assert seg.room_entered is not None
        nxt = seg.room_entered
        form = int(self.pick.rng.integers(5))
        if form == 0 and seg.length >= 2.0:
            table: tuple[str, ...] = THROUGH_HALL if _is_hallway(seg.room) else THROUGH_ROOM
            if passing.startswith(","):
                passing += ","  # "..., keeping the plant on your right, into the kitchen"
            text = self.pick.choice(table).format(verb=verb, room=self.room(seg.room)) + passing
            into = self.pick.choice(INTO_ROOM).format(room=self.next_room(seg.room, nxt))
            yield _Clause(text + into)
        elif form == 1 and (index == 0 or self.pick.chance(0.5)):
            if passing:
                yield _Clause(self.forward(index, verb) + passing)
            yield _Clause(
                self.pick.choice(EXIT_INTO).format(
                    room=self.room(seg.room), next=self.next_room(seg.room, nxt)
                )
            )
        elif form == 2:
            if passing:
                yield _Clause(self.forward(index, verb) + passing)
                table = ENTER_ROOM
            else:
                table = UNTIL_ROOM
            yield _Clause(
                self.pick.choice(table).format(verb=verb, room=self.next_room(seg.room, nxt))
            )
        elif form == 3 and index == 0:
            yield _Clause(self.pick.choice(EXIT_ROOM).format(room=self.room(seg.room)) + passing)
            if self.pick.chance(0.7):
                yield _Clause(
                    self.pick.choice(ENTER_ROOM).format(room=self.next_room(seg.room, nxt))
                )
        else:
            if passing:
                yield _Clause(self.forward(index, verb) + passing)
            yield _Clause(self.pick.choice(ENTER_ROOM).format(room=self.next_room(seg.room, nxt)))

    # -- the target --------------------------------------------------------------------------

    def target_clause(self, target_named: bool) -> str:
        t = self.route.target
        stop = self.pick.choice(STOP_VERBS)
        rel = self.pick.choice(RELATION_PHRASES[t.relation])
        if target_named and t.relation == "between" and t.other_category:
            other = self.obj(Landmark(t.other_category, "ahead"))
            return STOP_BETWEEN_IT.format(stop=stop, other=other)
        if target_named:
            return self.pick.choice(STOP_AT_IT).format(stop=stop, rel=rel)
        obj = self.category(t.category)
        if t.relation == "between" and t.other_category:
            other = self.obj(Landmark(t.other_category, "ahead"))
            return self.pick.choice(STOP_AT_BETWEEN).format(stop=stop, obj=obj, other=other)
        if t.relation == "next_to" and self.pick.chance(0.2):
            return self.pick.choice(STOP_REACH).format(stop=stop, obj=obj)
        form = self.pick.choice(STOP_AT)
        room = self.room(t.room) if "{room}" in form else ""
        return form.format(stop=stop, rel=rel, obj=obj, room=room)

    def target_first(self) -> str:
        t = self.route.target
        obj = self.category(t.category)
        return self.pick.choice(TARGET_FIRST).format(obj=obj, room=self.room(t.room))


def _capitalize(text: str) -> str:
    return text[:1].upper() + text[1:]


def _sentences(clauses: list[_Clause], pick: _Pick, max_per_sentence: int) -> list[str]:
    """Group clauses into sentences, joined with varied connectors."""
    sentences: list[tuple[bool, list[str]]] = []  # (starts with a subordinate, parts)
    for clause in clauses:
        size = len(sentences[-1][1]) if sentences else 0
        if not sentences or clause.lead or size >= max_per_sentence or pick.chance(0.3):
            sentences.append((clause.lead, [clause.text]))
        else:
            sentences[-1][1].append(pick.choice(JOINERS) + clause.text)
    out = []
    for i, (lead, parts) in enumerate(sentences):
        opener = pick.choice(SENTENCE_OPENERS) if i > 0 and not lead else ""
        out.append(_capitalize(opener + "".join(parts)) + ".")
    return out


def _compose_once(
    route: RouteDescription, pick: _Pick, register: tuple[float, float, int]
) -> WrittenInstruction:
    detail, drop_slight, budget = register
    comp = _Composer(route, pick, detail=detail, drop_slight=drop_slight, budget=budget)
    clauses: list[_Clause] = []
    pending: tuple[str, str] | None = None  # (room left, room entered) by the previous leg
    for i, seg in enumerate(route.segments):
        clauses.extend(comp.leg_clauses(seg, i, pending))
        pending = None if seg.room_entered is None else (seg.room, seg.room_entered)
    target_first = pick.chance(0.15)
    head = [comp.target_first()] if target_first else []
    final = comp.target_clause(target_first)
    if clauses and pick.chance(0.45):
        clauses[-1] = _Clause(clauses[-1].text + pick.choice(JOINERS) + final, clauses[-1].lead)
    else:
        clauses.append(_Clause(final))
    sentences = head + _sentences(clauses, pick, max_per_sentence=int(pick.rng.integers(2, 4)))
    if not target_first and pick.chance(0.2):
        sentences.append(pick.choice(STOP_SENTENCE_AFTER))
    text = " ".join(sentences)
    if pick.chance(0.06):
        text = text[:1].lower() + text[1:]  # some annotators never capitalise
    return WrittenInstruction(
        text=text,
        turns=tuple(comp.turns),
        landmarks=tuple(comp.landmarks),
        rooms=tuple(comp.rooms),
        target=_canon(route.target.category),
    )


def compose_instruction(route: RouteDescription, rng: np.random.Generator) -> WrittenInstruction:
    """Write one instruction for the route and report the facts it names.

    A register (terse to landmark-rich) and a word target around R2R's (mean 25 words) are
    drawn; an instruction over the target is written again in the next terser register, and
    the first that fits (else the shortest) is kept.
    """
    pick = _Pick(rng)
    target_words = int(np.clip(round(rng.normal(WORDS_MEAN, WORDS_SD)), 12, 60))
    best: WrittenInstruction | None = None
    for reg in range(int(rng.integers(len(REGISTERS))), -1, -1):
        written = _compose_once(route, pick, REGISTERS[reg])
        n = len(written.text.split())
        if best is None or n < len(best.text.split()):
            best = written
        if n <= target_words:
            return written
    assert best is not None
    return best


def write_instruction(route: RouteDescription, rng: np.random.Generator) -> str:
    """One R2R-style instruction for the route (deterministic given the generator's state)."""
    return compose_instruction(route, rng).text


# --- instruction tokens ---------------------------------------------------------------------

_TOKEN_RE = re.compile(r"[a-z]+(?:'[a-z]+)?|[0-9]+|[^\sa-z0-9]")
_PLACEHOLDER_RE = re.compile(r"\{[a-z]+\}")
PAD_INDEX = 0
UNK_INDEX = 1
TOKENS_LENGTH = 200  # VLN-CE pads R2R-vocabulary instruction_tokens to 200


def tokenize(text: str) -> list[str]:
    """Lower-case words (with their apostrophe) and punctuation marks."""
    return _TOKEN_RE.findall(text.lower())


def _strings(value: object) -> Iterator[str]:
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield from _strings(k)
            yield from _strings(v)
    elif isinstance(value, (tuple, list, frozenset)):
        for v in value:
            yield from _strings(v)


@cache
def vocabulary() -> tuple[str, ...]:
    """The fixed word list: ``<PAD>``, ``<UNK>``, then every token of the phrase tables, sorted.

    An instruction's ``instruction_tokens`` are indices into this list, padded with 0 to 200
    (VLN-CE's R2R-vocabulary form; longer instructions are cut); a word outside it (a room or
    object class the tables do not know) encodes as 1. The list changes whenever a table does,
    so every episode file carries it as ``instruction_vocab``.
    """
    words: set[str] = set()
    for name, value in globals().items():
        if name.isupper() and name not in ("WORDS_EXTRA", "TURNS", "RELATIONS"):
            for s in _strings(value):
                words.update(tokenize(_PLACEHOLDER_RE.sub(" ", s)))
    return WORDS_EXTRA + tuple(sorted(words))


def encode_instruction(text: str, length: int = TOKENS_LENGTH) -> tuple[int, ...]:
    """``instruction_tokens`` for a text: vocabulary indices, padded with 0 to ``length``."""
    index = {w: i for i, w in enumerate(vocabulary())}
    ids = [index.get(tok, UNK_INDEX) for tok in tokenize(text)][:length]
    return tuple(ids + [PAD_INDEX] * (length - len(ids)))


def vocabulary_json() -> dict[str, object]:
    """The ``instruction_vocab`` block of an R2R-CE episodes file, for this vocabulary."""
    words = list(vocabulary())
    stoi = {w: i for i, w in enumerate(words)}
    return {
        "word_list": words,
        "word2idx_dict": stoi,
        "stoi": stoi,
        "itos": words,
        "num_vocab": len(words),
        "UNK_INDEX": UNK_INDEX,
        "PAD_INDEX": PAD_INDEX,
    }
