"""The instruction writer: true of its route description, varied in its phrasing."""

from __future__ import annotations

import re
from collections import Counter

import numpy as np
import pytest

from himemvln.datasets.instructions import (
    CATEGORY_NAMES,
    PAD_INDEX,
    TOKENS_LENGTH,
    UNK_INDEX,
    Landmark,
    RouteDescription,
    RouteSegment,
    TargetDescription,
    category_names,
    compose_instruction,
    encode_instruction,
    tokenize,
    vocabulary,
    vocabulary_json,
    write_instruction,
)


def _route_mixed() -> RouteDescription:
    return RouteDescription(
        start_room="bedroom",
        segments=(
            RouteSegment(
                "around",
                "bedroom",
                3.2,
                "hallway",
                (Landmark("wardrobe", "left"), Landmark("bed", "right")),
            ),
            RouteSegment(
                "left",
                "hallway",
                4.0,
                "kitchen",
                (Landmark("plant", "right"),),
                turn_landmark=Landmark("lamp", "ahead"),
            ),
            RouteSegment(
                "slight_right",
                "kitchen",
                2.0,
                None,
                (
                    Landmark("counter", "left"),
                    Landmark("stove", "left"),
                    Landmark("dining table", "ahead"),
                ),
            ),
            RouteSegment("right", "kitchen", 1.5),
        ),
        target=TargetDescription("fridge", "kitchen", "in_front_of"),
    )


def _route_right_only() -> RouteDescription:
    """No left turn and nothing on the left: no instruction may say 'left'."""
    return RouteDescription(
        start_room="living room",
        segments=(
            RouteSegment(
                "right",
                "living room",
                4.0,
                "hallway",
                (Landmark("sofa", "right"), Landmark("piano", "right")),
            ),
            RouteSegment("sharp_right", "hallway", 0.5),
            RouteSegment("straight", "hallway", 3.0, "office", (Landmark("mirror", "right"),)),
            RouteSegment("slight_right", "office", 2.5, None, (Landmark("desk", "ahead"),)),
        ),
        target=TargetDescription("bookshelf", "office", "next_to"),
    )


def _route_short() -> RouteDescription:
    return RouteDescription(
        start_room="bathroom",
        segments=(
            RouteSegment("straight", "bathroom", 1.0, "hallway"),
            RouteSegment("left", "hallway", 5.0, "dining room", (Landmark("cabinet", "left"),)),
            RouteSegment("straight", "dining room", 2.0),
        ),
        target=TargetDescription("dining table", "dining room", "between", "plant"),
    )


ROUTES = (_route_mixed(), _route_right_only(), _route_short())


def _mentioned_categories(text: str) -> set[str]:
    """Object classes named in a text, longest names first ('coffee table' before 'table')."""
    names = sorted(
        ((n, c) for c, ns in CATEGORY_NAMES.items() for n in ns), key=lambda t: -len(t[0])
    )
    found, rest = set(), text.lower()
    for name, cat in names:
        pattern = rf"\b{re.escape(name)}\b"
        if re.search(pattern, rest):
            found.add(cat)
            rest = re.sub(pattern, " ", rest)
    return found


