"""The ROS 2 bridge: RealSense + odometry in, a Nav2 goal or velocity commands out.

Topics (``docs/robot.md`` has the full table)::

    subscribes  /camera/camera/color/image_raw                  sensor_msgs/Image (rgb8/bgr8)
                /camera/camera/aligned_depth_to_color/image_raw sensor_msgs/Image (16UC1, mm)
                /odom                                           nav_msgs/Odometry
    publishes   /goal_pose                                      geometry_msgs/PoseStamped (Nav2)
             or /cmd_vel                                        geometry_msgs/Twist

One decision step: the robot turns in place through the 12 view yaws, taking a colour and
depth frame pair at each (:class:`~himemvln.serve.assembler.PanoramaAssembler`), sends the
panorama to the navigator server, and executes the answer — a goal pose ``distance`` metres
towards ``heading + angle`` (``heading`` = the yaw of view 0), or a turn-then-drive velocity
sequence — then reports what odometry says it did (``executed``) and starts the next sweep.

Everything but the node itself is plain Python (message fields in, numbers out), tested
without ROS: :class:`BridgeLogic` is the whole state machine, driven by ``tick``. ``rclpy`` is
imported only by :func:`make_node` / :func:`main`; without it they raise MissingExtraError.

Frames: ROS odometry follows REP-103 (x forward, y left, z up, yaw CCW from +x). The agent's
frame (ARCHITECTURE.md) has y up and looks along -z at heading 0; :func:`to_habitat_pose`
maps (x, y, yaw) to position (-y, 0, -x) and heading yaw, so both turn the same way.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from himemvln.core import MoveTo, Panorama, Pose, Stop, wrap_angle
from himemvln.errors import MissingExtraError
from himemvln.serve.assembler import PanoramaAssembler

log = logging.getLogger(__name__)

COLOR_TOPIC = "/camera/camera/color/image_raw"
DEPTH_TOPIC = "/camera/camera/aligned_depth_to_color/image_raw"
ODOM_TOPIC = "/odom"
GOAL_TOPIC = "/goal_pose"
CMD_VEL_TOPIC = "/cmd_vel"
ROS_INSTALL = (
    "a ROS 2 distribution (Humble or later) with rclpy: source /opt/ros/<distro>/setup.bash"
)
VIEW_STEP = math.radians(30.0)


# -- messages -> arrays ---------------------------------------------------------------------------
def _rows(
    data: bytes, height: int, width: int, step: int, itemsize: int, channels: int
) -> np.ndarray:
    """The image bytes as [height, width * channels * itemsize] bytes, row padding removed."""
    buf = np.frombuffer(bytes(data), np.uint8)
    row = width * channels * itemsize
    if step < row or buf.size < step * height:
        raise ValueError(
            f"image of {width}x{height} ({channels} x {itemsize} bytes per pixel) needs rows of "
            f"{row} bytes, got step {step} and {buf.size} bytes"
        )
    return buf[: step * height].reshape(height, step)[:, :row]


def image_to_rgb(
    encoding: str, height: int, width: int, step: int, data: bytes, is_bigendian: bool = False
) -> np.ndarray:
    """A ``sensor_msgs/Image`` colour frame as uint8 [H, W, 3] RGB."""
    enc = encoding.lower()
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}.get(enc)
    if channels is None:
        raise ValueError(f"colour encoding {encoding!r}: expected rgb8, bgr8, rgba8, bgra8, mono8")
    pixels = _rows(data, height, width, step, 1, channels).reshape(height, width, channels)
    if enc == "mono8":
        return np.repeat(pixels, 3, axis=2)
    rgb = pixels[..., :3]
    if enc.startswith("bgr"):
        rgb = rgb[..., ::-1]
    return np.ascontiguousarray(rgb)


def depth_to_metres(
    encoding: str, height: int, width: int, step: int, data: bytes, is_bigendian: bool = False
) -> np.ndarray:
    """A depth frame (``16UC1`` millimetres or ``32FC1`` metres) as float32 metres; NaN, inf
    and negative readings (REP-117: no reading) become 0."""
    enc = encoding.upper()
    dtype: np.dtype[Any]
    if enc in ("16UC1", "MONO16"):
        dtype, scale = np.dtype(">u2" if is_bigendian else "<u2"), 0.001
    elif enc == "32FC1":
        dtype, scale = np.dtype(">f4" if is_bigendian else "<f4"), 1.0
    else:
        raise ValueError(f"depth encoding {encoding!r}: expected 16UC1 (mm) or 32FC1 (m)")
    raw = _rows(data, height, width, step, dtype.itemsize, 1)
    depth = np.ascontiguousarray(raw).view(dtype).reshape(height, width).astype(np.float32)
    depth *= np.float32(scale)
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


def msg_to_rgb(msg: Any) -> np.ndarray:
    return image_to_rgb(
        msg.encoding, msg.height, msg.width, msg.step, msg.data, bool(msg.is_bigendian)
    )


def msg_to_depth(msg: Any) -> np.ndarray:
    return depth_to_metres(
        msg.encoding, msg.height, msg.width, msg.step, msg.data, bool(msg.is_bigendian)
    )


def stamp_seconds(msg: Any) -> float:
    stamp = msg.header.stamp
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


# -- poses ----------------------------------------------------------------------------------------
def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (radians CCW about +z) of a ROS quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


@dataclass(frozen=True)
class OdomPose:
    """A planar pose in the ROS odometry frame (REP-103): metres, yaw radians CCW from +x."""

    x: float
    y: float
    yaw: float

    def distance_to(self, other: OdomPose) -> float:
        return math.hypot(other.x - self.x, other.y - self.y)


def odometry_pose(msg: Any) -> OdomPose:
    """``nav_msgs/Odometry`` -> :class:`OdomPose`."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return OdomPose(float(p.x), float(p.y), yaw_from_quaternion(q.x, q.y, q.z, q.w))


