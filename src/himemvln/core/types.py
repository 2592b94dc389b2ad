"""The data types every layer speaks: frozen, typed, numpy-only.

Arrays inside frozen dataclasses are not copied; treat them as read-only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from himemvln.core.geometry import NUM_VIEWS, direction_word, wrap_angle_positive

Vec3 = tuple[float, float, float]

# Defaults of the Discrete-Continuous-VLN / Open-Nav camera rig.
RGB_SIZE = 224
DEPTH_SIZE = 256
HFOV_DEG = 90.0
CAMERA_HEIGHT = 1.25
MAX_DEPTH = 10.0
# The category of instance id 0 in every env: a ray that hit nothing, or a surface no
# annotation covers (an unlabelled scan); never an object.
NO_LABEL = "nothing"
FORWARD_STEP = 0.25  # metres per low-level forward step
# Decision steps (moves and STOP) before an episode is truncated: a cap of the order Open-Nav
# and HiMemVLN evaluate their zero-shot LLM navigators with (a few tens of calls per episode).
MAX_DECISION_STEPS = 15


@dataclass(frozen=True)
class Pose:
    """Agent position (x, y, z; y up, on the floor) and heading (radians CCW, 0 = -z)."""

    position: Vec3
    heading: float


@dataclass(frozen=True)
class ObjectLabel:
    """What a semantic instance id stands for."""

    category: str
    room: str | None = None
    instance: int | None = None


@dataclass(frozen=True, eq=False)
class Panorama:
    """12 views 30deg apart; view k looks at ``heading + k*30deg`` (view 1 is 30deg LEFT).

    ``rgb`` uint8 [12, H, W, 3]; ``depth`` float32 metres [12, Hd, Wd] (0 = no reading);
    ``semantic`` int32 instance ids [12, Hs, Ws] with ``labels`` id -> ObjectLabel.
    """

    rgb: np.ndarray
    depth: np.ndarray
    semantic: np.ndarray | None = None
    labels: Mapping[int, ObjectLabel] = field(default_factory=dict)
    hfov_deg: float = HFOV_DEG
    max_depth: float = MAX_DEPTH

    def __post_init__(self) -> None:
        if self.rgb.ndim != 4 or self.rgb.shape[0] != NUM_VIEWS or self.rgb.shape[3] != 3:
            raise ValueError(f"Panorama.rgb must be [12, H, W, 3], got {self.rgb.shape}")
        if self.rgb.dtype != np.uint8:
            raise ValueError(f"Panorama.rgb must be uint8, got {self.rgb.dtype}")
        if self.depth.ndim != 3 or self.depth.shape[0] != NUM_VIEWS:
            raise ValueError(f"Panorama.depth must be [12, H, W], got {self.depth.shape}")
        if self.depth.dtype != np.float32:
            raise ValueError(f"Panorama.depth must be float32 metres, got {self.depth.dtype}")
        if self.semantic is not None and (
            self.semantic.ndim != 3 or self.semantic.shape[0] != NUM_VIEWS
        ):
            raise ValueError(f"Panorama.semantic must be [12, H, W], got {self.semantic.shape}")

    @property
    def num_views(self) -> int:
        return int(self.rgb.shape[0])


@dataclass(frozen=True)
class Waypoint:
    """A candidate to move to: angle radians CCW from the heading in [0, 2pi), metres."""

    angle: float
    distance: float
    score: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "angle", wrap_angle_positive(self.angle))

    @property
    def direction(self) -> str:
        return direction_word(self.angle)

    def view_index(self) -> int:
        """The panorama view centred on this waypoint (round to the nearest 30deg)."""
        return int(round(self.angle / (2 * math.pi / NUM_VIEWS))) % NUM_VIEWS


@dataclass(frozen=True)
class MoveTo:
    """Turn in place to ``heading + angle``, then ``floor(distance / 0.25)`` forward steps."""

    angle: float
    distance: float

    @property
    def forward_steps(self) -> int:
        # The epsilon keeps 0.75 / 0.25 from flooring to 2 through float error.
        return int(math.floor(self.distance / FORWARD_STEP + 1e-6))


@dataclass(frozen=True)
class Stop:
    """End the episode here."""


Action = MoveTo | Stop


@dataclass(frozen=True)
class Goal:
    position: Vec3
    radius: float


@dataclass(frozen=True)
class Instruction:
    text: str
    tokens: tuple[int, ...] = ()
    extra: Mapping[str, Any] = field(default_factory=dict)  # unknown keys, kept for round trips


@dataclass(frozen=True)
class Episode:
    """One R2R-CE episode, every field of the file kept (unknown ones in ``extra``).

    ``episode_id`` is a string everywhere in the code (the gt files key by string);
    ``id_is_int`` remembers how the file wrote it so a round trip is exact.
    """

    episode_id: str
    trajectory_id: int | str
    scene_id: str
    start_position: Vec3
    start_rotation: tuple[float, float, float, float]
    goals: tuple[Goal, ...]
    instruction: Instruction
    geodesic_distance: float
    reference_path: tuple[Vec3, ...] = ()
    info: Mapping[str, Any] = field(default_factory=dict)  # the whole ``info`` dict
    extra: Mapping[str, Any] = field(default_factory=dict)
    id_is_int: bool = False

    @property
    def goal_position(self) -> Vec3:
        return self.goals[0].position


@dataclass(frozen=True)
class GroundTruthPath:
    """Dense gt path of an episode (``*_gt.json.gz``): locations ~0.25 m apart."""

    episode_id: str
    locations: tuple[Vec3, ...]
    actions: tuple[int, ...] = ()
    forward_steps: int = 0


@dataclass(frozen=True, eq=False)
class Observation:
    """What the agent receives at a decision step."""

    panorama: Panorama
    instruction: str
    pose: Pose  # the simulator's pose; a robot gives odometry; the agent may ignore it
    step: int  # decision steps taken so far


@dataclass(frozen=True)
class StepResult:
    """What ``NavEnv.step`` returns. Two end signals, as in Gymnasium: ``stopped`` (the agent
    chose STOP) and ``truncated`` (the decision-step limit); the observation after an end is
    still valid (the final view) so a caller can show it."""

    observation: Observation
    stopped: bool
    truncated: bool
    collided: bool = False  # some forward sub-step of this move was blocked
    forward_steps_taken: int = 0

    @property
    def done(self) -> bool:
        return self.stopped or self.truncated


@dataclass(frozen=True)
class TrajectoryRecord:
    """Everything the metrics need about one executed episode.

    ``positions[i]`` is every recorded position (start, then each 0.25 m sub-step), with
    ``geodesic_distances[i]`` to the goal there. ``decision_indices[k]`` is the index into
    ``positions`` where decision step k ended (the first entry, 0, is the start), so the
    amnesia metrics can find the moves. ``steps`` counts decision steps (moves + STOP).
    """

    episode_id: str
    positions: tuple[Vec3, ...]
    geodesic_distances: tuple[float, ...]
    stopped: bool
    collisions: int
    steps: int
    decision_indices: tuple[int, ...] = ()
    headings: tuple[float, ...] = ()  # agent heading after each decision step (optional)
    truncated: bool = False

    def __post_init__(self) -> None:
        if len(self.positions) != len(self.geodesic_distances):
            raise ValueError(
                f"TrajectoryRecord {self.episode_id}: {len(self.positions)} positions but "
                f"{len(self.geodesic_distances)} geodesic_distances; they must match"
            )
        if not self.positions:
            raise ValueError(f"TrajectoryRecord {self.episode_id}: no positions recorded")

    def to_json(self) -> dict[str, Any]:
        return {
            "episode_id": self.episode_id,
            "positions": [list(p) for p in self.positions],
            "geodesic_distances": list(self.geodesic_distances),
            "stopped": self.stopped,
            "collisions": self.collisions,
            "steps": self.steps,
            "decision_indices": list(self.decision_indices),
            "headings": list(self.headings),
            "truncated": self.truncated,
        }
