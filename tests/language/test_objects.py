"""What perception can name: the FinalTarget is an object or a room, object names read back to
their kind, and a compound noun ending in a verb ("the television stand") is one noun."""

from __future__ import annotations

import pytest

from himemvln.datasets.instructions import CATEGORY_NAMES
from himemvln.language import parse_instruction
from himemvln.language.clauses import split_clauses
from himemvln.language.objects import OBJECT_NAMES, nameable, object_kind
from himemvln.language.rooms import ROOM_NAMES


@pytest.mark.parametrize(
    ("text", "terms"),
    [
        # the frame sentence after the stop names a route / goal / destination, no place
        (
            "Go into the living room. Then wait just in front of the television stand. "
            "This is your goal.",
            ("television stand",),
        ),
        (
            "Step into the lounge, come to a stop once you are just in front of the tv stand. "
            "That is the end of the route.",
            ("tv stand",),
        ),
        (
            "Make your way into the lounge. Next, come to a stop between the sofa and the tv "
            "stand. That's your destination.",
            ("sofa", "tv stand"),
        ),
        # a place found by what qualifies it
        ("Walk ahead and stop at the circle on the hallway floor.", ("hallway floor",)),
        ("Walk into the next room and stop.", ("room",)),
    ],
)
def test_the_final_target_is_something_perception_can_name(text, terms):
    assert parse_instruction(text).stop_terms == terms


def test_no_target_when_the_instruction_names_nothing_perception_could_see():
    parsed = parse_instruction("Walk to the end of the route and stop.")
    assert parsed.stop_terms == ()
    assert parsed.final_target == "not specified"


def test_nameable():
    for term in ("sofa", "bathroom door threshold", "benches", "living area", "wooden floor"):
        assert nameable(term), term
    for term in ("route", "goal", "destination", "end", "way"):
        assert not nameable(term), term


def test_every_name_the_house_writer_gives_an_object_or_room_is_nameable():
    names = [n for ns in CATEGORY_NAMES.values() for n in ns]
    names += [n for ns in ROOM_NAMES.values() for n in ns]
    assert [n for n in names if not nameable(n)] == []


def test_object_names_read_back_to_one_kind_that_agrees_with_the_house_classes():
    assert object_kind("Cooker") == "stove" and object_kind("bin") == "trash can"
    assert object_kind("picture") == object_kind("painting") == "painting"
    assert object_kind("lamp shade") is None
    # two house classes are never one kind, and a class's own names are never two kinds
    for cls, names in CATEGORY_NAMES.items():
        kinds = {object_kind(n) for n in names} - {None}
        assert len(kinds) <= 1, (cls, kinds)
    seen: dict[str, str] = {}
    for cls, names in CATEGORY_NAMES.items():
        for kind in {object_kind(n) for n in names} - {None}:
            assert seen.setdefault(kind, cls) == cls, (kind, cls, seen[kind])
    assert all(kind in names for kind, names in OBJECT_NAMES.items())


def test_a_noun_ending_in_a_stop_verb_does_not_split_the_clause():
    clauses = split_clauses("Wait in front of the television stand. Walk past the bar stand there.")
    assert clauses[0] == "wait in front of the television stand".split()
    # after a noun with no determiner before it "stand" is still the verb
    assert ["stand", "there"] == clauses[-1][-2:]
