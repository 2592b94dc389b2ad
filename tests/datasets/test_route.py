"""Route descriptions read off path geometry, on a hand-built house.

Plan (x right, z down the page; heading 0 looks along -z, so walking +z the left is +x):

    z=0 +---------+----+----------+
        | bedroom | hall | living |
        |  bed    |     |   tv     |
    z=4 +---------+ plant door     |
        | kitchen |lamp |  sofa    |
    z=8 +---------+----+----------+
        x=0      x=4  x=6       x=11
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from himemvln.core.geometry import heading_towards
from himemvln.datasets.route import (
    RouteConfig,
    analyse_route,
    classify_turn,
    path_length,
    resample,
    segment_hits_rect,
    simplify,
)
from himemvln.envs.house.spec import DoorSpec, HouseSpec, Material, ObjectSpec, RoomSpec

M = Material((0.5, 0.5, 0.5))


def _obj(oid: int, cat: str, room: int, x: float, z: float, size: tuple, yaw: float = 0.0):
    return ObjectSpec(oid, cat, room, (x, 0.0, z), size, yaw, (0.5, 0.5, 0.5))


@pytest.fixture(scope="module")
def house() -> HouseSpec:
    rooms = (
        RoomSpec(0, "bedroom", (0, 0, 4, 4), M, M),
        RoomSpec(1, "hallway", (4, 0, 6, 8), M, M),
        RoomSpec(2, "kitchen", (0, 4, 4, 8), M, M),
        RoomSpec(3, "living room", (6, 0, 11, 8), M, M),
    )
    doors = (
        DoorSpec(0, (0, 1), (4, 1.0), "z", 1.0),
        DoorSpec(1, (1, 2), (4, 7.0), "z", 1.0),
        DoorSpec(2, (1, 3), (6, 4.0), "z", 1.0),
    )
    objects = (
        _obj(0, "bed", 0, 1.2, 2.0, (1.6, 0.6, 2.0)),
        _obj(1, "plant", 1, 5.7, 3.0, (0.4, 1.0, 0.4)),  # hallway, east side (+x)
        _obj(2, "lamp", 1, 4.3, 5.0, (0.3, 1.6, 0.3)),  # hallway, west side (-x)
        _obj(3, "fridge", 2, 0.5, 7.5, (0.8, 1.8, 0.7), -math.pi / 2),  # front faces +x
        _obj(4, "sofa", 3, 8.5, 7.0, (2.0, 0.8, 0.9)),
        _obj(5, "tv", 3, 8.5, 0.3, (1.2, 1.0, 0.3), math.pi),
        _obj(6, "stove", 2, 2.0, 7.6, (0.6, 0.9, 0.6), math.pi),
    )
    return HouseSpec("hand", 0, rooms, doors, objects)


# bedroom -> hallway (east through the door at z=1) -> south down the hall -> kitchen (west)
PATH = np.array([(2.0, 1.0), (5.0, 1.0), (5.0, 7.0), (1.5, 7.0)])


def test_geometry_helpers() -> None:
    pts = resample(PATH, 0.25)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert path_length(PATH) == pytest.approx(12.5)
    assert len(pts) == 51  # every 0.25 m of arc length, both ends kept
    assert np.all(steps <= 0.25 + 1e-9) and np.sum(steps > 0.2499) >= 48  # corners cut
    assert np.allclose(pts[0], PATH[0]) and np.allclose(pts[-1], PATH[-1])
    dense = resample(PATH, 0.05)
    assert list(simplify(dense, 0.05)) == [0, 60, 180, len(dense) - 1]
    assert segment_hits_rect((0, 0), (2, 2), (0.9, 0.9, 1.1, 1.1))
    assert not segment_hits_rect((0, 0), (2, 0), (0.9, 0.5, 1.1, 1.1))


@pytest.mark.parametrize(
    ("deg", "initial", "word"),
    [
        (10, False, "straight"),
        (-40, False, "slight_right"),
        (45, False, "slight_left"),
        (90, False, "left"),
        (-90, False, "right"),
        (170, False, "sharp_left"),
        (-170, True, "around"),
        (150, True, "around"),
    ],
)
def test_classify_turn(deg: float, initial: bool, word: str) -> None:
    assert classify_turn(math.radians(deg), RouteConfig(), initial=initial) == word


def test_rooms_turns_and_sides(house: HouseSpec) -> None:
    # Start facing east (heading -90deg looks along +x): no initial turn.
    a = analyse_route(house, PATH, heading_towards(1.0, 0.0), house.objects[3])
    d = a.description
    assert d.start_room == "bedroom" and d.rooms() == ("bedroom", "hallway", "kitchen")
    turns = [s.turn for s in d.segments if s.turn != "straight"]
    # East then south (+z) is a right turn; south then west (-x) is a right turn too.
    assert turns == ["right", "right"]
    assert d.segments[0].turn == "straight"
    doors = [p for p in a.decision_points if p.kind == "door"]
    assert [p.room_entered for p in doors] == ["hallway", "kitchen"]
    assert abs(doors[0].position[0] - 4.0) < 0.11 and abs(doors[1].position[0] - 4.0) < 0.11
    sides = {lm.category: lm.side for lm in d.landmarks()}
    # walking +z down the hall: the plant (x=5.7) is on the left, the lamp (x=4.3) on the right
    assert sides.get("plant") == "left" and sides.get("lamp") == "right"
    assert sides.get("stove") == "left"  # walking -x in the kitchen, +z is on the left
    # the living room's objects are behind a wall: never landmarks
    assert "sofa" not in sides and "tv" not in sides
    assert "fridge" not in sides  # the target is not a landmark on the way
    assert d.target.category == "fridge" and d.target.room == "kitchen"


def test_initial_turn_from_start_heading(house: HouseSpec) -> None:
    fridge = house.objects[3]
    west = analyse_route(house, PATH, heading_towards(-1.0, 0.0), fridge)
    assert west.description.segments[0].turn == "around"
    north = analyse_route(house, PATH, heading_towards(0.0, -1.0), fridge)
    assert north.description.segments[0].turn == "right"  # facing -z, east is to the right
    south = analyse_route(house, PATH, heading_towards(0.0, 1.0), fridge)
    assert south.description.segments[0].turn == "left"


def test_target_relation(house: HouseSpec) -> None:
    fridge = house.objects[3]
    front = np.array([(5.0, 7.0), (1.5, 7.5)])  # ends east of the fridge, on its front side
    assert analyse_route(house, front, 0.0, fridge).description.target.relation == "in_front_of"
    side = np.array([(5.0, 7.0), (1.3, 6.5)])
    assert analyse_route(house, side, 0.0, fridge).description.target.relation == "next_to"


def test_occluded_object_is_not_a_landmark(house: HouseSpec) -> None:
    # A wardrobe (2 m tall) between the hall path and the plant hides it.
    hidden = house.with_objects(
        house.objects + (_obj(7, "wardrobe", 1, 5.35, 3.0, (0.3, 2.0, 1.2)),)
    )
    a = analyse_route(hidden, PATH, heading_towards(1.0, 0.0), hidden.objects[3])
    cats = {lm.category for lm in a.description.landmarks()}
    assert "plant" not in cats and "wardrobe" in cats
