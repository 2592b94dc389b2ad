"""The Localer on hand-made embeddings: decisions, schedule, momentum, edges, novelty, prompt."""

from __future__ import annotations

import json

import numpy as np
import pytest

from himemvln.core.priority import PRIORITY_WORDS
from himemvln.memory import Localer, LocalerConfig, ThresholdSchedule, ViewWeights
from himemvln.memory.localer import PAPER_SCHEDULE
from himemvln.navigator import CandidateInfo
from himemvln.navigator.base import priority_value

D = 16
FRONT_ONLY = ViewWeights(offsets=(0,), weights=(1.0,))


def unit(i: int, d: int = D) -> np.ndarray:
    v = np.zeros(d, dtype=np.float32)
    v[i] = 1.0
    return v


def mix(a: np.ndarray, b: np.ndarray, cos: float) -> np.ndarray:
    """A unit vector at cosine ``cos`` from unit ``a`` (b orthogonal to a)."""
    return (cos * a + np.sqrt(1.0 - cos * cos) * b).astype(np.float32)


def panorama(front: np.ndarray, others: dict[int, np.ndarray] | None = None) -> np.ndarray:
    """[12, D] views: every view ``front`` unless listed in ``others``."""
    views = np.repeat(front[None, :], 12, axis=0).copy()
    for k, v in (others or {}).items():
        views[k] = v
    return views


def front_config(**kw: object) -> LocalerConfig:
    """The paper's Localer (one location embedding, no ring) with single-view fans, novelty
    = 1 - s and the paper's schedule (0.85 while sparse): every number below can be worked
    out by hand. The ring's own tests are in test_ring.py."""
    base: dict[str, object] = dict(
        view_weights=FRONT_ONLY,
        candidate_weights=FRONT_ONLY,
        novelty_new=0.0,
        novelty_seen=1.0,
        candidate_visited=0.85,
        schedule=PAPER_SCHEDULE,
        ring_matching=False,
    )
    return LocalerConfig(**{**base, **kw})  # type: ignore[arg-type]


def front_localer(**kw: object) -> Localer:
    return Localer(front_config(**kw))


def test_new_place_then_revisit_then_new() -> None:
    loc = front_localer()
    a, b = unit(0), unit(1)
    first = loc.localize(0, panorama(a))
    assert (first.node, first.is_revisit, first.best_node) == (0, False, None)
    assert first.threshold == pytest.approx(0.85)
    second = loc.localize(1, panorama(b))
    assert (second.node, second.is_revisit, second.best_node) == (1, False, 0)
    again = loc.localize(2, panorama(a))
    assert (again.node, again.is_revisit, again.visit_count) == (0, True, 2)
    assert again.similarity == pytest.approx(1.0)
    assert len(loc.memory) == 2 and loc.revisit_count == 1


def test_threshold_decides_at_the_boundary() -> None:
    a, b = unit(0), unit(1)
    above, below = front_localer(), front_localer()
    for loc, cos in ((above, 0.86), (below, 0.84)):
        loc.localize(0, panorama(a))
        out = loc.localize(1, panorama(mix(a, b, cos)))
        assert out.similarity == pytest.approx(cos, abs=1e-6)
    assert above.current is not None and above.current.is_revisit
    assert below.current is not None and not below.current.is_revisit
    assert len(above.memory) == 1 and len(below.memory) == 2


def test_threshold_schedule_piecewise_and_validated() -> None:
    s = ThresholdSchedule(thresholds=(0.85, 0.83, 0.80), sizes=(10, 40))
    assert [s.threshold(n) for n in (0, 9, 10, 39, 40, 10_000)] == [
        0.85,
        0.85,
        0.83,
        0.83,
        0.80,
        0.80,
    ]
    default = ThresholdSchedule()
    assert default.threshold(0) == max(default.thresholds) > default.threshold(10_000)
    assert PAPER_SCHEDULE.threshold(0) == pytest.approx(0.85)
    assert ThresholdSchedule.constant(0.9).threshold(123) == 0.9
    with pytest.raises(ValueError, match="sizes"):
        ThresholdSchedule(thresholds=(0.85, 0.8), sizes=())
    with pytest.raises(ValueError, match="must not increase"):
        ThresholdSchedule(thresholds=(0.8, 0.85), sizes=(5,))
    with pytest.raises(ValueError, match="increase"):
        ThresholdSchedule(thresholds=(0.85, 0.84, 0.83), sizes=(10, 10))


def test_schedule_relaxes_with_graph_size() -> None:
    """With 3 nodes stored the relaxed threshold (0.7) accepts what 0.9 rejected."""
    sched = ThresholdSchedule(thresholds=(0.9, 0.7), sizes=(3,))
    loc = front_localer(schedule=sched)
    a, b = unit(0), unit(1)
    loc.localize(0, panorama(a))
    assert not loc.localize(1, panorama(mix(a, b, 0.8))).is_revisit  # 1 node: theta 0.9
    loc.localize(2, panorama(unit(2)))
    out = loc.localize(3, panorama(mix(a, unit(3), 0.8)))  # 3 nodes: theta 0.7
    assert out.threshold == pytest.approx(0.7) and out.is_revisit and out.node == 0