def to_habitat_pose(pose: OdomPose) -> Pose:
    """The agent's frame: ROS +x (forward at yaw 0) is -z, ROS +y (left) is -x, y is up."""
    return Pose((-pose.y, 0.0, -pose.x), pose.yaw)


def goal_from_decision(heading: float, origin: OdomPose, angle: float, distance: float) -> OdomPose:
    """Where a ``move_to`` leads: ``distance`` metres from ``origin`` towards ``heading +
    angle`` (``heading`` is the panorama's view-0 yaw), facing that way."""
    yaw = wrap_angle(heading + angle)
    return OdomPose(origin.x + distance * math.cos(yaw), origin.y + distance * math.sin(yaw), yaw)


def goal_pose_message_fields(goal: OdomPose, frame_id: str = "odom") -> dict[str, Any]:
    """The fields of the ``geometry_msgs/PoseStamped`` to publish on ``/goal_pose``."""
    qx, qy, qz, qw = quaternion_from_yaw(goal.yaw)
    return {
        "frame_id": frame_id,
        "position": (goal.x, goal.y, 0.0),
        "orientation": (qx, qy, qz, qw),
    }


@dataclass(frozen=True)
class VelocitySegment:
    """Publish ``Twist(linear.x, angular.z)`` for ``duration_s`` seconds."""

    linear: float
    angular: float
    duration_s: float


def velocity_plan(
    turn: float, distance: float, *, max_linear: float = 0.3, max_angular: float = 0.6
) -> list[VelocitySegment]:
    """Turn in place by ``turn`` radians (the short way), then drive ``distance`` metres,
    then a zero command. Open loop: the bridge closes the loop by reporting odometry."""
    if max_linear <= 0 or max_angular <= 0:
        raise ValueError("max_linear and max_angular must be positive")
    plan = []
    turn = wrap_angle(turn)
    if abs(turn) > 1e-3:
        plan.append(VelocitySegment(0.0, math.copysign(max_angular, turn), abs(turn) / max_angular))
    if distance > 1e-3:
        plan.append(VelocitySegment(max_linear, 0.0, distance / max_linear))
    plan.append(VelocitySegment(0.0, 0.0, 0.0))
    return plan


