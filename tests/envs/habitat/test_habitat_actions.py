"""The MoveTo loop against the simulator double (exactly the habitat-sim calls it uses)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from habitat_double import X1, Z0, FakeShortestPath, FakeSim

from himemvln.core import MoveTo, quaternion_from_heading
from himemvln.envs.habitat.actions import (
    agent_heading,
    execute_move_to,
    geodesic_distance,
    set_agent_pose,
)
from himemvln.envs.habitat.sensors import RigConfig


def _sim(start=(0.0, 0.0, 0.0), heading=0.0, sliding=True) -> FakeSim:
    sim = FakeSim(RigConfig(rgb_size=4, depth_size=4), sliding=sliding)
    set_agent_pose(sim.agent, start, quaternion_from_heading(heading))
    return sim


def test_forward_steps_are_floor_of_distance_over_a_quarter_metre():
    sim = _sim()
    res = execute_move_to(sim, MoveTo(0.0, 0.74), (3.0, 0.0, 0.0), path_factory=FakeShortestPath)
    assert len(res.positions) == 2  # floor(0.74 / 0.25)
    assert sim.agent.calls.count("act") == 2
    np.testing.assert_allclose(res.positions[-1], (0.0, 0.0, -0.5), atol=1e-9)
    res = execute_move_to(sim, MoveTo(0.0, 0.75), (3.0, 0.0, 0.0), path_factory=FakeShortestPath)
    assert len(res.positions) == 3


def test_turn_is_counter_clockwise_and_sets_discrete_continuous_quaternion():
    sim = _sim(heading=0.3)
    angle = math.pi / 2
    res = execute_move_to(sim, MoveTo(angle, 0.25), (3.0, 0.0, 0.0), path_factory=FakeShortestPath)
    # heading + 90deg looks along -x: a left turn
    np.testing.assert_allclose(
        res.positions[0], (-0.25 * math.cos(0.3), 0.0, 0.25 * math.sin(0.3)), atol=1e-9
    )
    # Discrete-Continuous-VLN: theta = atan2(q.y, q.w) + angle / 2; q' = (cos theta, 0, sin theta, 0)
    q0 = quaternion_from_heading(0.3)
    theta = math.atan2(q0[1], q0[3]) + angle / 2
    r = sim.agent.rotation
    assert (r.x, r.y, r.z, r.w) == pytest.approx((0.0, math.sin(theta), 0.0, math.cos(theta)))
    assert agent_heading(sim.agent) == pytest.approx(0.3 + angle)


def test_every_sub_step_records_position_and_geodesic_distance_to_the_goal():
    sim = _sim(start=(0.0, 0.0, 0.0), heading=-math.pi / 2)  # facing +x
    goal = (3.0, 0.0, 0.0)
    res = execute_move_to(sim, MoveTo(0.0, 1.0), goal, path_factory=FakeShortestPath)
    xs = [p[0] for p in res.positions]
    np.testing.assert_allclose(xs, [0.25, 0.5, 0.75, 1.0], atol=1e-9)
    np.testing.assert_allclose(res.geodesic_distances, [2.75, 2.5, 2.25, 2.0], atol=1e-9)
    assert res.collided == (False,) * 4


def test_collisions_come_from_the_simulator_and_sliding_moves_along_the_wall():
    # start 0.3 m from the +x wall, facing 45deg into it: sliding carries the agent along -z
    start = (X1 - 0.1 - 0.3, 0.0, 0.0)
    heading = -math.pi / 2 + math.pi / 4  # between -z (0) and +x (-pi/2)
    sim = _sim(start=start, heading=heading)
    res = execute_move_to(sim, MoveTo(0.0, 1.0), (0.0, 0.0, 0.0), path_factory=FakeShortestPath)
    assert res.collided[:1] == (False,) and any(res.collided)
    assert all(p[0] <= X1 - 0.1 + 1e-9 for p in res.positions)
    assert res.positions[-1][2] < res.positions[0][2] - 0.3  # kept sliding towards -z


def test_without_sliding_a_blocked_step_stays_put():
    start = (0.0, 0.0, Z0 + 0.1 + 0.05)
    sim = _sim(start=start, heading=0.0, sliding=False)  # facing -z, the wall 5 cm ahead
    res = execute_move_to(sim, MoveTo(0.0, 0.5), (0.0, 0.0, 1.0), path_factory=FakeShortestPath)
    assert res.collided == (True, True)
    np.testing.assert_allclose(res.positions, [start, start])


def test_geodesic_distance_is_inf_when_the_pathfinder_finds_no_path():
    sim = _sim()
    assert geodesic_distance(sim.pathfinder, FakeShortestPath, (0, 0, 0), (50, 0, 0)) == math.inf
    assert geodesic_distance(sim.pathfinder, FakeShortestPath, (0, 0, 0), (3, 0, 0)) == 3.0
