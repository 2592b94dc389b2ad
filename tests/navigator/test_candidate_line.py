"""The prompt's candidate line says each thing once."""

from __future__ import annotations

from himemvln.navigator.base import CandidateInfo
from himemvln.navigator.context import format_candidate


def test_perception_line_is_not_repeated() -> None:
    c = CandidateInfo(
        id=2,
        angle=1.57,
        distance=1.75,
        direction="left",
        text="[2] left 90°, 1.75 m: kitchen; fridge 1.2 m ahead, stove 2.0 m left",
        objects=(("fridge", 1.2), ("stove", 2.0)),
        room="kitchen",
        points_back=True,
    )
    line = format_candidate(c, 0.61, None, with_localer=False)
    assert line == (
        "[2] left 90°, 1.75 m: kitchen; fridge 1.2 m ahead, stove 2.0 m left. "
        "memory: schema consistency 0.61, leads back where you came from"
    )
    assert line.count("[2]") == 1 and line.count("kitchen") == 1 and line.count("fridge") == 1


def test_a_client_candidate_without_perception_text_lists_objects_and_room() -> None:
    c = CandidateInfo(
        id=0,
        angle=0.0,
        distance=2.0,
        direction="front",
        objects=(("sofa", 1.5),),
        room="living room",
        novelty=0.8,
        priority=0.8,
        priority_word="high",
    )
    line = format_candidate(c, None, 1)
    assert line == (
        "[0] front, 2.00 m: objects: sofa 1.5 m. room: living room. memory: novelty 0.80, "
        "priority high (0.80). view image 1"
    )
