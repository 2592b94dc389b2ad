"""The weight-free depth waypoint predictor on analytic panoramas with known geometry."""

from __future__ import annotations

import math

import pytest

from himemvln.core import angle_difference
from himemvln.errors import ConfigError
from himemvln.perception.synthetic import Scene, box, box_top, render_panorama
from himemvln.perception.waypoints import DepthWaypointPredictor, WaypointPredictor
from himemvln.perception.waypoints.freespace import FreeSpaceConfig, free_range_profile

from ._scenes import corridor, move_clearance, room_with_door, wall_ahead

RADIUS = 0.1


def _predict(
    scene: Scene,
    position: tuple[float, float],
    heading: float = 0.0,
    came_from: float | None = None,
    **options: object,
):
    pano = render_panorama(scene, position, heading, depth_size=128, rgb_size=16)
    pred = DepthWaypointPredictor(agent_radius=RADIUS, **options)
    return pred, pano, pred.predict(pano, came_from=came_from)


def _assert_reachable(scene: Scene, position, heading, waypoints) -> None:
    for wp in waypoints:
        clearance = move_clearance(scene, position, heading, wp)
        assert clearance >= RADIUS, (
            f"candidate {math.degrees(wp.angle):.0f} deg {wp.distance} m passes "
            f"{clearance:.2f} m from an obstacle (radius {RADIUS})"
        )


def test_free_range_profile_is_counter_clockwise() -> None:
    # Agent 0.5 m right of the centre of a 4 m room: the left wall (CCW 90) is 2.5 m away.
    scene = wall_ahead(2.0)
    scene = Scene(
        scene.segments
        + tuple(box(-2.0, -2.0, -1.99, 2.0, 2.6, 20))
        + tuple(box(1.99, -2.0, 2.0, 2.0, 2.6, 21))
        + tuple(box(-2.0, 1.99, 2.0, 2.0, 2.6, 22)),
    )
    pano = render_panorama(scene, (0.5, 0.0), 0.0, depth_size=128, rgb_size=16)
    free = free_range_profile(pano.depth, pano.hfov_deg, pano.max_depth, FreeSpaceConfig())
    per_deg = free.size / 360
    assert free[0] == pytest.approx(2.0, abs=0.05)  # ahead
    assert free[int(90 * per_deg)] == pytest.approx(2.5, abs=0.05)  # left
    assert free[int(270 * per_deg)] == pytest.approx(1.49, abs=0.05)  # right
    assert free[int(45 * per_deg)] == pytest.approx(2.0 * math.sqrt(2), abs=0.08)


def test_corridor_candidates_follow_the_corridor() -> None:
    scene = corridor(width=1.5, length=12.0)
    pred, pano, wps = _predict(scene, (0.0, 0.0))
    assert isinstance(pred, WaypointPredictor)
    assert 1 <= len(wps) <= 5
    best = wps[0]
    assert angle_difference(best.angle, 0.0) < math.radians(6)
    assert best.distance == pytest.approx(3.0)
    assert all(0.25 <= w.distance <= 3.0 and 0.0 <= w.angle < 2 * math.pi for w in wps)
    assert [w.score for w in wps] == sorted((w.score for w in wps), reverse=True)
    _assert_reachable(scene, (0.0, 0.0), 0.0, wps)


def test_doorway_gets_a_candidate_through_it() -> None:
    scene = room_with_door()
    position = (0.5, 0.5)  # the doorway (x = -2, z in [0, 1]) is straight to the left
    _, _, wps = _predict(scene, position)
    through = [w for w in wps if angle_difference(w.angle, math.pi / 2) < math.radians(8)]
    assert through, [(round(math.degrees(w.angle)), w.distance) for w in wps]
    assert through[0].distance > 2.5  # beyond the door line, inside the living room
    assert wps[0] is through[0]  # the opening is the most attractive direction
    _assert_reachable(scene, position, 0.0, wps)


