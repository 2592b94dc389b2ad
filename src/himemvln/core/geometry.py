"""Headings, quaternions and direction words in Habitat's conventions.

World frame: y is up, the agent looks along -z at heading 0, and headings are radians
counter-clockwise seen from above (turning left increases the heading). Quaternions are
``[x, y, z, w]`` as in the R2R-CE files.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

TWO_PI = 2.0 * math.pi
NUM_VIEWS = 12
VIEW_SPACING = TWO_PI / NUM_VIEWS  # 30 degrees between panorama views

# One word per 30-degree sector, sector k centred on panorama view k (view k looks at
# heading + k*30deg, so sector 3 is 90deg to the left).
DIRECTION_WORDS: tuple[str, ...] = (
    "front", "front-left", "front-left", "left", "back-left", "back-left",
    "back", "back-right", "back-right", "right", "front-right", "front-right",
)  # fmt: skip


def wrap_angle(angle: float) -> float:
    """Wrap to [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


def wrap_angle_positive(angle: float) -> float:
    """Wrap to [0, 2pi)."""
    a = angle % TWO_PI
    return 0.0 if a >= TWO_PI else a


def angle_difference(a: float, b: float) -> float:
    """Absolute smallest difference between two angles, in [0, pi]."""
    return abs(wrap_angle(a - b))


def heading_from_quaternion(q: Sequence[float]) -> float:
    """Heading (radians, CCW from above, 0 = looking along -z) of an ``[x, y, z, w]`` quaternion.

    Works for any rotation: rotates the forward vector (0, 0, -1) and measures its yaw, so a
    quaternion with small roll/pitch still gives the heading a Habitat agent has.
    """
    x, y, z, w = (float(v) for v in q)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if norm == 0.0:
        raise ValueError("quaternion [0, 0, 0, 0] has no rotation")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    # forward = R(q) @ (0, 0, -1): minus the third column of the rotation matrix
    fx = -(2.0 * (x * z + w * y))
    fz = -(1.0 - 2.0 * (x * x + y * y))
    return wrap_angle(math.atan2(-fx, -fz))


def quaternion_from_heading(heading: float) -> tuple[float, float, float, float]:
    """Pure-yaw ``[x, y, z, w]`` quaternion (x = z = 0) for a heading."""
    half = heading / 2.0
    return (0.0, math.sin(half), 0.0, math.cos(half))


def forward_vector(heading: float) -> tuple[float, float]:
    """Unit (dx, dz) on the floor plane the agent faces at this heading."""
    return (-math.sin(heading), -math.cos(heading))


def heading_towards(dx: float, dz: float) -> float:
    """Heading that faces the floor-plane displacement (dx, dz)."""
    return wrap_angle(math.atan2(-dx, -dz))


def direction_sector(relative_angle: float) -> int:
    """Sector 0..11 of an angle relative to the heading (CCW), sector k centred on view k."""
    return int(round(wrap_angle_positive(relative_angle) / VIEW_SPACING)) % NUM_VIEWS


def direction_word(relative_angle: float) -> str:
    """Prompt word for a relative angle: front, front-left, left, ..., front-right."""
    return DIRECTION_WORDS[direction_sector(relative_angle)]


def opposite_direction(relative_angle: float) -> float:
    """The direction straight back, relative to the same heading."""
    return wrap_angle_positive(relative_angle + math.pi)
