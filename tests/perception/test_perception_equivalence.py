"""The vectorised tagger, describer and free-space code give the numbers of the plain
per-pixel formulas they replaced (kept here as references), on random panoramas."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from himemvln.core import VIEW_SPACING, ObjectLabel, Panorama, Waypoint, wrap_angle
from himemvln.perception.describe import ObjectLister, SimSemanticsTagger, SpatialDescriber
from himemvln.perception.describe.spatial import IdRuns, _median, _resample_mask
from himemvln.perception.describe.taggers import VisibleObject
from himemvln.perception.waypoints.freespace import (
    FreeSpaceConfig,
    _fill_gaps,
    _pixel_geometry,
    corridor_reach,
    free_range_profile,
)

LABELS = {
    0: ObjectLabel("nothing"),
    1: ObjectLabel("floor", "kitchen"),
    2: ObjectLabel("floor", "hallway"),
    3: ObjectLabel("wall", "kitchen"),
    4: ObjectLabel("wall", "hallway"),
    5: ObjectLabel("ceiling", "kitchen"),
    **{
        i: ObjectLabel(f"thing{i % 7}", ("kitchen", "hallway", None)[i % 3], i)
        for i in range(6, 30)
    },
    34: ObjectLabel("pole", None, 34),
}


def _panorama(rng: np.random.Generator, sem_size: int, depth_size: int) -> Panorama:
    """Blocky random ids (runs, as segmentation has), some unlabelled (30+), depth with holes."""
    blocks = rng.integers(0, 34, (12, 8, 8)).astype(np.int32)
    reps = -(-sem_size // 8)
    sem = np.kron(blocks, np.ones((reps, reps), np.int32))[:, :sem_size, :sem_size]
    sem[:, sem_size * 3 // 4 :, :] = rng.integers(1, 3)  # a floor band at the bottom
    sem[0, :16, 1::2] = 34  # poles one pixel wide: lost when the depth is half the size
    specks = rng.random(sem.shape) < 0.01
    sem[specks] = rng.integers(0, 34, int(specks.sum()))
    depth = rng.uniform(0.3, 6.0, (12, depth_size, depth_size)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.02] = 0.0
    rgb = np.zeros((12, 4, 4, 3), np.uint8)
    return Panorama(rgb=rgb, depth=depth, semantic=sem, labels=LABELS)


# -- the references: the per-mask code the tagger ran before -------------------------------------
def _ref_tag(
    t: SimSemanticsTagger, pano: Panorama, view: int, target: Waypoint | None
) -> tuple[tuple[VisibleObject, ...], str | None]:
    assert pano.semantic is not None
    sem = pano.semantic[view]
    ids, counts = np.unique(sem, return_counts=True)
    objects = []
    for inst, count in sorted(
        zip(ids.tolist(), counts.tolist(), strict=True), key=lambda ic: -ic[1]
    ):
        label = pano.labels.get(int(inst))
        share = count / float(sem.size)
        if label is None or share < t.min_share or label.category.lower() in t.skip:
            continue
        fact = SpatialDescriber().locate(pano.depth[view], sem == inst, pano.hfov_deg)
        objects.append(VisibleObject(label.category, fact.distance, fact.relation, share, inst))
        if len(objects) >= t.max_objects:
            break
    return tuple(objects), _ref_room(pano, view, target)


def _ref_room(pano: Panorama, view: int, target: Waypoint | None) -> str | None:
    assert pano.semantic is not None
    sem = pano.semantic[view]
    rooms = {i: lab.room for i, lab in pano.labels.items() if lab.room}
    floor_ids = [i for i, lab in pano.labels.items() if lab.category == "floor" and lab.room]
    if target is not None and floor_ids:
        depth = pano.depth[view]
        floor = _resample_mask(np.isin(sem, floor_ids), depth.shape)
        ids = _resample_mask(sem, depth.shape)
        h, w = depth.shape
        f = (w / 2.0) / np.tan(np.radians(pano.hfov_deg) / 2.0)
        bearing = wrap_angle(target.angle - view * VIEW_SPACING)
        col = int(np.clip(round(w / 2.0 - f * np.tan(bearing) - 0.5), 0, w - 1))
        band = slice(max(0, col - w // 32), min(w, col + w // 32 + 1))
        rows, cols = np.nonzero(floor[:, band])
        if rows.size:
            cols = cols + band.start
            rng = depth[rows, cols] * np.sqrt(1.0 + ((cols + 0.5 - w / 2.0) / f) ** 2)
            best = int(np.argmin(np.abs(rng - target.distance)))
            label = pano.labels.get(int(ids[rows[best], cols[best]]))
            if label is not None and label.room is not None:
                return label.room
    w = sem.shape[1]
    centre = sem[:, w // 3 : 2 * w // 3]
    pool = centre[np.isin(centre, floor_ids)] if floor_ids else centre.ravel()
    if pool.size == 0:
        pool = centre[np.isin(centre, list(rooms))]
    counts = Counter(rooms[int(i)] for i in pool.tolist() if int(i) in rooms)
    return counts.most_common(1)[0][0] if counts else None


@pytest.mark.parametrize(("sem_size", "depth_size"), [(32, 32), (64, 32), (16, 32), (40, 48)])
def test_sim_tagger_matches_the_per_mask_reference(sem_size: int, depth_size: int) -> None:
    rng = np.random.default_rng(sem_size * 100 + depth_size)
    tagger = SimSemanticsTagger(min_share=0.004)
    assert isinstance(tagger, ObjectLister)
    for _ in range(3):
        pano = _panorama(rng, sem_size, depth_size)
        for view in range(12):
            target = Waypoint(view * VIEW_SPACING + rng.uniform(-0.3, 0.3), rng.uniform(0.3, 4))
            for tgt in (target, None):
                tags = tagger.tag(pano, view, tgt)
                assert (tags.objects, tags.room) == _ref_tag(tagger, pano, view, tgt)
            assert tagger.view_objects(pano, view) == tags.objects


def test_room_ties_go_to_the_room_seen_first() -> None:
    # The centre strip holds as many kitchen as hallway floor pixels; hallway comes first.
    sem = np.full((12, 8, 9), 3, np.int32)
    sem[:, 0, 3:6] = 2
    sem[:, 1, 3:6] = 1
    pano = Panorama(
        rgb=np.zeros((12, 4, 4, 3), np.uint8),
        depth=np.ones((12, 8, 9), np.float32),
        semantic=sem,
        labels=LABELS,
    )
    assert SimSemanticsTagger().tag(pano, 0).room == "hallway" == _ref_room(pano, 0, None)
    sem[:, 0, 3:6], sem[:, 1, 3:6] = 1, 2
    pano = Panorama(rgb=pano.rgb, depth=pano.depth, semantic=sem, labels=LABELS)
    assert SimSemanticsTagger().tag(pano, 0).room == "kitchen" == _ref_room(pano, 0, None)


def test_id_runs_count_and_collect_like_unique_and_flatnonzero() -> None:
    rng = np.random.default_rng(3)
    images = np.kron(rng.integers(-5, 40, (3, 5, 5)), np.ones((3, 4), np.int64))
    runs = IdRuns.of(images)
    table = list(zip(runs.views.tolist(), runs.ids.tolist(), runs.counts.tolist(), strict=True))
    expected = []
    for view, image in enumerate(images):
        ids, counts = np.unique(image, return_counts=True)
        expected += [(view, i, c) for i, c in zip(ids.tolist(), counts.tolist(), strict=True)]
    assert table == expected
    rows = [5, 0, len(table) - 1]
    idx, cols = runs.pixels(rows)
    flat = images.reshape(len(images), -1)
    want = [
        v * flat.shape[1] + np.flatnonzero(flat[v] == i) for v, i, _ in map(table.__getitem__, rows)
    ]
    assert idx.tolist() == np.concatenate(want).tolist()
    assert cols.tolist() == (idx % images.shape[2]).tolist()


def test_median_is_numpys() -> None:
    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 4, 7, 10, 101, 1000):
        values = np.round(rng.uniform(0, 5, n), int(rng.integers(1, 4)))
        assert _median(values) == float(np.median(values))
        ints = rng.integers(0, 64, n)
        assert _median(ints) == float(np.median(ints))


# -- free space: the whole-panorama float64 formulas ---------------------------------------------
def _ref_free(depth: np.ndarray, hfov: float, max_depth: float, c: FreeSpaceConfig) -> np.ndarray:
    _, height, width = depth.shape
    inv_cos, v_over_f, bins = _pixel_geometry(height, width, hfov, c.row_stride, c.fine_bins)
    z = depth[:, :: c.row_stride, :].astype(np.float64)
    valid, far = z > 0.0, z >= 0.99 * max_depth
    rng = z * inv_cos[None, None, :]
    h = c.camera_height - z * v_over_f[None, :, None]
    obstacle = valid & ~far & ((h > c.min_obstacle_height) & (h < c.max_obstacle_height))
    obstacle |= valid & ~far & (h < -c.min_obstacle_height)
    seen_free = valid & (far | (np.abs(h) <= c.min_obstacle_height))
    obstacle_min = np.where(obstacle, rng, np.inf).min(axis=1)
    i, j = -1, -1 - c.occlusion_rows
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = z[:, j, :] / z[:, i, :]
    hidden = np.where(
        obstacle[:, i]
        & obstacle[:, j]
        & (np.abs(h[:, i] - h[:, j]) < c.flat_tolerance)
        & (ratio > 0.5 * (1.0 + v_over_f[i] / v_over_f[j])),
        rng[:, i] * c.occluded_fraction,
        np.inf,
    )
    obstacle_min = np.minimum(obstacle_min, hidden).ravel()
    floor_max = np.where(seen_free, rng, -np.inf).max(axis=1).ravel()
    obs = np.full(c.fine_bins, np.inf)
    np.minimum.at(obs, bins.ravel(), obstacle_min)
    seen = np.full(c.fine_bins, -np.inf)
    np.maximum.at(seen, bins.ravel(), floor_max)
    free = np.minimum(obs, np.where(np.isfinite(seen), seen, np.inf))
    sampled = np.zeros(c.fine_bins, bool)
    sampled[bins.ravel()] = True
    return _fill_gaps(np.where(np.isfinite(free), free, 0.0), sampled)


def _ref_reach(free: np.ndarray, query: np.ndarray, clearance: float, per_m: float) -> np.ndarray:
    n = free.shape[0]
    delta = (np.arange(n) * (2 * math.pi / n))[None, :] - query[:, None]
    radius = clearance + per_m * free[None, :]
    along = free[None, :] * np.cos(delta)
    lateral = np.abs(free[None, :] * np.sin(delta))
    stop = along - np.sqrt(np.maximum(radius**2 - lateral**2, 0.0))
    stop = np.where(free[None, :] <= radius, 0.0, stop)
    reach = np.where((along > 1e-3) & (lateral < radius), stop, np.inf).min(axis=1)
    own = np.round(query / (2 * math.pi / n)).astype(np.int64) % n
    return np.maximum(np.minimum(reach, free[own] - clearance), 0.0)


@pytest.mark.parametrize("size", [64, 96])
def test_free_space_and_reach_match_the_float64_reference(size: int) -> None:
    rng = np.random.default_rng(size)
    config = FreeSpaceConfig()
    for _ in range(3):
        depth = rng.uniform(0.2, 10.0, (12, size, size)).astype(np.float32)
        depth[rng.random(depth.shape) < 0.03] = 0.0
        # right at the max-range threshold, where a float32 compare would differ
        depth[rng.random(depth.shape) < 0.03] = np.float32(0.99 * 10.0)
        depth[:, -size // 4 :, :] = rng.uniform(1.2, 1.6)  # a floor-ish band, flat rows
        free = free_range_profile(depth, 90.0, 10.0, config)
        assert np.array_equal(free, _ref_free(depth, 90.0, 10.0, config))
        query = np.arange(120) * (2 * math.pi / 120)
        assert np.array_equal(
            corridor_reach(free, query, 0.18, 0.01), _ref_reach(free, query, 0.18, 0.01)
        )
        odd = rng.uniform(0, 2 * math.pi, 7).astype(np.float32)
        assert np.array_equal(corridor_reach(free, odd, 0.1), _ref_reach(free, odd, 0.1, 0.0))
