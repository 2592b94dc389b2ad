"""Navigable space: erosion, geodesic fields, shortest paths."""

from __future__ import annotations

import math
import random

import numpy as np
from house_fixtures import box_room, cube, two_rooms
from scipy import ndimage

from himemvln.envs.house.navgrid import NavGrid, path_length


def test_grid_cells_and_erosion() -> None:
    spec = box_room()
    grid = NavGrid(spec, agent_radius=0.18)
    assert grid.cell <= 0.05
    clearance = ndimage.distance_transform_edt(grid.free) * grid.cell
    assert np.all(clearance[grid.navigable] > 0.18)
    # the room interior runs from 0.05 to 5.95 (walls 0.1 thick): about 0.23 m kept clear
    assert grid.is_navigable((3.0, 2.0))
    assert grid.is_navigable((0.35, 2.0)) and not grid.is_navigable((0.15, 2.0))
    assert not grid.is_navigable((-1.0, 2.0))
    assert grid.room_at((3.0, 2.0)) == 0 and grid.room_at((-1.0, 2.0)) is None


def test_geodesic_equals_euclid_in_open_space() -> None:
    grid = NavGrid(box_room(8.0, 8.0))
    rng = random.Random(0)
    for _ in range(20):
        a, b = grid.sample_point(rng), grid.sample_point(rng)
        d = math.dist(a, b)
        if d > 0.5:
            assert abs(grid.geodesic_distance(a, b) - d) <= 0.01 * d + 0.01


def test_geodesic_goes_round_obstacles_and_through_doors() -> None:
    grid = NavGrid(two_rooms())
    a, b = (2.0, 3.0), (6.0, 3.0)
    d = grid.geodesic_distance(a, b)
    # through the doorway at (4, 1): at least the two straight legs
    assert d >= math.dist(a, (4.0, 1.4)) + math.dist((4.0, 1.4), b) - 0.05
    path = grid.shortest_path(a, b)
    assert path[0] == a and path[-1] == b
    assert all(grid.segment_free(p, q) for p, q in zip(path[:-1], path[1:], strict=True))
    assert abs(path_length(path) - d) <= 0.02 * d
    # the path goes through the doorway opening
    assert any(abs(p[0] - 4.0) < 0.6 and abs(p[1] - 1.0) < 0.5 for p in path)


def _least_clearance(grid: NavGrid, path) -> float:
    return min(grid.segment_clearance(p, q) for p, q in zip(path[:-1], path[1:], strict=True))


def test_clear_path_keeps_off_the_door_frame() -> None:
    grid = NavGrid(two_rooms())
    a, b = (2.0, 3.0), (6.0, 3.0)
    d = grid.geodesic_distance(a, b)
    shortest, clear = grid.shortest_path(a, b), grid.clear_path(a, b)  # margin 5 cm
    assert clear[0] == a and clear[-1] == b
    # the shortest path grazes the frame's corners at the agent radius; the clear one keeps
    # 5 cm more, for under 2 % more length on this sharp double turn (two 90-degree bends)
    assert _least_clearance(grid, shortest) == 0.0
    assert _least_clearance(grid, clear) >= 0.05 - 1e-9
    assert d <= path_length(clear) <= 1.02 * d
    wider = grid.clear_path(a, b, margin=0.15)
    assert _least_clearance(grid, wider) >= 0.15 - 1e-9
    assert path_length(wider) > path_length(clear)  # each bend costs about margin x angle
    assert any(abs(p[0] - 4.0) < 0.6 and abs(p[1] - 1.0) < 0.5 for p in clear)
    assert grid.clear_path(a, b, margin=0.0) == shortest
    assert grid.clear_path((-5.0, 0.0), b) == []


def test_clear_paths_are_navigable_and_near_shortest(house3, grid3) -> None:
    rng = random.Random(2)
    for _ in range(8):
        a, b = grid3.sample_point(rng), grid3.sample_point(rng)
        d = grid3.geodesic_distance(a, b)
        if d < 1.0:
            continue
        path = grid3.clear_path(a, b)
        assert all(grid3.segment_free(p, q) for p, q in zip(path[:-1], path[1:], strict=True))
        assert path_length(path) / d < 1.04
        assert _least_clearance(grid3, path) >= _least_clearance(grid3, grid3.shortest_path(a, b))