def test_forward_bonus_offers_keep_going_and_still_covers_the_sides() -> None:
    # A wall 2.2 m ahead, 6 m of room to the sides and behind: by open space alone (the
    # default) the first pick is off to a side; the optional bonus for what lies ahead (the
    # way the agent was going) ranks a "keep going" move first, and the coverage still
    # spreads the other picks round the room.
    scene = wall_ahead(2.2)
    _, _, plain = _predict(scene, (0.0, 0.0))
    _, _, ahead = _predict(scene, (0.0, 0.0), forward_bonus=0.75)
    first_plain, first = (angle_difference(w[0].angle, 0.0) for w in (plain, ahead))
    assert first_plain > math.radians(60)
    assert first < first_plain
    assert all(angle_difference(w.angle, 0.0) <= math.radians(46) for w in ahead[:2])
    assert any(angle_difference(w.angle, 0.0) > math.radians(150) for w in ahead)  # turn round
    assert len({round(math.degrees(w.angle)) // 45 for w in ahead}) >= 4  # spread out
    _assert_reachable(scene, (0.0, 0.0), 0.0, ahead)


def _open_room() -> Scene:
    """A 12 m x 12 m room, the agent at its centre: open every way."""
    segs: list = []
    for (a, b), instance in zip(
        [((-6, -6), (6, -6)), ((6, -6), (6, 6)), ((6, 6), (-6, 6)), ((-6, 6), (-6, -6))],
        range(10, 14),
        strict=True,
    ):
        segs += box(
            min(a[0], b[0]),
            min(a[1], b[1]),
            max(a[0], b[0]) + 0.01,
            max(a[1], b[1]) + 0.01,
            2.6,
            instance,
        )
    return Scene(tuple(segs))


def _near(wps, direction: float, deg: float = 60.0) -> int:
    return sum(angle_difference(w.angle, direction) < math.radians(deg) for w in wps)


@pytest.mark.parametrize("came_from", [math.pi, math.pi / 2])
def test_after_a_move_one_candidate_goes_back_the_rest_cover_the_ways_on(came_from) -> None:
    # Open all round. With the way back worth nothing (the default), one pick keeps turning
    # round possible and the other four cover the other 240 degrees. Spread evenly (always at
    # the start, or with back_weight=1), the 120 degrees round the way back take 2 of the picks.
    scene = _open_room()
    _, _, wps = _predict(scene, (0.0, 0.0), came_from=came_from)
    _, _, start = _predict(scene, (0.0, 0.0))
    _, _, even = _predict(scene, (0.0, 0.0), came_from=came_from, back_weight=1.0)
    assert len(wps) == len(start) == len(even) == 5
    assert _near(wps, came_from) == 1
    assert _near(start, came_from) >= 2 and _near(even, came_from) >= 2
    # Spread evenly, the way back changes nothing: the picks are those with no way back.
    assert [(w.angle, w.distance) for w in even] == [(w.angle, w.distance) for w in start]
    others = sorted(angle_difference(w.angle, came_from) for w in wps)[1:]
    assert min(others) >= math.radians(60)
    _assert_reachable(scene, (0.0, 0.0), 0.0, wps)


def test_facing_a_dead_end_a_candidate_goes_back_down_the_corridor() -> None:
    # The corridor's closed end 0.5 m ahead: ahead only short side-steps are allowed, so the
    # pick kept for the way back must be the way out, back down the corridor, not a sidestep
    # at the edge of the sector round it.
    scene = corridor(width=1.5, length=12.0)
    _, _, wps = _predict(scene, (0.0, -11.5), came_from=math.pi)  # the end wall at z = -12
    back = [w for w in wps if angle_difference(w.angle, math.pi) < math.radians(10)]
    assert back and back[0].distance == pytest.approx(3.0), [
        (round(math.degrees(w.angle)), w.distance) for w in wps
    ]
    assert [w.score for w in wps] == sorted((w.score for w in wps), reverse=True)
    _assert_reachable(scene, (0.0, -11.5), 0.0, wps)


@pytest.mark.parametrize("heading", [0.0, 1.0, 4.0])
def test_doorway_found_at_any_heading(heading: float) -> None:
    scene = room_with_door()
    _, _, wps = _predict(scene, (0.5, 0.5), heading)
    door = (math.pi / 2 - heading) % (2 * math.pi)  # world direction -x, relative to heading
    assert any(angle_difference(w.angle, door) < math.radians(8) for w in wps)
    _assert_reachable(scene, (0.5, 0.5), heading, wps)


def test_wall_ahead_blocks_candidates_beyond_it() -> None:
    scene = wall_ahead(1.5)
    _, _, wps = _predict(scene, (0.0, 0.0))
    assert wps
    for w in wps:
        along = w.distance * math.cos(w.angle)  # metres towards the wall
        assert along <= 1.5 - RADIUS, (math.degrees(w.angle), w.distance)
    _assert_reachable(scene, (0.0, 0.0), 0.0, wps)


def test_low_obstacle_counts() -> None:
    # A 0.3 m high box 2 m ahead across a corridor: no move may run through it.
    base = corridor(width=1.5)
    scene = Scene(base.segments + tuple(box(-0.75, -2.4, 0.75, -2.0, 0.3, 40)), base.labels)
    _, _, wps = _predict(scene, (0.0, 0.0))
    for w in wps:
        if angle_difference(w.angle, 0.0) < math.radians(30):
            assert w.distance * math.cos(w.angle) <= 2.0 - RADIUS
    _assert_reachable(scene, (0.0, 0.0), 0.0, wps)


def test_every_candidate_reachable_across_positions() -> None:
    scene = room_with_door()
    for position in [(0.0, 0.0), (1.2, 1.2), (-1.4, 0.5), (-0.5, -1.0), (-4.0, 2.0)]:
        for heading in (0.0, 2.5):
            _, _, wps = _predict(scene, position, heading)
            assert wps, position
            _assert_reachable(scene, position, heading, wps)


def test_unknown_option_is_refused() -> None:
    with pytest.raises(ConfigError, match="agent_radiuss"):
        DepthWaypointPredictor(agent_radiuss=0.2)


def test_hidden_near_edge_of_a_low_table_is_assumed_closer() -> None:
    # A coffee table (0.45 m) from 0.4 m to 1.5 m ahead: the lowest ray (45 deg down) first
    # meets its top at about 0.8 m, so the near edge is never seen.
    base = wall_ahead(5.0)
    scene = Scene(
        base.segments + tuple(box(-0.5, -1.5, 0.5, -0.4, 0.45, 40)),
        base.labels,
        tops=(box_top(-0.5, -1.5, 0.5, -0.4, 0.45, 40),),
    )
    pano = render_panorama(scene, (0.0, 0.0), 0.0, depth_size=128, rgb_size=16)
    seen_only = FreeSpaceConfig(occluded_fraction=1.0)
    free_seen = free_range_profile(pano.depth, 90.0, 10.0, seen_only)
    free = free_range_profile(pano.depth, 90.0, 10.0, FreeSpaceConfig())
    assert free_seen[0] == pytest.approx(0.8, abs=0.06)  # what the pixels show
    assert free[0] == pytest.approx(0.7 * free_seen[0], abs=0.02)  # the hidden edge assumed
    # A wall 0.3 m ahead is vertical, not a hidden table top: it stays where it is seen.
    wall = render_panorama(wall_ahead(0.3), (0.0, 0.0), 0.0, depth_size=128, rgb_size=16)
    assert free_range_profile(wall.depth, 90.0, 10.0, FreeSpaceConfig())[0] == pytest.approx(
        0.3, abs=0.02
    )
