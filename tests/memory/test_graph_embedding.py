"""VisualGraphMemory storage and the location embedding's view weights."""

from __future__ import annotations

import numpy as np
import pytest

from himemvln.memory import ViewWeights, VisualGraphMemory, fan_embeddings, location_embedding


def test_fan_is_centred_and_views_are_counter_clockwise() -> None:
    w = ViewWeights()
    # default fan: views 10, 11, 0, 1, 2 (-60..+60 deg), the front weighted most
    vec = w.vector(0)
    assert np.nonzero(vec)[0].tolist() == [0, 1, 2, 10, 11]
    assert vec[0] > vec[1] == vec[11] > vec[2] == vec[10] > 0
    # centred on view 3 (90 deg left): views 1..5
    assert np.nonzero(w.vector(3))[0].tolist() == [1, 2, 3, 4, 5]


def test_location_embedding_is_the_normalised_weighted_sum() -> None:
    rng = np.random.default_rng(0)
    views = rng.standard_normal((12, 8)).astype(np.float32) * 5.0
    unit = views / np.linalg.norm(views, axis=1, keepdims=True)
    w = ViewWeights(offsets=(0, 1, -1), weights=(1.0, 0.5, 0.25))
    expected = unit[0] + 0.5 * unit[1] + 0.25 * unit[11]
    expected /= np.linalg.norm(expected)
    np.testing.assert_allclose(location_embedding(views, w), expected, atol=1e-6)
    fans = fan_embeddings(views, w, [0, 6])
    np.testing.assert_allclose(fans[0], expected, atol=1e-6)
    back = unit[6] + 0.5 * unit[7] + 0.25 * unit[5]
    np.testing.assert_allclose(fans[1], back / np.linalg.norm(back), atol=1e-6)


def test_uniform_weights_are_heading_invariant() -> None:
    rng = np.random.default_rng(1)
    views = rng.standard_normal((12, 8)).astype(np.float32)
    turned = np.roll(views, 4, axis=0)  # the same place, the agent turned by 120 deg
    u = ViewWeights.uniform()
    np.testing.assert_allclose(
        location_embedding(views, u), location_embedding(turned, u), atol=1e-6
    )
    assert float(location_embedding(views) @ location_embedding(turned)) < 0.99


@pytest.mark.parametrize(
    ("offsets", "weights", "match"),
    [((0, 1), (1.0,), "same length"), ((0, 12), (1.0, 1.0), "repeat"), ((0,), (-1.0,), ">= 0")],
)
def test_bad_view_weights_are_rejected(offsets, weights, match) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=match):
        ViewWeights(offsets=offsets, weights=weights)


def test_memory_grows_past_its_capacity_and_keeps_everything() -> None:
    rng = np.random.default_rng(2)
    vecs = rng.standard_normal((300, 32)).astype(np.float32)
    vecs /= np.linalg.norm(vecs, axis=1, keepdims=True)
    mem = VisualGraphMemory(capacity=4)
    for i, v in enumerate(vecs):
        assert mem.add_node(v, step=i, position=(float(i), 0.0, 0.0)) == i
    np.testing.assert_array_equal(mem.embeddings(), vecs)
    assert mem.position(299) == (299.0, 0.0, 0.0)
    sims = mem.similarities(vecs[:3])
    assert sims.shape == (300, 3)
    np.testing.assert_allclose(sims, vecs @ vecs[:3].T, atol=1e-5)
    np.testing.assert_allclose(mem.similarities(vecs[5]), vecs @ vecs[5], atol=1e-5)


def test_blocked_similarities_equal_one_matmul() -> None:
    """Past ~4 MB the product runs in row blocks: same numbers."""
    rng = np.random.default_rng(3)
    vecs = rng.standard_normal((1100, 1024)).astype(np.float32)  # 4.5 MB: blocked path
    mem = VisualGraphMemory()
    for i, v in enumerate(vecs):
        mem.add_node(v, i)
    q = rng.standard_normal((6, 1024)).astype(np.float32)
    np.testing.assert_allclose(mem.similarities(q), vecs @ q.T, rtol=1e-4, atol=1e-3)


def test_memory_checks_dims_nodes_and_json() -> None:
    mem = VisualGraphMemory()
    assert mem.similarities(np.ones(4, dtype=np.float32)).shape == (0,)
    mem.add_node(np.ones(4, dtype=np.float32), 0)
    with pytest.raises(ValueError, match="dim"):
        mem.add_node(np.ones(5, dtype=np.float32), 1)
    with pytest.raises(IndexError, match="node 3"):
        mem.visit_count(3)
    assert not mem.add_edge(0, 0)
    with pytest.raises(ValueError, match="include_embeddings"):
        VisualGraphMemory.from_json(mem.to_json())
    with pytest.raises(ValueError, match="read-only"):
        mem.embeddings()[0, 0] = 2.0
