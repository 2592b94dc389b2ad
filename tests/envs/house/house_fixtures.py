"""Helpers of the house world tests: hand-made rooms with known geometry, episodes."""

from __future__ import annotations

import math
import random

from himemvln.core import Episode, Goal, Instruction, quaternion_from_heading
from himemvln.envs.house.env import HouseEnvConfig
from himemvln.envs.house.navgrid import NavGrid
from himemvln.envs.house.spec import DoorSpec, HouseSpec, Material, ObjectSpec, RoomSpec

SMALL = HouseEnvConfig(rgb_size=48, depth_size=64)


def box_room(
    width: float = 6.0, depth: float = 4.0, objects: tuple[ObjectSpec, ...] = ()
) -> HouseSpec:
    """One empty room [0, width] x [0, depth] (wall centre lines), walls 0.1 m thick."""
    room = RoomSpec(
        0,
        "living room",
        (0.0, 0.0, width, depth),
        Material((0.6, 0.4, 0.3), "wood", 0.15),
        Material((0.8, 0.8, 0.8)),
    )
    return HouseSpec("box", 0, (room,), (), objects)


def two_rooms() -> HouseSpec:
    """Two 4 x 4 rooms side by side along x, joined by a 1 m doorway at z = 1."""
    mat = Material((0.7, 0.7, 0.7))
    rooms = (
        RoomSpec(0, "kitchen", (0.0, 0.0, 4.0, 4.0), mat, mat),
        RoomSpec(1, "bedroom", (4.0, 0.0, 8.0, 4.0), mat, Material((0.5, 0.6, 0.8))),
    )
    door = DoorSpec(0, (0, 1), (4.0, 1.0), "z", 1.0, 2.1)
    return HouseSpec("two", 0, rooms, (door,))


def cube(
    object_id: int,
    x: float,
    z: float,
    size: float = 0.5,
    colour: tuple[float, float, float] = (0.9, 0.1, 0.1),
) -> ObjectSpec:
    return ObjectSpec(object_id, "cabinet", 0, (x, 0.0, z), (size, 2.0, size), 0.0, colour)


def make_episode(
    spec: HouseSpec,
    start: tuple[float, float],
    goal: tuple[float, float],
    heading: float = 0.0,
    episode_id: str = "1",
) -> Episode:
    return Episode(
        episode_id,
        1,
        spec.scene_id,
        (start[0], 0.0, start[1]),
        quaternion_from_heading(heading),
        (Goal((goal[0], 0.0, goal[1]), 3.0),),
        Instruction("walk to the bedroom and stop"),
        math.dist(start, goal),
    )


def episode_between_rooms(spec: HouseSpec, grid: NavGrid, seed: int = 0) -> Episode:
    """Start in the first room, goal in the last (both navigable, main component)."""
    rng = random.Random(seed)
    a = grid.sample_point(rng, spec.rooms[0].room_id)
    b = grid.sample_point(rng, spec.rooms[-1].room_id)
    assert a is not None and b is not None
    return make_episode(spec, a, b, heading=1.0)