def test_paths_track_the_field(house3, grid3) -> None:
    rng = random.Random(1)
    for _ in range(12):
        a, b = grid3.sample_point(rng), grid3.sample_point(rng)
        d = grid3.geodesic_distance(a, b)
        path = grid3.shortest_path(a, b)
        assert all(grid3.segment_free(p, q) for p, q in zip(path[:-1], path[1:], strict=True))
        if d > 1.0:
            assert abs(path_length(path) / d - 1.0) < 0.02


def test_fields_are_cached_and_unreachable_is_inf() -> None:
    spec = box_room(objects=(cube(0, 3.0, 2.0, 0.5),))
    grid = NavGrid(spec)
    f1 = grid.geodesic_field((1.0, 1.0))
    assert grid.geodesic_field((1.0, 1.0)) is f1
    assert not grid.is_navigable((3.0, 2.0))  # under the cube
    assert math.isinf(f1.distance_at((3.0, 2.0)))
    assert math.isinf(f1.distance_at((-5.0, 0.0)))
    assert grid.shortest_path((-5.0, 0.0), (1.0, 1.0)) == []
    # a goal just inside an obstacle's clearance snaps onto the grid
    g = grid.geodesic_field((3.0, 1.62))
    assert g.snapped_goal != (3.0, 1.62)
    assert math.isfinite(g.distance_at((1.0, 1.0)))


def _whole_grid_field(grid: NavGrid, goal: tuple[float, float]) -> np.ndarray:
    """The field as first written: fast marching over the whole grid, every navigable cell
    unmasked, then everything off the goal's component set to inf (the reference)."""
    import skfmm

    xs, zs = grid.frame.centres()
    r0 = 3 * grid.cell
    euclid = np.hypot(xs - goal[0], zs - goal[1])
    d = skfmm.distance(np.ma.MaskedArray(euclid - r0, mask=~grid.navigable), dx=grid.cell)
    data = np.where(np.ma.getmaskarray(d), np.inf, np.ma.getdata(d) + r0)
    inside = (euclid < r0) & grid.navigable & np.isfinite(data)
    data[inside] = euclid[inside]
    data[grid.labels != grid.labels[grid.frame.to_cell(goal)]] = np.inf
    return data


def test_field_on_the_component_box_matches_the_whole_grid(grid3) -> None:
    # marching runs on the goal component's bounding box only; on a generated house that
    # must give the whole-grid field to rounding, so the metrics (NE, SR, SPL) are unchanged
    rng = random.Random(5)
    for _ in range(4):
        goal = grid3.sample_point(rng)
        grid3.clear_cache()
        got = grid3.geodesic_field(goal).distance
        want = _whole_grid_field(grid3, goal)
        assert got.shape == want.shape
        assert np.array_equal(np.isfinite(got), np.isfinite(want))
        finite = np.isfinite(want)
        assert np.abs(got[finite] - want[finite]).max() <= 1e-9
        assert want[finite].max() > 5.0  # a real house: the field spans several rooms


def test_exact_segment_test_is_stricter_than_any_sampling(grid3) -> None:
    rng = random.Random(3)
    checked = 0
    for _ in range(400):
        a = grid3.sample_point(rng)
        angle = rng.random() * 2 * math.pi
        b = (a[0] + 0.25 * math.cos(angle), a[1] + 0.25 * math.sin(angle))
        if grid3.segment_free_exact(a, b):
            checked += 1
            # free for every sampling: the plain test on the step, its halves, and nudged ends
            assert grid3.segment_free(a, b)
            mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
            assert grid3.segment_free(a, mid) and grid3.segment_free(mid, b)
            assert grid3.segment_free(a, (b[0] + 1e-12, b[1] - 1e-12))
    assert checked > 100
    # a step into a wall is refused; one along open floor passes
    assert not grid3.segment_free_exact((-50.0, 0.0), (-49.0, 0.0))
