"""A goal named up front and referred back to by the stop ("...when you reach it")."""

import pytest

from himemvln.memory.schema import extract_final_target


@pytest.mark.parametrize(
    ("instruction", "target"),
    [
        (
            "Your destination is the office chair in the study. Turn to the left. Walk into the "
            "bedroom. Then leave the bedroom for the study, and stop and wait when you reach it.",
            "office chair",
        ),
        (
            "Go to the cabinet in the sitting room. Spin around and then go out of the bathroom "
            "and into the sitting room. Come to a stop when you reach it.",
            "cabinet",
        ),
        # no goal statement: the usual rules (the place before a bare stop)
        ("Walk into the kitchen and wait there.", "kitchen"),
    ],
)
def test_stop_referring_back_to_the_goal(instruction: str, target: str) -> None:
    assert target in extract_final_target(instruction)