def executed_from_odometry(heading: float, start: OdomPose, end: OdomPose) -> tuple[float, float]:
    """(turned, travelled) as the server wants them: the direction actually moved (or faced,
    for a move of under 5 cm) relative to the panorama heading, in [0, 2pi), and the metres."""
    travelled = start.distance_to(end)
    direction = math.atan2(end.y - start.y, end.x - start.x) if travelled >= 0.05 else end.yaw
    return wrap_angle(direction - heading) % (2 * math.pi), travelled


# -- the state machine ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Twist:
    linear: float
    angular: float


@dataclass(frozen=True)
class GoalPose:
    goal: OdomPose


@dataclass(frozen=True)
class Finished:
    reason: str


Command = Twist | GoalPose | Finished


@dataclass(frozen=True)
class BridgeConfig:
    mode: str = "nav2"  # nav2: publish a goal pose; cmd_vel: publish a velocity sequence
    yaw_tolerance: float = math.radians(2.0)
    settle_s: float = 0.3  # still for this long before a frame is taken (no motion blur)
    turn_gain: float = 1.5
    max_angular: float = 0.6
    max_linear: float = 0.3
    goal_tolerance_m: float = 0.25
    move_timeout_s: float = 30.0
    max_steps: int = 15


class BridgeLogic:
    """Sweep, decide, move, report — driven by :meth:`tick` (see the module doc).

    ``decide(panorama, pose, step) -> MoveTo | Stop`` sends the panorama to the server (it
    runs on a worker thread, so the ROS executor is never blocked); ``report(turned,
    travelled, step)`` reports a move.
    """

    def __init__(
        self,
        decide: Callable[[Panorama, Pose, int], MoveTo | Stop],
        report: Callable[[float, float, int], None],
        assembler: PanoramaAssembler | None = None,
        config: BridgeConfig | None = None,
    ) -> None:
        if config is not None and config.mode not in ("nav2", "cmd_vel"):
            raise ValueError(f"mode {config.mode!r}: use 'nav2' or 'cmd_vel'")
        self.decide, self.report = decide, report
        self.assembler = assembler or PanoramaAssembler()
        self.config = config or BridgeConfig()
        self.state = "idle"
        self.step = 0
        self.heading = 0.0
        self._view = 0
        self._still_since: float | None = None
        self._frame: tuple[float, np.ndarray, np.ndarray] | None = None
        self._future: cf.Future[MoveTo | Stop] | None = None
        self._pool = cf.ThreadPoolExecutor(max_workers=1)
        self._origin: OdomPose | None = None
        self._goal: OdomPose | None = None
        self._plan: list[VelocitySegment] = []
        self._segment_end = 0.0
        self._move_started = 0.0

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

    def start(self, odom: OdomPose) -> None:
        """Begin the first sweep from the current pose."""
        self._begin_sweep(odom)

    def on_frame(self, stamp: float, rgb: np.ndarray, depth: np.ndarray) -> None:
        """A colour frame and the depth frame taken with it (see :class:`FramePairer`)."""
        self._frame = (stamp, rgb, depth)

    def _begin_sweep(self, odom: OdomPose) -> None:
        self.heading = odom.yaw
        self.assembler.reset(odom.yaw)
        self._view = 0
        self._still_since = None
        self.state = "sweep"

    def tick(self, now: float, odom: OdomPose) -> list[Command]:
        """Advance; the commands to publish now."""
        handler = {"sweep": self._sweep, "decide": self._decide, "move": self._move}.get(self.state)
        return handler(now, odom) if handler is not None else []

    def _sweep(self, now: float, odom: OdomPose) -> list[Command]:
        target = self.heading + self._view * VIEW_STEP
        error = wrap_angle(target - odom.yaw)
        if abs(error) > self.config.yaw_tolerance:
            self._still_since = None
            rate = max(
                -self.config.max_angular,
                min(self.config.max_angular, self.config.turn_gain * error),
            )
            return [Twist(0.0, rate)]
        if self._still_since is None:
            self._still_since = now
        frame = self._frame
        if (
            now - self._still_since < self.config.settle_s
            or frame is None
            or frame[0] < (self._still_since + self.config.settle_s)
        ):
            return [Twist(0.0, 0.0)]
        self.assembler.add(frame[1], frame[2], odom.yaw)
        self._view += 1
        self._still_since = None
        if self._view < 12:
            return [Twist(0.0, 0.0)]
        assembled = self.assembler.assemble()
        if assembled.missing:
            log.warning("views %s poorly covered; deciding anyway", list(assembled.missing))
        pose = to_habitat_pose(OdomPose(odom.x, odom.y, self.heading))
        self._origin = odom
        self._future = self._pool.submit(self.decide, assembled.panorama, pose, self.step)
        self.state = "decide"
        return [Twist(0.0, 0.0)]

    def _decide(self, now: float, odom: OdomPose) -> list[Command]:
        assert self._future is not None
        if not self._future.done():
            return []
        action = self._future.result()  # a failed request raises here, in the node's tick
        self._future = None
        self.step += 1
        if isinstance(action, Stop):
            self.state = "done"
            return [Twist(0.0, 0.0), Finished("stopped")]
        assert self._origin is not None
        self._goal = goal_from_decision(self.heading, self._origin, action.angle, action.distance)
        self._move_started = now
        self.state = "move"
        if self.config.mode == "nav2":
            return [GoalPose(self._goal)]
        turn = wrap_angle(self.heading + action.angle - odom.yaw)
        self._plan = velocity_plan(
            turn,
            action.distance,
            max_linear=self.config.max_linear,
            max_angular=self.config.max_angular,
        )
        self._segment_end = now
        return self._move(now, odom)

    def _move(self, now: float, odom: OdomPose) -> list[Command]:
        assert self._goal is not None and self._origin is not None
        timed_out = now - self._move_started > self.config.move_timeout_s
        if self.config.mode == "nav2":
            arrived = odom.distance_to(self._goal) <= self.config.goal_tolerance_m
            if not (arrived or timed_out):
                return []
            out: list[Command] = []
        else:
            if now < self._segment_end and not timed_out:
                return []
            if self._plan and not timed_out:
                seg = self._plan.pop(0)
                self._segment_end = now + seg.duration_s
                return [Twist(seg.linear, seg.angular)]
            out = [Twist(0.0, 0.0)]
        turned, travelled = executed_from_odometry(self.heading, self._origin, odom)
        self.report(turned, travelled, self.step - 1)
        if self.step >= self.config.max_steps:
            self.state = "done"
            return [*out, Finished("step limit")]
        self._begin_sweep(odom)
        return out


