"""The rule-based schema extractor on the 100 real R2R instructions and on hand-made ones.

``data/final_targets.json`` holds FinalTarget labels written by hand, one instruction at a
time, before the extractor was tuned: {episode_id: {"target": ..., "accept": [...]}}.
"""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import pytest

from himemvln.datasets.instruction_report import Label
from himemvln.language import head_noun
from himemvln.language.clauses import split_clauses
from himemvln.memory.schema import (
    DIRECTION_ANGLES,
    extract_directions,
    extract_final_target,
    rule_schema,
)

LABELS = Path(__file__).parent / "data" / "final_targets.json"


def matches(extracted: str, label: dict[str, object]) -> bool:
    """Head noun equal to (or containing) the label's head noun or an accepted phrasing's."""
    return Label(str(label["target"]), tuple(label["accept"])).matches(extracted)  # type: ignore[arg-type]


def test_head_noun_rules() -> None:
    assert head_noun("the corner of the bar") == "corner"
    assert head_noun("the end table next to the couch") == "table"
    assert head_noun("the next set of doors") == "set"
    assert head_noun("the glass info panes") == "pane"
    assert head_noun("the doorway straight ahead") == "doorway"
    assert not matches("the hallway", {"target": "the bedroom", "accept": []})
    assert matches("the bedroom door", {"target": "the door", "accept": []})


def load_episodes(path: Path) -> list[dict[str, object]]:
    with gzip.open(path, "rt", encoding="utf-8") as fh:
        return json.load(fh)["episodes"]  # type: ignore[no-any-return]


def test_labels_cover_the_100_real_episodes(r2r_episodes_path: Path) -> None:
    labels = json.loads(LABELS.read_text("utf-8"))
    ids = {str(e["episode_id"]) for e in load_episodes(r2r_episodes_path)}
    assert set(labels) == ids and len(ids) == 100
    assert all(v["target"].strip() and isinstance(v["accept"], list) for v in labels.values())


def test_rule_extractor_final_target_on_real_instructions(r2r_episodes_path: Path) -> None:
    labels = json.loads(LABELS.read_text("utf-8"))
    wrong = []
    for ep in load_episodes(r2r_episodes_path):
        eid = str(ep["episode_id"])
        text = ep["instruction"]["instruction_text"]  # type: ignore[index]
        got = extract_final_target(text)
        if not matches(got, labels[eid]):
            wrong.append(f"{eid}: got {got!r}, label {labels[eid]['target']!r}")
    assert len(wrong) <= 10, "\n".join(wrong)


@pytest.mark.parametrize(
    ("instruction", "head"),
    [
        (
            "Walk down the hallway and turn left into the kitchen. Stop in front of the fridge.",
            "fridge",
        ),
        ("Go up the stairs, turn right and wait by the window on your left.", "window"),
        (
            "Walk out of the bedroom. Walk straight down the hall until you reach the bathroom.",
            "bathroom",
        ),
        ("Exit the office and go left. You will end up in the dining room. Wait there.", "room"),
        ("Walk to the sofa and stop. Then turn right and go into the study.", "study"),
        ("Walk into the kitchen. Stop once you are inside this room.", "kitchen"),
        ("Head towards the lamp. Stop before going outside.", "lamp"),
        ("Stop at the top of the stairs, that's your goal.", "top"),
    ],
)
def test_final_target_on_hand_made_instructions(instruction: str, head: str) -> None:
    assert head_noun(extract_final_target(instruction)) == head


def test_directions_in_order_without_descriptions() -> None:
    text = (
        "Turn around and walk straight. Take a slight left at the couch, keep the lamp on "
        "your right, go up the stairs and make a sharp right."
    )
    assert extract_directions(text) == (
        "around",
        "straight",
        "slight left",
        "up the stairs",
        "sharp right",
    )
    assert extract_directions("Wait by the door on your left.") == ()


def test_clauses_split_on_verbs_not_on_noun_lists() -> None:
    assert split_clauses("Walk between the bar and chairs and stop at the door, then wait.") == [
        "walk between the bar and chairs".split(),
        "stop at the door".split(),
        ["wait"],
    ]


def test_rule_schema_fields_are_short_and_ordered() -> None:
    s = rule_schema(
        "Go straight past the pool. Walk between the bar and chairs. Stop when you get to the "
        "corner of the bar. That's where you will wait."
    )
    assert s.final_target == "the corner of the bar" and s.source == "rules"
    assert s.primary_dir == "straight" and s.directions == ("straight",)
    assert s.nav_pattern == "pool -> bar -> chairs -> corner of bar"
    empty = rule_schema("")
    assert empty.final_target == "not specified" and empty.primary_dir == "not specified"


def test_schema_directions_have_the_language_layers_angles() -> None:
    assert DIRECTION_ANGLES["slight left"] == pytest.approx(math.radians(45))
    assert DIRECTION_ANGLES["sharp right"] == pytest.approx(math.radians(-150))
    assert set(DIRECTION_ANGLES) >= {"straight", "left", "right", "around"}