def test_momentum_update_exact_vector() -> None:
    loc = front_localer()
    a, b = unit(0), unit(1)
    loc.localize(0, panorama(a))
    e = mix(a, b, 0.9)
    loc.localize(5, panorama(e))
    expected = 0.85 * a + 0.15 * e
    expected /= np.linalg.norm(expected)
    np.testing.assert_allclose(loc.memory.embedding(0), expected, atol=1e-6)
    assert loc.memory.last_visit(0) == 5 and loc.memory.visit_count(0) == 2
    assert loc.memory.created_step(0) == 0


def test_edges_and_counts_follow_consecutive_steps() -> None:
    loc = front_localer()
    a, b, c = unit(0), unit(1), unit(2)
    nodes = [loc.localize(t, panorama(v)).node for t, v in enumerate([a, b, a, c, a, a])]
    assert nodes == [0, 1, 0, 2, 0, 0]
    assert loc.memory.edges == {(0, 1), (0, 2)}  # staying put adds no self-loop
    assert list(loc.memory.visit_counts()) == [4, 1, 1]
    assert loc.memory.last_visit(0) == 5 and loc.memory.neighbours(0) == [1, 2]


def test_default_location_ring_weights_the_front_view_most() -> None:
    """Changing one view moves e_t the more, the nearer that view is to the front; every
    view counts (the ring is nearly heading-invariant), the one behind least."""
    sims = []
    for k in (0, 2, 4, 6):
        loc = Localer(LocalerConfig(ring_matching=False))
        loc.localize(0, panorama(unit(0)))
        sims.append(loc.localize(1, panorama(unit(0), {k: unit(5)})).similarity)
    assert sims == sorted(sims) and len(set(sims)) == 4
    assert sims[-1] < 1.0
    w = LocalerConfig().view_weights.vector(0)
    assert w.argmax() == 0 and w.min() == w[6] > 0


def three_place_localer() -> tuple[Localer, np.ndarray]:
    """Nodes 0 (a, visited 3x), 1 (b), 2 (current, c); returns the current panorama."""
    loc = front_localer()
    a, b, c = unit(0), unit(1), unit(2)
    for t, v in enumerate([a, b, a, b, a]):
        loc.localize(t, panorama(v))
    views = panorama(
        c,
        {
            3: a,  # looks exactly like much-visited node 0
            6: mix(b, unit(5), 0.75),  # somewhat like node 1
            9: unit(7),  # like nothing stored
        },
    )
    loc.localize(5, views)
    return loc, views


def test_novelty_orders_candidates_and_priority_never_removes() -> None:
    loc, views = three_place_localer()
    cands = loc.score_candidates([9, 3, 6, 0], views)
    assert [c.index for c in cands] == [0, 1, 2, 3]
    assert [c.view_index for c in cands] == [9, 3, 6, 0]
    new, seen, partly, front = cands
    assert new.novelty == pytest.approx(1.0) and seen.novelty == pytest.approx(0.0)
    assert seen.novelty < partly.novelty < new.novelty
    assert seen.matched_node == 0 and seen.looks_visited and seen.matched_visits == 3
    assert seen.priority_word == "low" and new.priority_word == "high"
    assert partly.matched_node == 1 and not partly.looks_visited
    # the front view IS the current node's embedding: excluded, so it is not "visited"
    assert front.matched_node != loc.current.node  # type: ignore[union-attr]
    assert front.novelty == pytest.approx(1.0)
    # every candidate kept even when all look visited
    all_seen = loc.score_candidates([3, 3, 3], views)
    assert len(all_seen) == 3 and all(c.priority_word == "low" for c in all_seen)


def test_visit_count_lowers_priority_not_novelty() -> None:
    """Two candidates equally similar to a node: the much-visited one gets lower priority."""
    loc = front_localer()
    a, b = unit(0), unit(1)
    for t, v in enumerate([a, b, a, b, a, unit(2)]):
        loc.localize(t, panorama(v))
    views = panorama(unit(2), {3: mix(a, unit(6), 0.95), 6: mix(b, unit(6), 0.95)})
    loc.localize(6, views)  # stays at node 2
    busy, quiet = loc.score_candidates([3, 6], views)
    assert busy.matched_visits == 3 and quiet.matched_visits == 2
    assert busy.novelty == pytest.approx(quiet.novelty, abs=1e-6)
    assert busy.priority < quiet.priority


def test_score_candidates_matches_a_fresh_computation() -> None:
    """The values reused from localize's matmul equal a direct computation."""
    rng = np.random.default_rng(3)
    loc = Localer()
    for t in range(30):
        loc.localize(t, rng.standard_normal((12, D)).astype(np.float32))
    views = rng.standard_normal((12, D)).astype(np.float32)
    _, cached = loc.step(30, views, [1, 4, 7])
    fresh = loc.score_candidates([1, 4, 7], views.copy() + 0.0)  # equal arrays: cache hit
    uncached = loc.score_candidates([1, 4, 7, 2], views)[:3]  # view 2 not prefetched: fresh
    for c, f, u in zip(cached, fresh, uncached, strict=True):
        assert c == f
        assert c.similarity == pytest.approx(u.similarity, abs=1e-5)
        assert c.matched_node == u.matched_node
    # and against plain numpy
    from himemvln.memory import fan_embeddings

    fan = fan_embeddings(views, ViewWeights(), [4])[0]
    sims = loc.memory.embeddings() @ fan
    sims[loc.current.node] = -np.inf  # type: ignore[union-attr]
    assert cached[1].similarity == pytest.approx(float(sims.max()), abs=1e-5)


