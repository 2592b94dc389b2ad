"""Data types and geometry shared by every layer (imports numpy only)."""

from himemvln.core.geometry import (
    DIRECTION_WORDS,
    NUM_VIEWS,
    VIEW_SPACING,
    angle_difference,
    direction_sector,
    direction_word,
    forward_vector,
    heading_from_quaternion,
    heading_towards,
    opposite_direction,
    quaternion_from_heading,
    wrap_angle,
    wrap_angle_positive,
)
from himemvln.core.types import (
    CAMERA_HEIGHT,
    DEPTH_SIZE,
    FORWARD_STEP,
    HFOV_DEG,
    MAX_DEPTH,
    RGB_SIZE,
    Action,
    Episode,
    Goal,
    GroundTruthPath,
    Instruction,
    MoveTo,
    ObjectLabel,
    Observation,
    Panorama,
    Pose,
    StepResult,
    Stop,
    TrajectoryRecord,
    Vec3,
    Waypoint,
)

__all__ = [
    "CAMERA_HEIGHT", "DEPTH_SIZE", "DIRECTION_WORDS", "FORWARD_STEP", "HFOV_DEG", "MAX_DEPTH",
    "NUM_VIEWS", "RGB_SIZE", "VIEW_SPACING", "Action", "Episode", "Goal", "GroundTruthPath",
    "Instruction", "MoveTo", "ObjectLabel", "Observation", "Panorama", "Pose", "StepResult",
    "Stop", "TrajectoryRecord", "Vec3", "Waypoint", "angle_difference", "direction_sector",
    "direction_word", "forward_vector", "heading_from_quaternion", "heading_towards",
    "opposite_direction", "quaternion_from_heading", "wrap_angle", "wrap_angle_positive",
]  # fmt: skip
