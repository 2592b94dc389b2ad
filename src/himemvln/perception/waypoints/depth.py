"""The embedded waypoint predictor: candidates from depth geometry alone, no weights.

It scores the CWP grid (120 angles x 12 distances) from the panorama's free space: a bin is
allowed only if a straight move of that length keeps the agent's disc clear (see
:func:`~himemvln.perception.waypoints.freespace.corridor_reach`), and among allowed bins it
prefers open directions, openings (a direction much clearer than its neighbours: a doorway,
the continuation of a corridor) and longer moves. NMS with a wide angular window then spreads
the K picks over distinct directions, because a navigator needs choices, not five variants of
the same one.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from himemvln.core import Panorama, Waypoint
from himemvln.errors import ConfigError
from himemvln.perception.waypoints.base import (
    ANGLE_BIN,
    DISTANCES,
    MAX_CANDIDATES,
    NUM_ANGLES,
)
from himemvln.perception.waypoints.freespace import (
    FreeSpaceConfig,
    corridor_reach,
    free_range_profile,
)
from himemvln.perception.waypoints.nms import nms_circular

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DepthWaypointConfig:
    """Knobs of :class:`DepthWaypointPredictor`; the defaults were tuned on ``house-val``."""

    agent_radius: float = 0.18  # the house env's agent (VLN-CE's is 0.1: smaller is safe)
    lateral_margin: float = 0.02  # beyond the radius: the house grid's 5 cm cells
    margin_per_metre: float = 0.01  # bearing error (about half a degree) grows with range
    stop_margin: float = 0.1  # stop this far before the first contact along the move
    open_cap: float = 5.0  # ranges beyond this count as fully open
    opening_window_deg: float = 30.0  # neighbours compared for the opening bonus
    w_open: float = 1.0
    w_opening: float = 1.0
    w_distance: float = 0.5
    min_distance: float = 0.5  # shorter moves are not worth a decision step
    nms_angle_deg: float = 45.0  # half-width of the angular suppression window
    max_candidates: int = MAX_CANDIDATES
    free_space: FreeSpaceConfig = field(default_factory=FreeSpaceConfig)


class DepthWaypointPredictor:
    """Waypoints from the depth views; every candidate is reachable by a straight move."""

    name = "depth"

    def __init__(self, config: DepthWaypointConfig | None = None, **overrides: object) -> None:
        base = config or DepthWaypointConfig()
        known = {f.name for f in fields(DepthWaypointConfig)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ConfigError(
                f"DepthWaypointPredictor: unknown option(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}"
            )
        base = replace(base, **overrides)  # type: ignore[arg-type]
        self.config = base
        self.max_candidates = base.max_candidates
        self._angles = np.arange(NUM_ANGLES) * ANGLE_BIN

    def free_space(self, panorama: Panorama) -> np.ndarray:
        """Free range per half-degree direction (CCW from the heading), metres."""
        return free_range_profile(
            panorama.depth, panorama.hfov_deg, panorama.max_depth, self.config.free_space
        )

    def reach(self, panorama: Panorama) -> np.ndarray:
        """Per heatmap angle (3-degree bins, CCW): the longest safe straight move, metres."""
        c = self.config
        free = self.free_space(panorama)
        reach = corridor_reach(
            free, self._angles, c.agent_radius + c.lateral_margin, c.margin_per_metre
        )
        return np.maximum(reach - c.stop_margin, 0.0)

    def heatmap(self, panorama: Panorama) -> np.ndarray:
        """Scores [120, 12], row a at ``a * 3`` degrees CCW, column j at ``(j + 1) * 0.25`` m.

        Zero where the move is not allowed.
        """
        c = self.config
        reach = self.reach(panorama)
        openness = np.minimum(reach, c.open_cap) / c.open_cap
        half = max(1, int(round(c.opening_window_deg / math.degrees(ANGLE_BIN))))
        neighbours = np.stack([np.roll(reach, s) for s in range(-half, half + 1) if s != 0], axis=0)
        # An opening is clearer than most of what lies beside it: compare with the median.
        contrast = np.minimum(reach, c.open_cap) - np.minimum(np.median(neighbours, 0), c.open_cap)
        opening = np.clip(contrast / 2.0, 0.0, 1.0)
        base = c.w_open * openness + c.w_opening * opening
        allowed = (DISTANCES[None, :] <= reach[:, None] + 1e-6) & (
            DISTANCES[None, :] >= c.min_distance - 1e-6
        )
        score = base[:, None] + c.w_distance * (DISTANCES[None, :] / DISTANCES[-1]) + 1e-3
        return np.where(allowed, score, 0.0)

    def predict(self, panorama: Panorama) -> list[Waypoint]:
        heat = self.heatmap(panorama)
        window = max(1, int(round(self.config.nms_angle_deg / math.degrees(ANGLE_BIN))))
        picks = nms_circular(heat, self.max_candidates, window, heat.shape[1])
        return [Waypoint(a * ANGLE_BIN, float(DISTANCES[d]), value) for a, d, value in picks]
