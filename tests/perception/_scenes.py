"""Hand-built floor plans with known geometry, and an exact straight-move clearance check."""

from __future__ import annotations

import math

import numpy as np

from himemvln.core import ObjectLabel, Waypoint, forward_vector
from himemvln.perception.synthetic import (
    FloorRegion,
    Scene,
    Segment,
    box,
    box_top,
    wall_with_gaps,
)


def corridor(width: float = 1.5, length: float = 12.0) -> Scene:
    """A corridor along -z from z = +1 (closed) to z = -length (closed)."""
    h = width / 2
    segs = [
        Segment((-h, 1.0), (-h, -length), 2.6, 10),
        Segment((h, 1.0), (h, -length), 2.6, 11),
        Segment((-h, 1.0), (h, 1.0), 2.6, 12),
        Segment((-h, -length), (h, -length), 2.6, 13),
    ]
    return Scene(tuple(segs), {i: ObjectLabel("wall", "hallway") for i in (10, 11, 12, 13)})


def room_with_door() -> Scene:
    """A 4 m x 4 m bedroom (x, z in [-2, 2]) whose left wall (x = -2) has a 1 m doorway at
    z = 0.5, opening into a 6 m x 8 m living room (x in [-8, -2])."""
    segs: list[Segment] = []
    segs += wall_with_gaps((-2.0, 2.0), (-2.0, -2.0), 10, gaps=[(1.5, 1.0)])  # door z in [0, 1]
    segs += wall_with_gaps((-2.0, -2.0), (2.0, -2.0), 11)
    segs += wall_with_gaps((2.0, -2.0), (2.0, 2.0), 12)
    segs += wall_with_gaps((2.0, 2.0), (-2.0, 2.0), 13)
    segs += wall_with_gaps((-8.0, -4.0), (-8.0, 4.0), 14)
    segs += wall_with_gaps((-8.0, 4.0), (-2.0, 4.0), 15)
    segs += wall_with_gaps((-8.0, -4.0), (-2.0, -4.0), 16)
    segs += wall_with_gaps((-2.0, 4.0), (-2.0, 2.0), 17)
    segs += wall_with_gaps((-2.0, -2.0), (-2.0, -4.0), 18)
    segs += box(0.8, -1.9, 1.9, -0.4, 0.6, 20)  # bed, front-right
    segs += box(-1.9, -1.9, -1.5, -1.5, 0.7, 21)  # nightstand, front-left corner
    segs += box(-6.0, -1.0, -4.0, 0.0, 0.8, 22)  # sofa in the living room
    labels = {i: ObjectLabel("wall", "bedroom") for i in (10, 11, 12, 13)}
    labels |= {i: ObjectLabel("wall", "living room") for i in (14, 15, 16, 17, 18)}
    labels |= {
        20: ObjectLabel("bed", "bedroom", 20),
        21: ObjectLabel("nightstand", "bedroom", 21),
        22: ObjectLabel("sofa", "living room", 22),
        30: ObjectLabel("floor", "bedroom"),
        31: ObjectLabel("floor", "living room"),
    }
    floors = (FloorRegion(-2.0, -2.0, 2.0, 2.0, 30), FloorRegion(-8.0, -4.0, -2.0, 4.0, 31))
    tops = (
        box_top(0.8, -1.9, 1.9, -0.4, 0.6, 20),
        box_top(-1.9, -1.9, -1.5, -1.5, 0.7, 21),
        box_top(-6.0, -1.0, -4.0, 0.0, 0.8, 22),
    )
    return Scene(tuple(segs), labels, floors, tops=tops)


def wall_ahead(distance: float = 1.5) -> Scene:
    """A big room closed by a wall ``distance`` m ahead (z = -distance)."""
    segs = [
        Segment((-6.0, -distance), (6.0, -distance), 2.6, 10),
        Segment((6.0, -distance), (6.0, 6.0), 2.6, 11),
        Segment((6.0, 6.0), (-6.0, 6.0), 2.6, 12),
        Segment((-6.0, 6.0), (-6.0, -distance), 2.6, 13),
    ]
    return Scene(tuple(segs), {i: ObjectLabel("wall") for i in (10, 11, 12, 13)})


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def _segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    return (orient(a, b, c) * orient(a, b, d) < 0) and (orient(c, d, a) * orient(c, d, b) < 0)


def move_clearance(
    scene: Scene, start: tuple[float, float], heading: float, wp: Waypoint, min_top: float = 0.1
) -> float:
    """Smallest distance between the straight move and any obstacle taller than ``min_top``."""
    dx, dz = forward_vector(heading + wp.angle)
    a = np.array(start, dtype=float)
    b = a + wp.distance * np.array([dx, dz])
    best = math.inf
    for seg in scene.segments:
        if seg.top < min_top:
            continue
        c, d = np.array(seg.start, dtype=float), np.array(seg.end, dtype=float)
        if _segments_cross(a, b, c, d):
            return 0.0
        best = min(
            best,
            _point_segment(a, c, d),
            _point_segment(b, c, d),
            _point_segment(c, a, b),
            _point_segment(d, a, b),
        )
    return best
