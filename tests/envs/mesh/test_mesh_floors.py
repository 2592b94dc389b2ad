"""Navigable space from a mesh: floors, clearance, obstacles, steps and stairs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mesh_scenes import box, stairs_scene, walls_around, write_glb

from himemvln.envs.mesh.floors import FloorSettings, floor_layers, level_grid
from himemvln.envs.mesh.loader import load_surface_mesh
from himemvln.errors import EnvError

SETTINGS = FloorSettings(cell=0.05, agent_radius=0.1)


def _grid(parts, tmp_path, start, settings=SETTINGS):
    mesh = load_surface_mesh(write_glb(parts, tmp_path / "scene.glb"))
    return level_grid(floor_layers(mesh, settings), start)


def _room(*extra):
    return [box((-2, -0.1, -2), (2, 0, 2)), *walls_around(-2, -2, 2, 2), *extra]


def test_an_empty_room_is_navigable_up_to_the_agent_radius_from_its_walls(tmp_path):
    g = _grid(_room(), tmp_path, (0.0, 0.0, 0.0))
    assert g.is_navigable((0.0, 0.0)) and g.is_navigable((1.85, 1.85))
    assert not g.is_navigable((1.95, 0.0))  # within 0.1 m of the wall
    assert g.navigable_area() == pytest.approx(3.8 * 3.8, rel=0.03)
    assert g.floor_height((0.5, 0.5)) == pytest.approx(0.0, abs=1e-4)
    assert g.geodesic_distance((-1.5, 0.0), (1.5, 0.0)) == pytest.approx(3.0, rel=0.01)


def test_furniture_blocks_by_clearance_and_by_its_sides(tmp_path):
    table = [box((-0.5, 0.72, -0.5), (0.5, 0.77, 0.5))]  # a top only: nothing below it
    table += [
        box((x, 0, z), (x + 0.05, 0.72, z + 0.05)) for x in (-0.5, 0.45) for z in (-0.5, 0.45)
    ]
    cabinet = [box((1.0, 0, -1.5), (1.6, 0.5, -1.0))]
    g = _grid(_room(*table, *cabinet), tmp_path, (-1.5, 0.0, 1.5))
    assert not g.is_navigable((0.0, 0.0))  # under the table top: 0.72 m of clearance
    assert not g.is_navigable((1.3, -1.25))  # the cabinet
    assert g.is_navigable((-1.0, 0.0)) and g.is_navigable((1.3, 0.0))


def test_an_overhead_beam_blocks_only_below_the_agent_height(tmp_path):
    low = box((-1, 1.0, -0.2), (1, 1.2, 0.2))  # not wall to wall: the room stays one
    high = box((-2, 1.8, 0.8), (2, 2.0, 1.2))
    g = _grid(_room(low, high), tmp_path, (0.0, 0.0, -1.0))
    assert not g.is_navigable((0.0, 0.0))
    assert g.is_navigable((0.0, 1.0))


def test_a_step_within_the_climb_connects_and_a_higher_one_does_not(tmp_path):
    low_step = box((0.0, 0, -2), (2, 0.15, 0.0))
    g = _grid(_room(low_step), tmp_path, (-1.0, 0.0, -1.0))
    assert g.is_navigable((1.0, -1.0)) and g.floor_height((1.0, -1.0)) == pytest.approx(
        0.15, abs=1e-4
    )  # float32 ray hits
    high_step = box((0.0, 0, -2), (2, 0.4, 0.0))
    g = _grid(_room(high_step), tmp_path, (-1.0, 0.0, -1.0))
    assert not g.is_navigable((1.0, -1.0))
    assert g.is_navigable((1.0, 1.0))


def test_stairs_connect_two_floors_and_the_geodesic_climbs_them(tmp_path):
    g = _grid(stairs_scene(), tmp_path, (0.0, 0.0, 0.6))
    upper = (7.0, 0.6)
    assert g.is_navigable(upper)
    assert g.floor_height(upper) == pytest.approx(1.7, abs=1e-3)
    assert g.floor_height((3.55, 0.6)) == pytest.approx(0.17 * 6, abs=1e-3)
    d = g.geodesic_distance((0.0, 0.6), upper)
    # 2 m of floor, the flight as its ramp (3 m run, 1.7 m rise), 2 m of floor
    expected = 2.0 + math.hypot(3.0, 1.7) + 2.0
    assert d == pytest.approx(expected, rel=0.03)
    assert d > 7.0 + 0.2  # more than the plan distance: the climb counts


def test_the_level_is_chosen_from_the_start_height(tmp_path):
    mesh = load_surface_mesh(write_glb(stairs_scene(rise=0.5, steps=4), tmp_path / "s.glb"))
    layers = floor_layers(mesh, SETTINGS)  # 0.5 m steps: the floors are not connected
    ground = level_grid(layers, (0.0, 0.0, 0.6))
    upper = level_grid(layers, (6.0, 2.0, 0.6))
    assert ground.is_navigable((0.0, 0.6)) and not ground.is_navigable((6.0, 0.6))
    assert upper.is_navigable((6.0, 0.6)) and not upper.is_navigable((0.0, 0.6))
    with pytest.raises(EnvError, match="not on a walkable floor"):
        level_grid(layers, (0.0, 1.0, 0.6))


def test_heights_follow_the_floor_on_every_cell(tmp_path):
    g = _grid(stairs_scene(), tmp_path, (0.0, 0.0, 0.6))
    assert g.heights is not None
    h = g.heights[g.navigable]
    assert np.all(np.isfinite(h)) and h.min() == pytest.approx(0.0, abs=1e-3)
    assert h.max() == pytest.approx(1.7, abs=1e-3)