class FramePairer:
    """Pairs colour and depth frames whose stamps differ by at most ``tolerance_s``."""

    def __init__(self, tolerance_s: float = 0.05) -> None:
        self.tolerance_s = tolerance_s
        self._rgb: tuple[float, np.ndarray] | None = None
        self._depth: tuple[float, np.ndarray] | None = None

    def add_rgb(self, stamp: float, rgb: np.ndarray) -> tuple[float, np.ndarray, np.ndarray] | None:
        self._rgb = (stamp, rgb)
        return self._pair()

    def add_depth(
        self, stamp: float, depth: np.ndarray
    ) -> tuple[float, np.ndarray, np.ndarray] | None:
        self._depth = (stamp, depth)
        return self._pair()

    def _pair(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        if self._rgb is None or self._depth is None:
            return None
        if abs(self._rgb[0] - self._depth[0]) > self.tolerance_s:
            return None
        pair = (max(self._rgb[0], self._depth[0]), self._rgb[1], self._depth[1])
        self._rgb = self._depth = None
        return pair


# -- the node (needs rclpy) -----------------------------------------------------------------------
def _import_ros() -> Any:
    import importlib

    try:
        for name in ("geometry_msgs.msg", "nav_msgs.msg", "sensor_msgs.msg", "rclpy.node"):
            importlib.import_module(name)
        return importlib.import_module("rclpy")
    except ImportError as exc:
        raise MissingExtraError("the ROS 2 bridge", ROS_INSTALL) from exc


def _publish(node: Any, command: Command, frame_id: str) -> None:  # pragma: no cover - ROS
    from geometry_msgs.msg import PoseStamped
    from geometry_msgs.msg import Twist as TwistMsg

    if isinstance(command, Twist):
        msg = TwistMsg()
        msg.linear.x, msg.angular.z = command.linear, command.angular
        node.cmd_pub.publish(msg)
    elif isinstance(command, GoalPose):
        fields = goal_pose_message_fields(command.goal, frame_id)
        msg = PoseStamped()
        msg.header.frame_id = fields["frame_id"]
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = fields["position"]
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = fields["orientation"]
        node.goal_pub.publish(msg)


def make_node(
    server: str,
    instruction: str,
    *,
    mode: str = "nav2",
    token: str | None = None,
    color_topic: str = COLOR_TOPIC,
    depth_topic: str = DEPTH_TOPIC,
    odom_topic: str = ODOM_TOPIC,
    frame_id: str = "odom",
) -> Any:  # pragma: no cover - needs a ROS 2 installation
    """A ``rclpy`` node running one episode through the server (call ``rclpy.init`` first)."""
    rclpy = _import_ros()
    from geometry_msgs.msg import PoseStamped
    from geometry_msgs.msg import Twist as TwistMsg
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from himemvln.serve.client import NavigatorClient

    client = NavigatorClient(server, token=token)
    episode_id = client.create_episode(instruction)

    def decide(panorama: Panorama, pose: Pose, step: int) -> MoveTo | Stop:
        return client.step(
            episode_id, panorama, pose=pose, step=step, depth_format="uint16", compress=True
        ).action

    def report(turned: float, travelled: float, step: int) -> None:
        client.executed(episode_id, turned, travelled, step=step)

    class NavigatorBridge(Node):
        def __init__(self) -> None:
            super().__init__("himemvln_bridge")
            self.logic = BridgeLogic(decide, report, config=BridgeConfig(mode=mode))
            self.pairer = FramePairer()
            self.odom: OdomPose | None = None
            self.create_subscription(Image, color_topic, self._on_rgb, 5)
            self.create_subscription(Image, depth_topic, self._on_depth, 5)
            self.create_subscription(Odometry, odom_topic, self._on_odom, 20)
            self.goal_pub = self.create_publisher(PoseStamped, GOAL_TOPIC, 1)
            self.cmd_pub = self.create_publisher(TwistMsg, CMD_VEL_TOPIC, 10)
            self.create_timer(0.05, self._tick)

        def _on_rgb(self, msg: Any) -> None:
            pair = self.pairer.add_rgb(stamp_seconds(msg), msg_to_rgb(msg))
            if pair is not None:
                self.logic.on_frame(*pair)

        def _on_depth(self, msg: Any) -> None:
            pair = self.pairer.add_depth(stamp_seconds(msg), msg_to_depth(msg))
            if pair is not None:
                self.logic.on_frame(*pair)

        def _on_odom(self, msg: Any) -> None:
            self.odom = odometry_pose(msg)
            if self.logic.state == "idle":
                self.logic.start(self.odom)

        def _tick(self) -> None:
            if self.odom is None:
                return
            now = self.get_clock().now().nanoseconds * 1e-9
            for command in self.logic.tick(now, self.odom):
                self._publish(command)

        def _publish(self, command: Command) -> None:
            if isinstance(command, Finished):
                self.get_logger().info(f"episode {episode_id} finished: {command.reason}")
                rclpy.shutdown()
            else:
                _publish(self, command, frame_id)

    return NavigatorBridge()


def main(argv: list[str] | None = None) -> int:  # pragma: no cover - needs ROS 2
    """``python -m himemvln.serve.ros2 --server URL --instruction TEXT [--mode nav2|cmd_vel]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m himemvln.serve.ros2")
    parser.add_argument("--server", required=True, help="navigator server URL")
    parser.add_argument("--instruction", required=True)
    parser.add_argument("--mode", choices=("nav2", "cmd_vel"), default="nav2")
    args = parser.parse_args(argv)
    rclpy = _import_ros()
    rclpy.init()
    node = make_node(args.server, args.instruction, mode=args.mode)
    try:
        rclpy.spin(node)
    finally:
        node.logic.close()
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
