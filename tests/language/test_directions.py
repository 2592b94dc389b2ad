"""The one direction vocabulary: the episode writer's turns read back as the turns they were
written from, and the house episodes are still written byte for byte as before."""

from __future__ import annotations

import hashlib
import math

import pytest

from himemvln.datasets.house_episodes import house_episodes
from himemvln.datasets.instructions import TURN_PHRASES
from himemvln.datasets.route import RouteConfig, classify_turn
from himemvln.envs.house.generate import generate_house
from himemvln.language import TURN_ANGLES_DEG, TURNS, parse_instruction, turn_of_angle
from himemvln.language.directions import (
    SHARP_FROM_DEG,
    SLIGHT_BELOW_DEG,
    STRAIGHT_BELOW_DEG,
    clause_direction,
    primary_directions,
)
from himemvln.language.text import normalise


def test_every_turn_phrase_of_the_writer_reads_back_as_its_turn() -> None:
    assert set(TURN_PHRASES) == set(TURNS)
    for key, phrases in TURN_PHRASES.items():
        for phrase in phrases:
            got, is_turn, _ = clause_direction(normalise(phrase))
            assert got == key, (phrase, got)
            assert is_turn == (key != "straight"), phrase


@pytest.mark.parametrize("key", TURNS)
def test_each_angle_lies_in_the_band_the_writer_says_it_for(key: str) -> None:
    deg = TURN_ANGLES_DEG[key]  # type: ignore[index]
    assert turn_of_angle(deg, initial=key == "around") == key
    cfg = RouteConfig()
    assert classify_turn(math.radians(deg), cfg, initial=key == "around") == key


def test_the_writer_uses_the_shared_bands() -> None:
    cfg = RouteConfig()
    assert (cfg.turn_deg, cfg.slight_deg, cfg.sharp_deg) == (35.0, 60.0, 135.0)
    assert (STRAIGHT_BELOW_DEG, SLIGHT_BELOW_DEG, SHARP_FROM_DEG) == (35.0, 60.0, 135.0)
    for deg, want in (
        (34.9, "straight"),
        (35.5, "slight_left"),
        (-59.9, "slight_right"),
        (60.5, "left"),
        (-134.9, "right"),
        (135.5, "sharp_left"),
    ):
        assert classify_turn(math.radians(deg), cfg) == want == turn_of_angle(deg)


# sha256 of the five instruction texts and their tokens of one house, written at 320ad8f
# (before the vocabulary moved): the first houses of house-val and house-test.
HOUSE_HASHES = {1_000_000: "3cf7885c87b0400c", 2_000_000: "593f287fdb4e46b8"}


@pytest.mark.parametrize("seed", sorted(HOUSE_HASHES))
def test_house_instructions_are_unchanged(seed: int) -> None:
    eps = house_episodes(generate_house(seed), 5)
    texts = "\n".join(g.episode.instruction.text for g in eps)
    tokens = repr([g.episode.instruction.tokens for g in eps])
    assert hashlib.sha256((texts + tokens).encode()).hexdigest()[:16] == HOUSE_HASHES[seed]


@pytest.mark.parametrize(
    ("text", "directions"),
    [
        ("Turn towards your right and stop.", ("right",)),
        ("Head down the corridor to the left.", ("left",)),
        ("Descend the stairs and wait.", ("down the stairs",)),
        ("Exit the room. Left, left, left, then stop at the door.", ("left", "left", "left")),
        ("Make a hard left, then another hard left.", ("sharp left", "sharp left")),
        ("Turn around and go up the short flight of stairs.", ("around", "up the stairs")),
        ("Walk past the door on your left and wait by the sofa.", ()),
        ("Walk right by the rocking chairs and wait.", ()),
        ("Walk around the table and stop at the couch.", ()),
    ],
)
def test_primary_directions(text: str, directions: tuple[str, ...]) -> None:
    assert primary_directions(normalise(text)) == directions
    assert parse_instruction(text).directions == directions


def test_turn_angles_are_counter_clockwise() -> None:
    left, right, slight = parse_instruction("Turn left. Turn right. Bear left.").subs
    assert left.angle == pytest.approx(math.pi / 2)
    assert right.angle == pytest.approx(3 * math.pi / 2)
    assert slight.angle == pytest.approx(math.radians(45))
