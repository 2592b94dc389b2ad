"""The ring of 12 views under cyclic shifts, the depth signature and per-house normalisation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from himemvln.memory import (
    Localer,
    LocalerConfig,
    ThresholdSchedule,
    ViewWeights,
    VisualGraphMemory,
)
from himemvln.memory.depth_signature import THUMB_COLS, THUMB_ROWS, depth_thumbnail
from himemvln.memory.localer import PAPER_SCHEDULE
from himemvln.memory.ring import aligned_similarities, mean_view, rotate, unit_views

D = 24


def random_ring(seed: int, d: int = D) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return unit_views(rng.standard_normal((12, d)).astype(np.float32))


def test_rotate_moves_view_k_plus_shift_to_k() -> None:
    ring = np.arange(12)[:, None] * np.ones((12, 2))
    assert rotate(ring, 3)[:, 0].tolist() == [3, 4, 5, 6, 7, 8, 9, 10, 11, 0, 1, 2]
    assert rotate(rotate(ring, 5), 7).tolist() == ring.tolist()  # 5 + 7 = a full turn


def test_a_turned_panorama_matches_at_its_shift_only_with_shifts() -> None:
    stored = random_ring(0)
    turned = np.roll(stored, 4, axis=0)  # the agent came back facing 120 deg to the left
    w = np.ones(12, np.float32)
    sims, shifts = aligned_similarities(stored[None], turned, w)
    assert sims[0] == pytest.approx(1.0, abs=1e-6) and shifts[0] == 4
    fixed, _ = aligned_similarities(stored[None], turned, w, shifts=False)
    assert fixed[0] < 0.5  # view k against view k: another scene
    # by hand: the mean of the 12 aligned per-view cosines
    by_hand = np.mean([stored[k] @ turned[(k + 4) % 12] for k in range(12)])
    assert sims[0] == pytest.approx(by_hand, abs=1e-6)
    np.testing.assert_allclose(mean_view(stored), mean_view(turned), atol=1e-6)


def test_weights_weigh_the_nodes_views() -> None:
    stored = random_ring(1)
    query = stored.copy()
    query[0] = random_ring(2)[0]  # only view 0 differs
    front = np.array([5.0] + [1.0] * 11, np.float32)
    uniform = np.ones(12, np.float32)
    s_front, _ = aligned_similarities(stored[None], query, front, shifts=False)
    s_uniform, _ = aligned_similarities(stored[None], query, uniform, shifts=False)
    assert s_front[0] < s_uniform[0] < 1.0


def ring_config(**kw: object) -> LocalerConfig:
    """The ring without per-house normalisation, so that similarities are worked out by hand."""
    base: dict[str, object] = dict(schedule=ThresholdSchedule.constant(0.9), house_centring=0.0)
    return LocalerConfig(**{**base, **kw})  # type: ignore[arg-type]


def test_localer_finds_a_return_facing_the_other_way() -> None:
    """Place A, place B, then A again turned by 180 deg: a revisit of node 0 at shift 6 with
    the ring; a single embedding of the -60..+60 deg fan sees a new place."""
    a, b = random_ring(3), random_ring(4)
    back = np.roll(a, 6, axis=0)
    ring = Localer(ring_config())
    fan = Localer(LocalerConfig(ring_matching=False, view_weights=ViewWeights()))
    for loc in (ring, fan):
        loc.localize(0, a)
        loc.localize(1, b)
    found = ring.localize(2, back)
    assert (found.is_revisit, found.node, found.shift) == (True, 0, 6)
    assert found.similarity == pytest.approx(1.0, abs=1e-5)
    missed = fan.localize(2, back)
    assert not missed.is_revisit and missed.similarity < PAPER_SCHEDULE.threshold(2)
    off = Localer(ring_config(cyclic_shifts=False)).localize  # the ablation: no shifts
    off(0, a)
    assert not off(1, back).is_revisit


def test_momentum_updates_the_aligned_ring() -> None:
    a = random_ring(5)
    noise = random_ring(6)
    seen = unit_views(np.roll(a, 3, axis=0) + 0.3 * noise)  # a, turned by 3 views, noisy
    loc = Localer(ring_config(schedule=ThresholdSchedule.constant(0.5)))
    loc.localize(0, a)
    out = loc.localize(1, seen)
    assert out.is_revisit and out.shift == 3
    expected = unit_views(0.85 * a + 0.15 * rotate(seen, 3))
    np.testing.assert_allclose(loc.memory.ring(0), expected, atol=1e-5)


def test_shortlist_aligns_the_nearest_nodes_and_finds_the_same_place() -> None:
    mem = VisualGraphMemory()
    rings = [random_ring(10 + i) for i in range(40)]
    for i, r in enumerate(rings):
        mem.add_node(r[0], i, ring=r)
    query = np.roll(rings[17], 5, axis=0)
    w = np.ones(12, np.float32)
    full, full_shift = mem.ring_similarities(query, w)
    short, short_shift = mem.ring_similarities(query, w, shortlist=8)
    assert int(np.argmax(full)) == int(np.argmax(short)) == 17
    assert full_shift[17] == short_shift[17] == 5
    assert np.isinf(short).sum() == 40 - 8 and np.isfinite(full).all()


def test_memory_refuses_mixing_nodes_with_and_without_rings() -> None:
    mem = VisualGraphMemory()
    mem.add_node(np.ones(D, np.float32), 0, ring=random_ring(0))
    with pytest.raises(ValueError, match="give ring="):
        mem.add_node(np.ones(D, np.float32), 1)
    with pytest.raises(ValueError, match=r"\[12, R\]"):
        mem.add_node(np.ones(D, np.float32), 1, ring=np.ones((8, D), np.float32))
    plain = VisualGraphMemory()
    plain.add_node(np.ones(D, np.float32), 0)
    with pytest.raises(ValueError, match="keep no ring"):
        plain.add_node(np.ones(D, np.float32), 1, ring=random_ring(0))


def test_rings_round_trip_through_json_and_the_episode_goes_on_the_same() -> None:
    rng = np.random.default_rng(8)
    places = [rng.standard_normal((12, D)).astype(np.float32) for _ in range(6)]
    walk = places + [np.roll(p, 2, axis=0) for p in places[:3]]
    cfg = ring_config(house_centring=0.5, schedule=ThresholdSchedule.constant(0.8))
    loc = Localer(cfg)
    for t, p in enumerate(walk):
        loc.localize(t, p)
    assert loc.revisit_count == 3
    back = Localer.from_json(json.loads(json.dumps(loc.to_json(include_embeddings=True))), cfg)
    for node in range(len(loc.memory)):
        np.testing.assert_array_equal(back.memory.ring(node), loc.memory.ring(node))
    nxt = np.roll(places[4], 7, axis=0)
    assert back.localize(9, nxt) == loc.localize(9, nxt)


def test_depth_thumbnail_blocks_and_missing_readings() -> None:
    depth = np.full((12, 64, 96), 2.0, np.float32)
    depth[0, :, :6] = 0.0  # no reading: counted as the camera's range
    thumb = depth_thumbnail(depth, max_depth=10.0)
    assert thumb.shape == (12, THUMB_ROWS, THUMB_COLS)
    assert thumb[1, 0, 0] == pytest.approx(np.log(2.25), abs=1e-6)
    assert thumb[0, 3, 0] == pytest.approx(np.log(10.25), abs=1e-6)  # the block of 6 columns
    with pytest.raises(ValueError, match=r"\[12, H, W\]"):
        depth_thumbnail(np.ones((4, 64, 64), np.float32))
    with pytest.raises(ValueError, match="NaN"):
        depth_thumbnail(np.full((12, 64, 64), np.nan, np.float32))


def test_depth_tells_apart_two_places_that_look_alike() -> None:
    """Two rooms with the same views but walls at other distances: one place to the images,
    two with the depth signature."""
    views = random_ring(9)
    near, far = np.full((12, 32, 32), 1.0, np.float32), np.full((12, 32, 32), 1.0, np.float32)
    far[:, :, 16:] = 6.0  # a doorway on the right of every view
    near[::2, :, :16] = 4.0
    runs = {}
    for weight in (0.0, 0.5):
        loc = Localer(ring_config(depth_weight=weight))
        loc.localize(0, views, depth_thumbnail=depth_thumbnail(near))
        runs[weight] = loc.localize(1, views, depth_thumbnail=depth_thumbnail(far)).is_revisit
    assert runs == {0.0: True, 0.5: False}
    with pytest.raises(ValueError, match="depth_thumbnail="):
        Localer(ring_config(depth_weight=0.5)).localize(0, views)


def test_house_centring_removes_what_every_view_of_the_house_shares() -> None:
    """Two places of one house, both dominated by the house's look (one direction shared by
    every view): alike without the per-house normalisation, told apart with it."""
    rng = np.random.default_rng(11)
    house = unit_views(rng.standard_normal((1, D)).astype(np.float32))[0]
    places = [
        unit_views(10.0 * house + rng.standard_normal((12, D)).astype(np.float32)) for _ in range(2)
    ]
    sims = {}
    for share in (0.0, 0.9):
        loc = Localer(ring_config(house_centring=share, schedule=ThresholdSchedule.constant(0.7)))
        loc.localize(0, places[0])
        out = loc.localize(1, places[1])
        sims[share] = (out.similarity, out.is_revisit)
    assert sims[0.0][1] and not sims[0.9][1]
    assert sims[0.9][0] < sims[0.0][0] - 0.3
    with pytest.raises(ValueError, match="house_centring"):
        LocalerConfig(house_centring=1.0)