def test_position_is_stored_but_never_decides() -> None:
    rng = np.random.default_rng(0)
    pans = [rng.standard_normal((12, D)).astype(np.float32) for _ in range(6)]
    pans += pans[:3]
    with_pos, without = Localer(), Localer()
    for t, p in enumerate(pans):
        a = with_pos.localize(t, p, position=(float(t), 0.0, -float(t)))
        b = without.localize(t, p)
        assert a == b
    data = with_pos.to_json()
    assert data["graph"]["nodes"][1]["position"] == [1.0, 0.0, -1.0]
    assert without.to_json()["graph"]["nodes"][1]["position"] is None


def test_serialisation_round_trip() -> None:
    rng = np.random.default_rng(1)
    loc = Localer()
    base = [rng.standard_normal((12, D)).astype(np.float32) for _ in range(8)]
    for t, p in enumerate(base + base[:4]):
        loc.localize(t, p, position=(0.5 * t, 0.0, 0.0))
    text = json.dumps(loc.to_json(include_embeddings=True))
    back = Localer.from_json(json.loads(text))
    np.testing.assert_array_equal(back.memory.embeddings(), loc.memory.embeddings())
    assert back.memory.edges == loc.memory.edges
    assert list(back.memory.visit_counts()) == list(loc.memory.visit_counts())
    assert back.history == loc.history and back.revisit_count == loc.revisit_count
    assert back.to_json() == loc.to_json()
    nxt = rng.standard_normal((12, D)).astype(np.float32)
    assert back.localize(12, nxt) == loc.localize(12, nxt)
    assert "embedding_b64" not in json.dumps(loc.to_json())  # off by default in logs


def test_disabled_localer_stores_nothing() -> None:
    loc = Localer(LocalerConfig(enabled=False))
    views = panorama(unit(0))
    out = loc.localize(0, views)
    assert out.node == -1 and not out.is_revisit
    cands = loc.score_candidates([0, 3], views)
    assert len(cands) == 2 and all(c.priority_word == "normal" for c in cands)
    assert len(loc.memory) == 0 and loc.prompt_text(cands) == ""


def test_every_priority_word_the_localer_emits_ranks_in_the_navigator() -> None:
    """A word without its number (what a prompt or a log carries) must rank high > normal >
    low in the navigator, never as an unknown word (-inf, below "low")."""
    loc = front_localer()
    a, b = unit(0), unit(1)
    loc.localize(0, panorama(a))
    loc.localize(1, panorama(b))  # current node b is excluded: candidates compare with a
    cosines = np.linspace(0.0, 0.99, 11)
    views = panorama(b, {k + 1: mix(a, unit(k + 2), c) for k, c in enumerate(cosines)})
    emitted = [c.priority_word for c in loc.score_candidates(range(1, 12), views)]
    emitted += [
        c.priority_word for c in Localer(LocalerConfig(enabled=False)).score_candidates([0], views)
    ]
    emitted += [c.priority_word for c in Localer().score_candidates([0], views)]  # no memory
    assert set(emitted) == set(PRIORITY_WORDS)
    rank = {
        w: priority_value(CandidateInfo(0, 0.0, 1.0, "front", priority_word=w)) for w in emitted
    }
    assert all(np.isfinite(r) for r in rank.values())
    assert rank["high"] > rank["normal"] > rank["low"]


def test_bad_view_embeddings_name_the_shape() -> None:
    loc = Localer()
    with pytest.raises(ValueError, match=r"\[12, D\]"):
        loc.localize(0, np.zeros((8, D), dtype=np.float32))
    with pytest.raises(ValueError, match="NaN"):
        loc.localize(0, np.full((12, D), np.nan, dtype=np.float32))


def test_prompt_size_is_constant_over_200_steps() -> None:
    rng = np.random.default_rng(7)
    places = [rng.standard_normal((12, D)).astype(np.float32) for _ in range(25)]
    loc = Localer()
    lengths, line_counts = [], []
    for t in range(200):
        views = places[int(rng.integers(len(places)))] + 0.05 * rng.standard_normal((12, D))
        _, cands = loc.step(t, views.astype(np.float32), [0, 3, 6, 9, 11])
        text = loc.prompt_text(cands)
        lengths.append(len(text))
        line_counts.append(text.count("\n"))
    assert loc.revisit_count > 100  # the walk does come back
    assert len(set(line_counts)) == 1
    assert max(lengths[100:]) <= max(lengths[10:30]) + 40  # only digits may grow
    text = loc.prompt_text(cands, candidate_ids=["1", "2", "3", "4", "5"])
    assert "Candidate 5:" in text and "never at the cost of violating the instruction" in text
