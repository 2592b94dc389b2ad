"""Waypoint predictors: panorama -> up to five (angle, distance) candidates.

Import the torch-based CWP from :mod:`himemvln.perception.waypoints.cwp` explicitly; this
package itself stays numpy-only.
"""

from himemvln.perception.waypoints.base import (
    ANGLE_BIN,
    DISTANCES,
    MAX_CANDIDATES,
    NUM_ANGLES,
    NUM_DISTANCES,
    WaypointPredictor,
)
from himemvln.perception.waypoints.depth import DepthWaypointConfig, DepthWaypointPredictor
from himemvln.perception.waypoints.freespace import FreeSpaceConfig

__all__ = [
    "ANGLE_BIN",
    "DISTANCES",
    "MAX_CANDIDATES",
    "NUM_ANGLES",
    "NUM_DISTANCES",
    "DepthWaypointConfig",
    "DepthWaypointPredictor",
    "FreeSpaceConfig",
    "WaypointPredictor",
]
