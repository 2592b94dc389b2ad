"""Which way is up in a scene mesh: the one detection every entry point uses (eval, serve, the
benches, ``himemvln render``).

The world is y-up; a z-up file is turned by :func:`~himemvln.envs.mesh.loader.z_up_to_y_up`.
Evidence, strongest first:

1. an episode's start (Habitat's y-up frame): the axis that puts a walkable floor under it
   (where both readings do, as a wall read as a floor may, the area decides);
2. the up-facing area: the area of faces whose normal lies within ``max_slope_deg`` of up.
   Floors, seats and table tops face up, and a room is wider than it is tall, so the true up
   axis has the larger such area (read the wrong way, only the walls facing one side count).

An axis forced (``--up-axis``, ``env.up_axis``) or chosen without a start whose up-facing
area is under :data:`IMPLAUSIBLE_RATIO` of the other axis's is logged as a warning (the agent
would stand on a wall) and marked ``plausible=False``; the benches print it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from himemvln.envs.mesh.loader import UpAxis
from himemvln.envs.raycast import SurfaceMesh
from himemvln.errors import EnvError

logger = logging.getLogger(__name__)

AxisRequest = UpAxis | Literal["auto"]
IMPLAUSIBLE_RATIO = 0.8  # a reading with under 80 % of the other's up-facing area is suspect


@dataclass(frozen=True)
class UpAxisChoice:
    """The axis a scene is read with, why, and the up-facing area (m^2) of each reading."""

    axis: UpAxis
    reason: str
    up_area_m2: dict[str, float]
    plausible: bool

    def to_json(self) -> dict[str, object]:
        return {
            "axis": self.axis,
            "reason": self.reason,
            "plausible": self.plausible,
            "up_area_m2": {k: round(v, 2) for k, v in self.up_area_m2.items()},
        }


def up_facing_area(mesh: SurfaceMesh, max_slope_deg: float = 45.0) -> dict[str, float]:
    """Area of the faces facing up when the file (read y-up, unturned) is y-up and z-up."""
    tri = mesh.triangles().astype(np.float64)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    normals = mesh.face_normals().astype(np.float64)
    cos_slope = math.cos(math.radians(max_slope_deg))
    # z-up: the file's +z is up (z_up_to_y_up maps z to the new y)
    return {axis: float(area[normals[:, k] >= cos_slope].sum()) for axis, k in (("y", 1), ("z", 2))}


def other_of(axis: UpAxis) -> UpAxis:
    return "z" if axis == "y" else "y"


def choose_up_axis(
    mesh: SurfaceMesh,
    requested: AxisRequest = "auto",
    *,
    floor_under_start: Callable[[UpAxis], bool] | None = None,
    where: str = "",
    max_slope_deg: float = 45.0,
) -> UpAxisChoice:
    """The up axis of ``mesh`` (read y-up, unturned); see the module doc.

    ``floor_under_start(axis)``: whether an episode's start stands on a floor read that way
    (None where there is no episode, as in the benches and ``render``).
    """
    if requested not in ("auto", "y", "z"):
        raise EnvError(f"{where or 'mesh'}: up axis must be auto, y or z, got {requested!r}")
    areas = up_facing_area(mesh, max_slope_deg)
    by_area: UpAxis = "z" if areas["z"] > areas["y"] else "y"
    fits = floor_under_start
    if requested != "auto":
        axis, reason = requested, "forced"
    elif fits is not None and fits(by_area):
        axis, reason = (
            by_area,
            f"a floor lies under the start read {by_area}-up, the larger up-facing area",
        )
    elif fits is not None and fits(other_of(by_area)):
        axis, reason = (
            other_of(by_area),
            f"a floor lies under the start only read {other_of(by_area)}-up",
        )
    else:
        axis, reason = by_area, "the larger up-facing area"
    other = other_of(axis)
    # a floor under an episode's start outweighs the areas (a scan's far walls may face up)
    plausible = reason.startswith("a floor") or areas[axis] >= IMPLAUSIBLE_RATIO * areas[other]
    choice = UpAxisChoice(axis, reason, areas, plausible)
    if not plausible:
        logger.warning(
            "%s: read %s-up (%s), but only %.1f m^2 faces up that way against %.1f m^2 "
            "%s-up: the floor is probably a wall; pass --up-axis %s (env.up_axis: %s) if so",
            where or mesh.name,
            axis,
            reason,
            areas[axis],
            areas[other],
            other,
            other,
            other,
        )
    else:
        logger.info(
            "%s: %s-up (%s; up-facing area y %.1f, z %.1f m^2)",
            where or mesh.name,
            axis,
            reason,
            areas["y"],
            areas["z"],
        )
    return choice


__all__ = ["IMPLAUSIBLE_RATIO", "AxisRequest", "UpAxisChoice", "choose_up_axis", "up_facing_area"]
