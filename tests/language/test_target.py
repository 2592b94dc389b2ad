"""FinalTarget and stop target on the failure classes seen on human instructions (issue 20):
amounts, turns and bare positions are never the target; generic and relational stop places keep
their own words; verbs are never landmarks; NavPattern items end in a noun."""

from __future__ import annotations

import pytest

from himemvln.language import parse_instruction


@pytest.mark.parametrize(
    ("text", "head", "terms"),
    [
        # distance and amount phrases
        ("Walk into the bedroom, take a step in and stop.", "bedroom", ("bedroom",)),
        (
            "Go past the table to the sofa and take a few steps forward, then stop.",
            "sofa",
            ("sofa",),
        ),
        ("Walk to the sink and stop a couple of feet from it.", "sink", ("sink",)),
        (
            "Walk past the plant and come closer to the sofa. Take a few steps closer and stop.",
            "sofa",
            ("sofa",),
        ),
        # position words instead of the place
        ("Go to the end. Stop once you enter the room.", "room", ("room",)),
        ("Go to the end of the hall. Stop once you enter the room.", "room", ("room",)),
        ("Go up the stairs to the top. Walk into the bedroom and wait.", "bedroom", ("bedroom",)),
        # turn words
        (
            "Walk down the hall past the sink, then a hard left. Go into the room and wait.",
            "room",
            ("room",),
        ),
        ("Turn at a forty-five degree angle to the left and stop by the lamp.", "lamp", ("lamp",)),
        # generic or relational stop places keep their own words
        ("Pass the window and the sink and stop in the doorway.", "doorway", ("doorway",)),
        ("Go up the stairs past the window and wait on the landing.", "landing", ("landing",)),
        (
            "Walk past the sink and stop in the room on the other side of the corridor.",
            "room",
            ("room",),
        ),
        (
            "Walk past the window and wait at the entrance of the second room.",
            "entrance",
            ("entrance",),
        ),
        (
            "Go past the sink and stop in the doorway of the bathroom with the blue towels.",
            "doorway",
            ("doorway", "bathroom"),
        ),
        (
            "Turn right and go past the table. Wait at the kitchen entrance.",
            "entrance",
            ("kitchen entrance",),
        ),
        ("Stop at the corner of the bar.", "corner", ("bar",)),
        # the place named before a bare stop, and a stop that is not the end
        ("Walk into the kitchen and wait there.", "kitchen", ("kitchen",)),
        ("Walk to the sofa and stop. Then turn right and go into the study.", "study", ("study",)),
        ("Go down the hallway and down four steps. Wait there.", "step", ("step",)),
    ],
)
def test_final_target_and_stop_target(text: str, head: str, terms: tuple[str, ...]) -> None:
    parsed = parse_instruction(text)
    assert parsed.target is not None and parsed.target.head == head, parsed.final_target
    assert parsed.stop_terms == terms
    assert parsed.subs[-1].landmarks[: len(terms)] == terms  # the last step looks for it first


def test_a_qualified_place_names_its_qualifier() -> None:
    target = parse_instruction("Stop in the doorway of the bathroom with the blue towels.").target
    assert target is not None
    assert target.text == "the doorway of the bathroom with the blue towels"
    assert (target.head, target.qualifier) == ("doorway", "bathroom")


@pytest.mark.parametrize(
    "text",
    [
        "Come to the hall and then lead the way into the kitchen. Wait by the sink.",
        "You need to walk into the room that has a piano, and the hallway goes left. Stop.",
        "Come to a stop when you reach the table.",
    ],
)
def test_verbs_are_never_landmarks(text: str) -> None:
    verbs = {"come", "lead", "need", "goes", "has", "stop", "walk", "reach"}
    for lm in parse_instruction(text).landmarks:
        assert not set(lm.split()) & verbs, lm


def test_nav_pattern_items_end_in_a_noun() -> None:
    parsed = parse_instruction(
        "Walk past the end of the long wooden dining table. Stop at the second of the three "
        "doors on the left side of the hallway."
    )
    for item in parsed.nav_pattern.split(" -> "):
        last = item.split()[-1]
        assert last not in {"of", "the", "and", "first", "second", "third", "next"}, item


def test_empty_and_odd_text_do_not_raise() -> None:
    for text in ("", "...", "stop", "left, left", "Do not move the furniture.", "\u2019s"):
        parsed = parse_instruction(text)
        assert parsed.primary_dir and parsed.final_target and parsed.nav_pattern
