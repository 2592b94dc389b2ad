"""A small habitat-sim double: exactly the simulator calls listed in envs/habitat/actions.py.

The world is an empty rectangular room (x in [X0, X1], z in [Z0, Z1], floor y = 0) for a
cylinder of radius 0.1 m. ``move_forward`` moves 0.25 m along the heading; a step that would
leave the room is clipped to it (sliding along the wall) when sliding is on, or not taken at
all when it is off, and reports a collision either way, as habitat-sim's move filter does.
The shortest path in an empty convex room is the straight line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from himemvln.core import Episode, Goal, Instruction, quaternion_from_heading
from himemvln.envs.habitat.sensors import RigConfig, sensor_specs

X0, X1, Z0, Z1 = -2.0, 4.0, -2.0, 2.0
RADIUS = 0.1


@dataclass
class FakeQuat:
    """numpy-quaternion's attribute names."""

    x: float
    y: float
    z: float
    w: float


@dataclass
class FakeState:
    position: np.ndarray
    rotation: Any
    sensor_states: dict = field(default_factory=dict)


def inside(p: np.ndarray) -> bool:
    return (X0 + RADIUS <= p[0] <= X1 - RADIUS) and (Z0 + RADIUS <= p[2] <= Z1 - RADIUS)


class FakeAgent:
    def __init__(self, sliding: bool) -> None:
        self.sliding = sliding
        self.position = np.zeros(3)
        self.rotation = FakeQuat(0.0, 0.0, 0.0, 1.0)
        self.calls: list[str] = []

    def get_state(self) -> FakeState:
        return FakeState(
            self.position.copy(), FakeQuat(**vars(self.rotation)), {"rgb_0": "stale sensor pose"}
        )

    def set_state(self, state: FakeState, reset_sensors: bool = True) -> None:
        assert state.sensor_states == {}, "sensor states must be cleared so sensors follow"
        assert isinstance(state.rotation, list), "habitat-sim converts a list [x, y, z, w]"
        x, y, z, w = state.rotation
        n = math.sqrt(x * x + y * y + z * z + w * w)
        assert abs(n - 1.0) < 1e-5, "habitat-sim validates a unit quaternion"
        self.position = np.asarray(state.position, dtype=np.float64).copy()
        self.rotation = FakeQuat(x, y, z, w)
        self.calls.append("set_state")

    def heading(self) -> float:
        r = self.rotation
        return 2.0 * math.atan2(r.y, r.w)

    def act(self, action_id: Any) -> bool:
        assert action_id == "move_forward", f"unexpected action {action_id!r}"
        self.calls.append("act")
        h = self.heading()
        target = self.position + 0.25 * np.array([-math.sin(h), 0.0, -math.cos(h)])
        if inside(target):
            self.position = target
            return False
        if self.sliding:
            self.position = np.array([
                min(max(target[0], X0 + RADIUS), X1 - RADIUS), 0.0,
                min(max(target[2], Z0 + RADIUS), Z1 - RADIUS),
            ])  # fmt: skip
        return True


class FakeShortestPath:
    def __init__(self) -> None:
        self.requested_start: Any = None
        self.requested_end: Any = None
        self.geodesic_distance = math.inf


class FakePathFinder:
    def find_path(self, path: FakeShortestPath) -> bool:
        a = np.asarray(path.requested_start, dtype=np.float64)
        b = np.asarray(path.requested_end, dtype=np.float64)
        if not (inside(a) and inside(b)):
            path.geodesic_distance = math.inf
            return False
        path.geodesic_distance = float(math.hypot(b[0] - a[0], b[2] - a[2]))
        return True

    def is_navigable(self, point: Any) -> bool:
        return inside(np.asarray(point, dtype=np.float64))

    def snap_point(self, point: Any) -> np.ndarray:
        p = np.asarray(point, dtype=np.float64)
        return np.array(
            [
                min(max(p[0], X0 + RADIUS), X1 - RADIUS),
                0.0,
                min(max(p[2], Z0 + RADIUS), Z1 - RADIUS),
            ]
        )


@dataclass
class FakeCategory:
    mp: str
    raw: str = ""

    def name(self, mapping: str = "") -> str:
        return self.raw if mapping == "raw" else self.mp


@dataclass
class FakeRegionCategory:
    label: str

    def name(self) -> str:
        return self.label


@dataclass
class FakeRegion:
    category: FakeRegionCategory


@dataclass
class FakeObject:
    id: str
    category: FakeCategory
    region: FakeRegion | None = None


class FakeSemanticScene:
    def __init__(self) -> None:
        kitchen = FakeRegion(FakeRegionCategory("kitchen"))
        lounge = FakeRegion(FakeRegionCategory("familyroom/lounge"))
        self.objects = [
            FakeObject("0_0_0", FakeCategory("floor", "floor"), kitchen),
            None,
            FakeObject("0_0_7", FakeCategory("chair", "kitchen chair"), kitchen),
            FakeObject("0_1_9", FakeCategory("tv_monitor", "tv"), lounge),
        ]


class FakeSim:
    def __init__(self, rig: RigConfig, sliding: bool = True) -> None:
        self.rig = rig
        self.agent = FakeAgent(sliding)
        self.pathfinder = FakePathFinder()
        self.semantic_scene = FakeSemanticScene()
        self.seeds: list[int] = []
        self.closed = False
        self.renders = 0

    def get_agent(self, agent_id: int) -> FakeAgent:
        assert agent_id == 0
        return self.agent

    def seed(self, new_seed: int) -> None:
        self.seeds.append(new_seed)

    def close(self) -> None:
        self.closed = True

    def get_sensor_observations(self) -> dict[str, np.ndarray]:
        """Images that depend on the pose and the camera: RGBA, raw metres, uint32 ids."""
        self.renders += 1
        p, h = self.agent.position, self.agent.heading()
        out: dict[str, np.ndarray] = {}
        for spec in sensor_specs(self.rig):
            hh, ww = spec.resolution
            yaw = h + spec.orientation[1]
            if spec.kind == "rgb":
                img = np.zeros((hh, ww, 4), np.uint8)
                img[..., 0] = int(round(math.degrees(yaw))) % 256
                img[..., 1] = int(round(p[0] * 10)) % 256
                img[..., 3] = 255  # alpha, which the adapter drops
                out[spec.uuid] = img
            elif spec.kind == "depth":
                d = np.full((hh, ww), 2.0 + math.cos(yaw) + 0.1 * p[0], np.float32)
                d[0, :] = 25.0  # beyond the range
                d[-1, :] = 0.0  # nothing hit
                out[spec.uuid] = d
            else:
                ids = np.zeros((hh, ww), np.uint32)
                ids[: hh // 2] = 7
                ids[hh // 2 :, : ww // 2] = 9
                out[spec.uuid] = ids
        return out


def make_episode(
    start=(0.0, 0.0, 0.0),
    heading=0.0,
    goal=(3.0, 0.0, 0.0),
    scene_id="mp3d/fakeScan/fakeScan.glb",
    episode_id="7",
) -> Episode:
    return Episode(
        episode_id=episode_id, trajectory_id=1, scene_id=scene_id,
        start_position=tuple(float(v) for v in start),
        start_rotation=quaternion_from_heading(heading),
        goals=(Goal(tuple(float(v) for v in goal), 3.0),),
        instruction=Instruction("walk to the kitchen"),
        geodesic_distance=math.dist(start, goal),
    )  # fmt: skip
