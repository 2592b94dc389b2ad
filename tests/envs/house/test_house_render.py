"""Rendering: shapes and dtypes, orientation (view 3 looks left), z-depth, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from house_fixtures import box_room, cube

from himemvln.core import ObjectLabel, Panorama
from himemvln.envs.house.generate import generate_house
from himemvln.envs.house.mesh import build_mesh
from himemvln.envs.house.navgrid import NavGrid
from himemvln.envs.house.surfaces import house_renderer
from himemvln.envs.raycast import CameraConfig

SMALL = CameraConfig(rgb_size=48, depth_size=64)


def render(spec, position, heading=0.0, config=SMALL) -> tuple[Panorama, dict]:
    with house_renderer(build_mesh(spec), config) as r:
        return r.render(position, heading), r.labels


def id_of(labels: dict[int, ObjectLabel], category: str, instance: int) -> int:
    return next(
        i for i, lab in labels.items() if lab.category == category and lab.instance == instance
    )


def test_shapes_and_dtypes_small() -> None:
    pano, labels = render(box_room(), (3.0, 0.0, 2.0))
    assert pano.rgb.shape == (12, 48, 48, 3) and pano.rgb.dtype == np.uint8
    assert pano.depth.shape == (12, 64, 64) and pano.depth.dtype == np.float32
    assert pano.semantic is not None
    assert pano.semantic.shape == (12, 64, 64) and pano.semantic.dtype == np.int32
    assert set(np.unique(pano.semantic).tolist()) <= set(pano.labels)
    assert pano.hfov_deg == 90.0 and pano.max_depth == 10.0
    assert labels[0] == ObjectLabel("nothing")
    cats = {pano.labels[int(i)].category for i in np.unique(pano.semantic)}
    assert {"floor", "wall", "ceiling"} <= cats
    floor = id_of(labels, "floor", 0)
    assert labels[floor].room == "living room"


def test_default_sizes(house3, grid3) -> None:
    p = grid3.nearest_navigable(house3.rooms[0].center, main_only=True)
    pano, _ = render(house3, p, 0.3, CameraConfig())
    assert pano.rgb.shape == (12, 224, 224, 3)
    assert pano.depth.shape == (12, 256, 256)
    assert pano.semantic is not None and pano.semantic.shape == (12, 256, 256)
    assert 0.0 < float(pano.depth.max()) <= 10.0
    # rooms look different: the panorama is not flat
    assert pano.rgb.std() > 10


def test_semantic_off() -> None:
    pano, _ = render(box_room(), (3.0, 2.0), config=CameraConfig(16, 16, semantic=False))
    assert pano.semantic is None


def test_view_3_looks_left() -> None:
    # agent at the centre facing -z: its left is -x; a cube 2 m to the left
    spec = box_room(8.0, 8.0, objects=(cube(0, 2.0, 4.0),))
    pano, labels = render(spec, (4.0, 0.0, 4.0), heading=0.0)
    cid = id_of(labels, "cabinet", 0)
    sem = pano.semantic
    assert sem is not None
    h, w = sem.shape[1:]
    centre = sem[:, h // 2 - 2 : h // 2 + 2, w // 2 - 2 : w // 2 + 2]
    assert np.all(centre[3] == cid)  # left
    for k in (0, 6, 9):  # front, back, right
        assert not np.any(centre[k] == cid)
    # the same, facing +x (heading -90 deg): the cube is now behind, in view 6
    pano, _ = render(spec, (4.0, 0.0, 4.0), heading=-math.pi / 2)
    assert pano.semantic is not None
    assert np.all(pano.semantic[6, h // 2 - 2 : h // 2 + 2, w // 2 - 2 : w // 2 + 2] == cid)


def test_left_and_right_within_an_image_and_up_down() -> None:
    # facing -z from (4, 6): one cube 0.8 m left of the line of sight, one 0.8 m right
    spec = box_room(
        8.0, 8.0, objects=(cube(0, 3.2, 3.0, 0.4), cube(1, 4.8, 3.0, 0.4, (0.1, 0.1, 0.9)))
    )
    pano, labels = render(spec, (4.0, 0.0, 6.0), heading=0.0)
    sem = pano.semantic
    assert sem is not None
    w = sem.shape[2]
    left_cols = np.nonzero(sem[0] == id_of(labels, "cabinet", 0))[1]
    right_cols = np.nonzero(sem[0] == id_of(labels, "cabinet", 1))[1]
    assert len(left_cols) and len(right_cols)
    assert left_cols.max() < w / 2 < right_cols.min()
    # the RGB image agrees: the red cube's pixels are in the left half too
    rgb = pano.rgb[0].astype(int)
    red = (rgb[..., 0] > 120) & (rgb[..., 1] < 60) & (rgb[..., 2] < 60)
    cols = np.nonzero(red)[1]
    assert len(cols) and cols.max() < rgb.shape[1] / 2
    # row 0 is the top: ceiling above, floor below
    mid = w // 2
    assert labels[int(sem[0, 0, mid])].category == "ceiling"
    assert labels[int(sem[0, -1, mid])].category == "floor"


def test_depth_is_z_depth_of_a_known_wall() -> None:
    # box [0, 6] x [0, 4], walls 0.1 thick: the wall ahead (-z) has its face at z = 0.05
    pano, _ = render(box_room(), (3.0, 0.0, 2.5), heading=0.0)
    d = pano.depth[0]
    h, w = d.shape
    expected = 2.5 - 0.05
    assert np.all(np.abs(d[h // 2 - 1 : h // 2 + 1, w // 2 - 1 : w // 2 + 1] - expected) < 0.01)
    # z-depth, not ray length: the same on a pixel 26 degrees off the axis
    assert abs(d[h // 2, w // 4] - expected) < 0.01
    # view 6 looks back (+z) at the wall face at z = 3.95
    d6 = pano.depth[6]
    assert abs(d6[h // 2, w // 2] - (3.95 - 2.5)) < 0.01


def test_depth_is_clipped_at_max_depth() -> None:
    pano, _ = render(box_room(4.0, 14.0), (2.0, 0.0, 13.5), heading=0.0)
    h, w = pano.depth.shape[1:]
    assert pano.depth[0, h // 2, w // 2] == pytest.approx(10.0)
    assert float(pano.depth.max()) <= 10.0 and float(pano.depth.min()) > 0.0


def test_same_seed_same_panorama_bytes() -> None:
    a, b = generate_house(5), generate_house(5)
    grid = NavGrid(a)
    p = grid.nearest_navigable(a.rooms[0].center, main_only=True)
    pa, _ = render(a, p, 1.1)
    pb, _ = render(b, p, 1.1)
    assert pa.rgb.tobytes() == pb.rgb.tobytes()
    assert pa.depth.tobytes() == pb.depth.tobytes()
    assert pa.semantic is not None and pb.semantic is not None
    assert pa.semantic.tobytes() == pb.semantic.tobytes()
    # and a renderer gives the same bytes on every call, with one thread or two
    with house_renderer(build_mesh(a), CameraConfig(48, 64, threads=1)) as one:
        p1 = one.render(p, 1.1)
    assert p1.rgb.tobytes() == pa.rgb.tobytes() and p1.depth.tobytes() == pa.depth.tobytes()


def test_rooms_look_different(house3) -> None:
    """Walls of neighbouring rooms differ in colour, so views into two rooms differ."""
    mesh = build_mesh(house3)
    colours = {}
    for i, lab in mesh.labels.items():
        if lab.category == "wall" and lab.instance is not None and lab.instance >= 0:
            colours[lab.instance] = tuple(mesh.colours[mesh.instance_ids == i][0].round(3))
    for d in house3.doors:
        assert colours[d.rooms[0]] != colours[d.rooms[1]]
