"""The ROS 2 bridge's message handling and state machine, without ROS."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from himemvln.core import MoveTo, Panorama, Pose, Stop
from himemvln.errors import MissingExtraError
from himemvln.serve import ros2
from himemvln.serve.assembler import PanoramaAssembler
from himemvln.serve.ros2 import (
    BridgeConfig,
    BridgeLogic,
    FramePairer,
    GoalPose,
    OdomPose,
    Twist,
)


def test_colour_encodings_and_row_padding() -> None:
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    padded = np.zeros((2, 12), np.uint8)
    padded[:, :9] = rgb.reshape(2, 9)  # step 12 > 9 bytes of pixels per row
    out = ros2.image_to_rgb("rgb8", 2, 3, 12, padded.tobytes())
    np.testing.assert_array_equal(out, rgb)
    bgr = ros2.image_to_rgb("bgr8", 2, 3, 9, rgb[..., ::-1].tobytes())
    np.testing.assert_array_equal(bgr, rgb)
    with pytest.raises(ValueError, match="colour encoding"):
        ros2.image_to_rgb("yuv422", 2, 3, 6, bytes(12))
    with pytest.raises(ValueError, match="step"):
        ros2.image_to_rgb("rgb8", 2, 3, 9, bytes(10))


def test_depth_encodings() -> None:
    mm = np.array([[0, 1500], [65535, 250]], np.uint16)
    np.testing.assert_allclose(
        ros2.depth_to_metres("16UC1", 2, 2, 4, mm.tobytes()), [[0, 1.5], [65.535, 0.25]], rtol=1e-6
    )
    big = ros2.depth_to_metres("16UC1", 2, 2, 4, mm.astype(">u2").tobytes(), is_bigendian=True)
    np.testing.assert_allclose(big, mm / 1000.0, rtol=1e-6)
    metres = np.array([[np.nan, 2.0], [np.inf, -1.0]], np.float32)
    out = ros2.depth_to_metres("32FC1", 2, 2, 8, metres.tobytes())
    assert out.tolist() == [[0.0, 2.0], [0.0, 0.0]]  # REP-117 no-readings become 0


def test_poses_and_goals() -> None:
    q = ros2.quaternion_from_yaw(2.0)
    assert ros2.yaw_from_quaternion(*q) == pytest.approx(2.0)
    # ROS forward (+x at yaw 0) is the agent's -z; ROS left (+y) is the agent's -x.
    assert ros2.to_habitat_pose(OdomPose(1.0, 0.0, 0.0)).position == (-0.0, 0.0, -1.0)
    assert ros2.to_habitat_pose(OdomPose(0.0, 2.0, 0.5)) == Pose((-2.0, 0.0, -0.0), 0.5)
    goal = ros2.goal_from_decision(math.pi / 2, OdomPose(1.0, 1.0, 0.3), math.pi / 2, 2.0)
    assert (goal.x, goal.y) == (pytest.approx(-1.0), pytest.approx(1.0))  # heading pi: -x
    assert abs(ros2.wrap_angle(goal.yaw - math.pi)) < 1e-9
    fields = ros2.goal_pose_message_fields(goal, "map")
    assert fields["frame_id"] == "map" and fields["position"][:2] == (goal.x, goal.y)


def test_velocity_plan_turns_the_short_way() -> None:
    left = ros2.velocity_plan(math.pi / 2, 0.9, max_linear=0.3, max_angular=0.5)
    assert left[0].angular > 0 and left[0].duration_s == pytest.approx(math.pi)
    assert left[1].linear == 0.3 and left[1].duration_s == pytest.approx(3.0)
    assert left[-1] == ros2.VelocitySegment(0.0, 0.0, 0.0)
    right = ros2.velocity_plan(3 * math.pi / 2, 0.0)  # 270 deg CCW is 90 deg clockwise
    assert right[0].angular < 0 and len(right) == 2


def test_executed_from_odometry() -> None:
    turned, travelled = ros2.executed_from_odometry(
        0.5, OdomPose(0.0, 0.0, 0.5), OdomPose(0.0, -1.0, 0.0)
    )
    assert travelled == pytest.approx(1.0)
    assert turned == pytest.approx((-math.pi / 2 - 0.5) % (2 * math.pi))
    turned, travelled = ros2.executed_from_odometry(0.0, OdomPose(0, 0, 0), OdomPose(0, 0.01, 1.0))
    assert travelled < 0.05 and turned == pytest.approx(1.0)  # no move: the way it faces


def test_frame_pairer() -> None:
    pairer = FramePairer(tolerance_s=0.02)
    rgb, depth = np.zeros((2, 2, 3), np.uint8), np.zeros((2, 2), np.float32)
    assert pairer.add_rgb(1.00, rgb) is None
    assert pairer.add_depth(1.10, depth) is None  # too far apart
    pair = pairer.add_rgb(1.11, rgb)
    assert pair is not None and pair[0] == pytest.approx(1.11)


class _Robot:
    """A robot that turns as commanded and reaches Nav2 goals when told."""

    def __init__(self) -> None:
        self.pose = OdomPose(2.0, 1.0, 0.25)

    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        return np.full((48, 64, 3), 90, np.uint8), np.full((48, 64), 2000, np.uint16)

    def apply(self, command: Twist, dt: float) -> None:
        p = self.pose
        self.pose = OdomPose(p.x, p.y, p.yaw + command.angular * dt)


def test_bridge_runs_sweep_decide_move_report() -> None:
    decisions = [MoveTo(math.pi / 2, 1.5), Stop()]
    seen: list[tuple[Panorama, Pose, int]] = []
    reports: list[tuple[float, float, int]] = []

    def decide(panorama: Panorama, pose: Pose, step: int) -> MoveTo | Stop:
        seen.append((panorama, pose, step))
        return decisions[step]

    logic = BridgeLogic(
        decide,
        lambda turned, travelled, step: reports.append((turned, travelled, step)),
        PanoramaAssembler(rgb_size=32, depth_size=32),
        BridgeConfig(mode="nav2", settle_s=0.0, max_angular=2.0, turn_gain=4.0),
    )
    robot = _Robot()
    logic.start(robot.pose)
    now, dt, commands = 0.0, 0.05, []
    goal: OdomPose | None = None
    for _ in range(2000):
        now += dt
        logic.on_frame(now, *robot.frame())
        for command in logic.tick(now, robot.pose):
            commands.append(command)
            if isinstance(command, Twist):
                robot.apply(command, dt)
            elif isinstance(command, GoalPose):
                goal = command.goal
                robot.pose = goal  # Nav2 drives there
        if logic.state == "decide":
            time.sleep(0.001)  # the decision runs on the bridge's worker thread
        if logic.state == "done":
            break
    logic.close()
    assert logic.state == "done" and isinstance(commands[-1], ros2.Finished)
    assert [s[2] for s in seen] == [0, 1]
    assert seen[0][0].rgb.shape == (12, 32, 32, 3)
    assert seen[0][1].heading == pytest.approx(0.25)  # view 0 = the yaw when the sweep began
    assert goal is not None
    assert (goal.x, goal.y) == (
        pytest.approx(2.0 + 1.5 * math.cos(0.25 + math.pi / 2)),
        pytest.approx(1.0 + 1.5 * math.sin(0.25 + math.pi / 2)),
    )
    assert len(reports) == 1
    turned, travelled, step = reports[0]
    assert step == 0 and travelled == pytest.approx(1.5) and turned == pytest.approx(math.pi / 2)


def test_the_node_needs_ros() -> None:
    pytest.importorskip("uvicorn")  # keeps the skip reasons honest: this test needs no ROS
    try:
        import rclpy  # noqa: F401
    except ImportError:
        with pytest.raises(MissingExtraError, match="ROS 2"):
            ros2.make_node("http://127.0.0.1:9", "go")
    else:  # pragma: no cover - a machine with ROS 2
        pytest.skip("rclpy is installed here; the guard is not exercised")
