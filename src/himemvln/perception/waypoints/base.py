"""The waypoint-predictor contract and the CWP heatmap layout it shares.

A predictor turns a panorama into at most K candidate waypoints (angle CCW from the heading,
distance in metres). Both predictors score the same grid as the candidate waypoint predictor
(CWP) of Discrete-Continuous-VLN: 120 angles of 3 degrees by 12 distances of 0.25 m, so their
candidates are interchangeable downstream.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from himemvln.core import Panorama, Pose, Waypoint, forward_vector

NUM_ANGLES = 120  # 3 degrees per bin
NUM_DISTANCES = 12  # 0.25 m .. 3.0 m
ANGLE_BIN = 2.0 * math.pi / NUM_ANGLES
DISTANCE_STEP = 0.25
DISTANCES = DISTANCE_STEP * np.arange(1, NUM_DISTANCES + 1)  # metres, bin j -> (j + 1) * 0.25
MAX_CANDIDATES = 5


@runtime_checkable
class WaypointPredictor(Protocol):
    """Panorama -> up to ``max_candidates`` waypoints, best first."""

    max_candidates: int

    def predict(self, panorama: Panorama, came_from: float | None = None) -> list[Waypoint]:
        """Candidate waypoints, sorted by descending score.

        ``came_from`` is the way back to where the agent was before its last move, radians
        CCW from the heading (pi right after a straight move), or None where there is none
        (the episode start) or it is unknown. A predictor may use it or ignore it.
        """
        ...


FloorQuery = Callable[[tuple[float, float, float]], bool]  # an env's is_navigable(point)


def on_floor(waypoints: Sequence[Waypoint], pose: Pose, navigable: FloorQuery) -> list[Waypoint]:
    """The waypoints whose landing point (``distance`` along ``pose.heading + angle``) the
    environment says the agent may stand on."""
    x, y, z = pose.position
    kept = []
    for w in waypoints:
        dx, dz = forward_vector(pose.heading + w.angle)
        if navigable((x + dx * w.distance, y, z + dz * w.distance)):
            kept.append(w)
    return kept