def _many(route: RouteDescription, n: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    return [compose_instruction(route, rng) for _ in range(n)]


@pytest.mark.parametrize("route", ROUTES)
def test_every_instruction_names_the_target(route: RouteDescription) -> None:
    names = category_names(route.target.category)
    for w in _many(route, 100):
        assert any(re.search(rf"\b{n}\b", w.text.lower()) for n in names), w.text


@pytest.mark.parametrize("route", ROUTES)
def test_named_objects_are_landmarks_of_the_route(route: RouteDescription) -> None:
    allowed = {lm.category for lm in route.landmarks()} | {route.target.category}
    if route.target.other_category:
        allowed.add(route.target.other_category)
    for w in _many(route, 100):
        assert _mentioned_categories(w.text) <= allowed, w.text
        assert set(w.landmarks) <= allowed


@pytest.mark.parametrize("route", ROUTES)
def test_named_turns_and_rooms_are_those_of_the_route(route: RouteDescription) -> None:
    route_turns = Counter(s.turn for s in route.segments)
    rooms = set(route.rooms()) | {route.target.room}
    for w in _many(route, 100):
        named = Counter(t for t in w.turns if t != "straight")
        assert all(named[t] <= route_turns[t] for t in named), (w.text, w.turns)
        assert set(w.rooms) <= rooms


def test_no_left_is_said_on_a_right_only_route() -> None:
    for w in _many(_route_right_only(), 150, seed=3):
        assert "left" not in w.text.lower(), w.text
        assert "around" not in w.text.lower(), w.text


def test_turn_around_only_when_the_route_starts_with_one() -> None:
    texts = [w.text.lower() for w in _many(_route_mixed(), 100)]
    # said unless the first leg's "leave the bedroom" tells the way by itself
    assert sum(any(w in t for w in ("around", "other way", "u-turn")) for t in texts) >= 40
    for w in _many(_route_short(), 100):
        assert "around" not in w.text.lower()


def test_phrasing_varies() -> None:
    rng = np.random.default_rng(11)
    texts = [write_instruction(ROUTES[i % 3], rng) for i in range(150)]
    assert len(set(texts)) >= 145
    first_words = Counter(t.split()[0].lower() for t in texts)
    assert len(first_words) >= 10, first_words
    assert max(first_words.values()) < 0.35 * len(texts), first_words
    # sentence forms: the text with every room and object name blanked out
    blank = re.compile(
        "|".join(
            sorted(
                {re.escape(n) for ns in CATEGORY_NAMES.values() for n in ns}, key=len, reverse=True
            )
        )
    )
    forms = {blank.sub("X", t.lower()) for t in texts}
    assert len(forms) >= 120
    sentences = Counter(t.count(".") for t in texts)
    assert len(sentences) >= 4, sentences  # one-sentence to many-sentence instructions
    words = [len(t.split()) for t in texts]
    assert max(words) - min(words) >= 20
    verbs = {"walk", "go", "head", "proceed", "move"}
    used = {v for v in verbs if any(re.search(rf"\b{v}\b", t.lower()) for t in texts)}
    assert used == verbs
    stops = {"stop", "wait", "stand"}
    assert {s for s in stops if any(s in t.lower() for t in texts)} == stops


def test_target_sometimes_not_in_the_last_sentence() -> None:
    texts = [w.text for w in _many(_route_mixed(), 200, seed=5)]
    names = category_names("fridge")
    last_has = [any(n in t.rsplit(". ", 1)[-1].lower() for n in names) for t in texts]
    assert 0 < sum(not x for x in last_has) < len(texts)


def test_same_seed_same_instruction() -> None:
    a = [write_instruction(r, np.random.default_rng(42)) for r in ROUTES]
    b = [write_instruction(r, np.random.default_rng(42)) for r in ROUTES]
    assert a == b


def test_tokens_cover_every_written_word() -> None:
    vocab = vocabulary()
    assert vocab[PAD_INDEX] == "<PAD>" and vocab[UNK_INDEX] == "<UNK>"
    assert len(set(vocab)) == len(vocab)
    for route in ROUTES:
        for w in _many(route, 60):
            tokens = encode_instruction(w.text)
            assert len(tokens) == TOKENS_LENGTH
            words = tokenize(w.text)
            assert UNK_INDEX not in tokens[: len(words)], w.text
            assert [vocab[t] for t in tokens[: len(words)]] == words
            assert set(tokens[len(words) :]) <= {PAD_INDEX}
    block = vocabulary_json()
    assert block["num_vocab"] == len(vocab) and block["stoi"]["<UNK>"] == UNK_INDEX


def test_unknown_words_encode_as_unk() -> None:
    tokens = encode_instruction("Walk past the zorblax.")
    assert tokens[3] == UNK_INDEX and tokens[0] != UNK_INDEX


def test_description_must_chain_rooms() -> None:
    with pytest.raises(ValueError, match="must chain"):
        RouteDescription(
            "bedroom",
            (
                RouteSegment("straight", "bedroom", 2.0, "hallway"),
                RouteSegment("left", "kitchen", 2.0),
            ),
            TargetDescription("sink", "kitchen"),
        )
    with pytest.raises(ValueError, match="turn"):
        RouteSegment("backflip", "bedroom", 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="other_category"):
        TargetDescription("sink", "kitchen", "between")
