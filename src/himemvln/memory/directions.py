"""Where the agent came from, where its start is, and what it just did: dead reckoning.

Only the executed moves are used (angle relative to the heading before the move, CCW radians;
after the move the agent faces that direction), never the simulator's pose, so the same code
runs on a robot with odometry or with none.

CameFrom_{t+1} = Opp(a_t): after turning by a_t and walking, the way back is straight behind,
so the word alone is nearly always "back". What makes it informative is which *candidate*
points back (:meth:`DeadReckoning.came_from_candidate`), and the case of a blocked move
(turned, did not advance): the way back then lies wherever the previous one was, rotated.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from himemvln.core.geometry import (
    angle_difference,
    direction_word,
    forward_vector,
    heading_towards,
    wrap_angle,
    wrap_angle_positive,
)

MIN_TRAVEL = 0.05  # metres: below this a move counts as blocked (turned in place)


@dataclass(frozen=True)
class MoveRecord:
    """One executed move: turn ``angle`` (CCW, wrapped to [-pi, pi)), then walk ``distance``."""

    angle: float
    distance: float

    def describe(self) -> str:
        word = direction_word(self.angle)
        if self.distance < MIN_TRAVEL:
            return f"turned {word}, blocked"
        return f"{word} {self.distance:.1f} m"


@dataclass(frozen=True)
class OriginEstimate:
    """The start, seen from the current pose: relative angle (CCW), word and distance."""

    angle: float
    direction: str
    distance: float

    def describe(self) -> str:
        if self.distance < 0.25:
            return "the start is here"
        return f"the start is {self.direction}, {self.distance:.1f} m away"


class DeadReckoning:
    """Integrates executed moves in a frame with the start at the origin, heading 0."""

    def __init__(self, last_k: int = 5) -> None:
        self.last_k = last_k
        self.reset()

    def reset(self) -> None:
        self.x = 0.0
        self.z = 0.0
        self.heading = 0.0
        self.came_from: float | None = None  # relative angle of the way back, [0, 2pi)
        self.total_distance = 0.0
        self.num_moves = 0
        self.recent: deque[MoveRecord] = deque(maxlen=self.last_k)

    def record_move(self, angle: float, distance: float) -> None:
        if distance < 0 or not math.isfinite(distance) or not math.isfinite(angle):
            raise ValueError(
                f"record_move: need a finite angle and distance >= 0, got ({angle}, {distance})"
            )
        a = wrap_angle(angle)
        self.heading = wrap_angle(self.heading + a)
        if distance >= MIN_TRAVEL:
            fx, fz = forward_vector(self.heading)
            self.x += distance * fx
            self.z += distance * fz
            self.came_from = math.pi
        elif self.came_from is not None:
            self.came_from = wrap_angle_positive(self.came_from - a)
        self.total_distance += distance
        self.num_moves += 1
        self.recent.append(MoveRecord(a, distance))

    @property
    def came_from_word(self) -> str | None:
        return None if self.came_from is None else direction_word(self.came_from)

    def came_from_candidate(
        self, candidate_angles: Sequence[float], tolerance: float = math.radians(45.0)
    ) -> int | None:
        """Index of the candidate that leads back (nearest to CameFrom within ``tolerance``)."""
        if self.came_from is None or not candidate_angles:
            return None
        diffs = [angle_difference(a, self.came_from) for a in candidate_angles]
        best = min(range(len(diffs)), key=diffs.__getitem__)
        return best if diffs[best] <= tolerance else None

    def origin(self) -> OriginEstimate:
        dist = math.hypot(self.x, self.z)
        if dist < 1e-9:
            return OriginEstimate(0.0, "here", 0.0)
        rel = wrap_angle_positive(heading_towards(-self.x, -self.z) - self.heading)
        return OriginEstimate(rel, direction_word(rel), dist)

    def recent_summary(self) -> str:
        if not self.recent:
            return "none yet"
        return "; ".join(m.describe() for m in self.recent)
