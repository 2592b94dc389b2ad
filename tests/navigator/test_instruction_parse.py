"""The sub-instructions the heuristic navigator follows, on real R2R instructions and on known
examples (:func:`himemvln.language.parse_instruction`)."""

from __future__ import annotations

import gzip
import json
import math

import pytest

from himemvln.language import parse_instruction


@pytest.fixture(scope="module")
def r2r_instructions(r2r_episodes_path) -> list[str]:
    with gzip.open(r2r_episodes_path, "rt", encoding="utf-8") as f:
        data = json.load(f)
    return [e["instruction"]["instruction_text"] for e in data["episodes"]]


def test_every_r2r_instruction_splits_with_landmarks(r2r_instructions):
    assert len(r2r_instructions) == 100
    for text in r2r_instructions:
        parsed = parse_instruction(text)
        assert len(parsed.subs) >= 2, (text, parsed.subs)
        assert parsed.landmarks, text
        assert parsed.final_target, text
        # Each sub-instruction has something to act on: a landmark, a direction or a stop.
        for sub in parsed.subs:
            assert sub.landmarks or sub.direction or sub.is_stop or sub.verb, (text, sub)
        # Landmarks are noun phrases, not function words.
        for lm in parsed.landmarks:
            assert lm.split()[0] not in {"the", "a", "to", "of", "and", "you"}, (text, lm)


def cues(text: str) -> list[tuple[str | None, bool, tuple[str, ...]]]:
    return [(s.direction, s.turn, s.landmarks) for s in parse_instruction(text).subs]


def test_known_r2r_examples():
    text = (
        "Head across the room towards the front door then turn left. Go up the stairs and "
        "turn right. Enter the bedroom then wait. "
    )
    subs = parse_instruction(text).subs
    assert [(s.direction, s.turn) for s in subs] == [
        (None, False),
        ("left", True),
        (None, False),
        ("right", True),
        (None, False),
        (None, False),
    ]
    assert subs[0].landmarks == ("door",) and subs[2].vertical == "up"
    assert subs[2].landmarks == ("stairs",) and subs[4].landmarks == ("bedroom",)
    assert subs[-1].is_stop and subs[-1].inherited and subs[-1].landmarks == ("bedroom",)

    assert cues(
        "Take a sharp left. Walk under the chandelier and wait next to the billiards table. "
    ) == [
        ("sharp_left", True, ()),
        (None, False, ("chandelier",)),
        (None, False, ("billiards table",)),
    ]
    first = parse_instruction("Turn around and walk to the end of the bed.").subs[0]
    assert first.direction == "around" and first.turn and math.isclose(first.angle, math.pi)
    p = parse_instruction(
        "follow the bay windows then take a left. go slightly right and stop by the staircase. "
    )
    assert [s.direction for s in p.subs] == [None, "left", "slight_right", None]
    assert p.final_target == "the staircase" and p.stop_terms == ("staircase",)


def test_typos_and_compounds_are_fixed():
    p = parse_instruction("Walk passed the dinning room table and wait at the bath room door.")
    assert p.landmarks == ("dining room table", "bathroom door")


def test_side_of_a_landmark_is_not_a_turn():
    subs = parse_instruction(
        "Walk through the left doorway. Go past the cabinet on your left. Turn left at the sofa."
    ).subs
    assert [(s.direction, s.turn) for s in subs] == [
        ("left", False),
        ("left", False),
        ("left", True),
    ]
    assert subs[2].landmarks == ("sofa",) and subs[2].relation == "at"


def test_left_is_counter_clockwise():
    left, right = parse_instruction("Turn left. Turn right.").subs
    assert math.isclose(left.angle, math.pi / 2) and math.isclose(right.angle, 3 * math.pi / 2)


def test_conditions_do_not_split_clauses():
    subs = parse_instruction("Walk down the hall and stop once you enter the bedroom.").subs
    assert len(subs) == 2 and subs[1].is_stop and subs[1].landmarks == ("bedroom",)


def test_single_clause_is_split_at_the_goal():
    subs = parse_instruction("Move ahead in between bar and table to the chair.").subs
    assert [s.landmarks for s in subs] == [("bar", "table"), ("chair",)]
    assert subs[0].direction == "straight"


def test_empty_instruction_does_not_raise():
    assert parse_instruction("").subs == ()
    assert parse_instruction("...").target is None
    assert parse_instruction("...").final_target == "not specified"
