"""House generation and the JSON spec: determinism, round trips, reachability, doorways."""

from __future__ import annotations

import json
import math

import pytest

from himemvln.envs.house.catalogue import CATALOGUE, ROOM_PROGRAMMES
from himemvln.envs.house.generate import MAX_ROOMS, MIN_ROOMS, generate_house
from himemvln.envs.house.mesh import SHAPES
from himemvln.envs.house.navgrid import NON_BLOCKING, NavGrid
from himemvln.envs.house.spec import ROOM_KINDS, HouseSpec, load_spec
from himemvln.envs.house.walls import wall_segments
from himemvln.errors import EnvError

SEEDS = range(12)


@pytest.fixture(scope="module")
def houses() -> list[HouseSpec]:
    return [generate_house(s) for s in SEEDS]


def test_same_seed_same_house() -> None:
    a, b = generate_house(11), generate_house(11)
    assert a == b
    assert a.dumps() == b.dumps()
    assert generate_house(12).dumps() != a.dumps()


def test_json_round_trip_is_exact(houses: list[HouseSpec], tmp_path) -> None:
    for spec in houses[:4]:
        again = HouseSpec.from_json(json.loads(spec.dumps()))
        assert again == spec
        path = spec.save(tmp_path / f"{spec.house_id}.json")
        loaded = load_spec(path)
        assert loaded == spec and loaded.dumps() == spec.dumps()


def test_plan_shape(houses: list[HouseSpec]) -> None:
    sizes = set()
    for spec in houses:
        assert MIN_ROOMS <= len(spec.rooms) <= MAX_ROOMS
        sizes.add(len(spec.rooms))
        assert {r.kind for r in spec.rooms} <= set(ROOM_KINDS)
        assert "living room" in {r.kind for r in spec.rooms}
        # rooms tile the footprint without overlapping
        x0, z0, x1, z1 = spec.bounds()
        assert math.isclose(sum(r.area for r in spec.rooms), (x1 - x0) * (z1 - z0), rel_tol=1e-6)
        for r in spec.rooms:
            for o in spec.objects_in(r.room_id):
                fx0, fz0, fx1, fz1 = o.footprint()
                assert r.contains(fx0, fz0, -1e-6) and r.contains(fx1, fz1, -1e-6), o
        # rooms look different from their neighbours
        for d in spec.doors:
            a, b = (spec.room(i) for i in d.rooms)
            assert a.wall.colour != b.wall.colour
    assert len(sizes) >= 3  # room counts vary


def test_catalogue_has_enough_classes_with_variants() -> None:
    assert len(CATALOGUE) >= 25
    for cls in CATALOGUE.values():
        assert cls.shape in SHAPES
        assert len(cls.sizes) * len(cls.colours) >= 2, cls.name
    for programme in ROOM_PROGRAMMES.values():
        assert all(item.category in CATALOGUE for item in programme)


def test_furniture_variety(houses: list[HouseSpec]) -> None:
    seen = {o.category for spec in houses for o in spec.objects}
    assert len(seen) >= 25
    for spec in houses:
        assert all(o.category in CATALOGUE for o in spec.objects)
        assert len(spec.objects) >= 2 * len(spec.rooms)


def test_every_room_reachable(houses: list[HouseSpec]) -> None:
    for spec in houses:
        grid = NavGrid(spec)
        assert grid.unreachable_rooms() == [], spec.house_id
        # the door graph connects every room too
        seen, todo = {spec.rooms[0].room_id}, [spec.rooms[0].room_id]
        while todo:
            for n in spec.neighbours(todo.pop()):
                if n not in seen:
                    seen.add(n)
                    todo.append(n)
        assert seen == {r.room_id for r in spec.rooms}


def test_furniture_never_blocks_a_doorway(houses: list[HouseSpec]) -> None:
    for spec in houses:
        grid = NavGrid(spec)
        for d in spec.doors:
            # the opening and both sides of it are on the one walkable component
            for p in (d.center, *d.probe_points(0.45)):
                assert grid.in_main_component(p), (spec.house_id, d, p)
            # and one can walk straight through
            a, b = d.probe_points(0.45)
            assert grid.segment_free(a, b), (spec.house_id, d)
        for o in spec.objects:
            if o.category in NON_BLOCKING:
                continue
            for d in spec.doors:
                s, e = d.span
                x0, z0, x1, z1 = o.footprint()
                lo, hi = (x0, x1) if d.axis == "x" else (z0, z1)
                near = (z0, z1) if d.axis == "x" else (x0, x1)
                c = d.wall_coordinate
                in_front = near[0] < c + 0.5 and near[1] > c - 0.5
                assert not (in_front and lo < e and hi > s), (spec.house_id, o, d)


def test_doors_sit_on_shared_walls(houses: list[HouseSpec]) -> None:
    for spec in houses:
        segs = wall_segments(spec)
        for d in spec.doors:
            owners = [s for s in segs if d in s.doors]
            assert len(owners) == 1, d
            seg = owners[0]
            assert {seg.below, seg.above} == set(d.rooms)
            assert seg.start <= d.span[0] and d.span[1] <= seg.end


def test_footprint_override_and_validation() -> None:
    spec = generate_house(7, num_rooms=9, footprint=(20.0, 20.0))
    x0, z0, x1, z1 = spec.bounds()
    assert (x1 - x0, z1 - z0) == (20.0, 20.0)
    assert len(spec.rooms) == 9
    with pytest.raises(ValueError, match="num_rooms"):
        generate_house(0, num_rooms=12)


def test_bad_spec_names_the_file_and_field(tmp_path) -> None:
    good = generate_house(1).to_json()
    bad = json.loads(json.dumps(good))
    bad["rooms"][1]["bounds"] = [3, 3, 1, 1]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(EnvError, match=r"bad\.json.*rooms\[1\]\.bounds"):
        load_spec(path)
    bad = json.loads(json.dumps(good))
    bad["doors"][0]["rooms"] = [0, 99]
    with pytest.raises(EnvError, match=r"doors\[0\]\.rooms\[1\].*no room with id 99"):
        HouseSpec.from_json(bad, source="x.json")
    bad = json.loads(json.dumps(good))
    del bad["objects"][2]["category"]
    with pytest.raises(EnvError, match=r"objects\[2\]\.category.*missing"):
        HouseSpec.from_json(bad)
    path.write_text("{not json")
    with pytest.raises(EnvError, match=r"bad\.json:1.*not valid JSON"):
        load_spec(path)
    with pytest.raises(EnvError, match="not found"):
        load_spec(tmp_path / "missing.json")
