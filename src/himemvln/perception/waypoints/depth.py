"""The embedded waypoint predictor: candidates from depth geometry alone, no weights.

It scores the CWP grid (120 angles x 12 distances) from the panorama's free space: a bin is
allowed only if a straight move of that length keeps the agent's disc clear (see
:func:`~himemvln.perception.waypoints.freespace.corridor_reach`), and among allowed bins it
prefers open directions, openings (a direction much clearer than its neighbours: a doorway,
the continuation of a corridor) and longer moves. NMS with a wide angular window then spreads
the K picks over distinct directions, because a navigator needs choices, not five variants of
the same one: each pick is the direction whose neighbourhood (30 degrees either side) holds
the most not-yet-covered open space, plus its heatmap score (and, optionally, a bonus for
lying ahead: ``forward_bonus``).

When the caller says where the agent came from (``came_from``; after a move the agent faces
the way it moved, so the way back is behind it), the directions within ``back_deg`` of the
way back are worth less to cover (``back_weight``, 0 by default): gt routes never turn back after
the start, yet spread evenly 1.7 of the 5 picks went there. The last pick goes back only if no
other did (``keep_back``), so turning round stays possible. At the start the heading says
nothing about the route (a third of the ``house-val`` routes begin behind the agent), so with
``came_from=None`` the picks spread evenly all round.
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

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DepthWaypointConfig:
    """Knobs of :class:`DepthWaypointPredictor`. The geometry and heatmap constants were set on
    ``house-val`` (issue #21: not re-chosen on ``house-train`` yet); back_weight = 0 was chosen on
    house-val SR (36 -> 41 %) although house-train went the other way (first 60: SR 40 -> 38 %,
    SPL 23.1 -> 19.2 %) and gains reference recall on both (train .850 -> .879); forward_bonus
    = 0 from house-val (100 episodes: 0.75 gave SR 33 -> 27 %)."""

    agent_radius: float = 0.18  # the house env's agent (VLN-CE's is 0.1: smaller is safe)
    lateral_margin: float = 0.0  # extra side clearance at the agent
    margin_per_metre: float = 0.01  # bearing error (about half a degree) grows with range
    stop_margin: float = 0.1  # stop this far before the first contact along the move
    open_cap: float = 5.0  # ranges beyond this count as fully open
    opening_window_deg: float = 30.0  # neighbours compared for the opening bonus
    w_open: float = 1.0
    w_opening: float = 1.0
    w_distance: float = 0.5
    min_distance: float = 0.25  # one step: a cramped direction (a door frame) still counts
    cover_deg: float = 30.0  # a candidate stands for the directions within this of it
    weight_cap: float = 3.0  # free range (m) beyond which a direction is fully worth covering
    weight_spread_deg: float = 15.0  # a direction is worth what its clearest neighbour is
    w_heat: float = 0.25  # weight of the heatmap score against the coverage gain
    min_separation_deg: float = 15.0  # no two candidates closer than this
    back_deg: float = 60.0  # directions within this of the way the agent came are "back"
    back_weight: float = 0.0  # worth of the way back (1: even); see the class docstring
    keep_back: bool = True  # with back_weight < 1 the last pick still goes back when none did
    forward_bonus: float = 0.0  # w*cos(angle)**power bonus ahead; see the class docstring
    forward_power: float = 0.5
    max_candidates: int = MAX_CANDIDATES
    free_space: FreeSpaceConfig = field(default_factory=FreeSpaceConfig)


@dataclass(frozen=True, eq=False)
class DepthAnalysis:
    """The intermediate maps of one prediction, for inspection and plots."""

    free: np.ndarray  # [720] free range per half degree, CCW from the heading
    reach: np.ndarray  # [120] safe straight-move length per heatmap angle
    heat: np.ndarray  # [120, 12] scores, 0 where the move is not allowed
    weights: np.ndarray  # [120] how much each direction is worth covering


class DepthWaypointPredictor:
    """Waypoints from the depth views: each is a straight move the depth shows clear for the
    agent's disc (up to what the cameras cannot see: the floor within ~1.25 m, where a low
    obstacle's near edge is estimated, see :class:`FreeSpaceConfig`)."""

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
        # The same every step: the bonus of each heatmap direction for lying ahead.
        self._ahead = (
            base.forward_bonus * np.clip(np.cos(self._angles), 0.0, 1.0) ** base.forward_power
        )

    def free_space(self, panorama: Panorama) -> np.ndarray:
        """Free range per half-degree direction (CCW from the heading), metres."""
        return free_range_profile(
            panorama.depth, panorama.hfov_deg, panorama.max_depth, self.config.free_space
        )

    def _reach(self, free: np.ndarray) -> np.ndarray:
        c = self.config
        reach = corridor_reach(
            free, self._angles, c.agent_radius + c.lateral_margin, c.margin_per_metre
        )
        return np.maximum(reach - c.stop_margin, 0.0)

    def reach(self, panorama: Panorama) -> np.ndarray:
        """Per heatmap angle (3-degree bins, CCW): the longest safe straight move, metres."""
        return self._reach(self.free_space(panorama))

    def _heat(self, reach: np.ndarray) -> np.ndarray:
        c = self.config
        openness = np.minimum(reach, c.open_cap) / c.open_cap
        half = _bins(c.opening_window_deg)
        neighbours = np.stack([np.roll(reach, s) for s in range(-half, half + 1) if s != 0])
        # An opening is clearer than most of what lies beside it: compare with the median.
        contrast = np.minimum(reach, c.open_cap) - np.minimum(np.median(neighbours, 0), c.open_cap)
        opening = np.clip(contrast / 2.0, 0.0, 1.0)
        base = c.w_open * openness + c.w_opening * opening
        allowed = (DISTANCES[None, :] <= reach[:, None] + 1e-6) & (
            DISTANCES[None, :] >= c.min_distance - 1e-6
        )
        score = base[:, None] + c.w_distance * (DISTANCES[None, :] / DISTANCES[-1]) + 1e-3
        return np.where(allowed, score, 0.0)

    def _weights(self, free: np.ndarray) -> np.ndarray:
        """Worth of covering each heatmap direction: how far one could see there, taking the
        clearest direction within ``weight_spread_deg`` (a path that grazes a door frame heads
        for the frame's edge, whose own range is short)."""
        c = self.config
        per_bin = free.reshape(NUM_ANGLES, -1).max(axis=1)
        w = np.minimum(per_bin, c.weight_cap) / c.weight_cap
        spread = _bins(c.weight_spread_deg)
        return np.max([np.roll(w, s) for s in range(-spread, spread + 1)], axis=0)

    def analyse(self, panorama: Panorama) -> DepthAnalysis:
        free = self.free_space(panorama)
        reach = self._reach(free)
        return DepthAnalysis(free, reach, self._heat(reach), self._weights(free))

    def heatmap(self, panorama: Panorama) -> np.ndarray:
        """Scores [120, 12], row a at ``a * 3`` degrees CCW, column j at ``(j + 1) * 0.25`` m.

        Zero where the move is not allowed.
        """
        return self.analyse(panorama).heat

    def _back(self, came_from: float | None) -> np.ndarray:
        """Per heatmap angle: does it lie within ``back_deg`` of the way back?"""
        if came_from is None:
            return np.zeros(NUM_ANGLES, bool)
        off = np.abs(np.angle(np.exp(1j * (self._angles - came_from))))
        # Rounded, so that a direction exactly back_deg off the way back is not "back".
        return np.round(np.degrees(off), 6) < self.config.back_deg

    def predict(self, panorama: Panorama, came_from: float | None = None) -> list[Waypoint]:
        """Greedy coverage: each pick maximises the not-yet-covered worth of the directions
        within ``cover_deg`` of it plus its heatmap score, at its best distance.

        ``came_from``: the way back (radians CCW from the heading), None where unknown.
        """
        a = self.analyse(panorama)
        c = self.config
        best_d = a.heat.argmax(axis=1)
        best = a.heat.max(axis=1)
        heat_norm = best / max(float(best.max()), 1e-9)
        cover = np.arange(-_bins(c.cover_deg), _bins(c.cover_deg) + 1)
        sep = np.arange(-_bins(c.min_separation_deg), _bins(c.min_separation_deg) + 1)
        uncovered = np.ones(NUM_ANGLES)
        open_mask = best > 0.0
        window = (np.arange(NUM_ANGLES)[:, None] + cover[None, :]) % NUM_ANGLES  # [120, C]
        base = c.w_heat * heat_norm + self._ahead  # what a pick scores besides its coverage
        back = self._back(came_from)
        worth = np.where(back, a.weights * c.back_weight, a.weights)
        picks: list[Waypoint] = []
        any_back = False
        for n in range(self.max_candidates):
            allowed, value = open_mask, worth
            if (
                c.keep_back
                and c.back_weight < 1.0
                and not any_back
                and n == self.max_candidates - 1
            ):
                if (open_mask & back).any():
                    # The way back, valued as if back were worth as much as the rest: at the
                    # reduced worth, the edge of the sector (whose window reaches out) won.
                    allowed, value = open_mask & back, a.weights
            if not allowed.any():
                break
            gain = np.where(
                allowed, (value[window] * uncovered[window]).mean(axis=1) + base, -np.inf
            )
            k = int(np.argmax(gain))
            # The score is the gain at the reduced worth, so scores fall in pick order.
            score = float((worth[window[k]] * uncovered[window[k]]).mean() + base[k])
            picks.append(Waypoint(k * ANGLE_BIN, float(DISTANCES[best_d[k]]), score))
            any_back = any_back or bool(back[k])
            uncovered[window[k]] = 0.0
            open_mask[(k + sep) % NUM_ANGLES] = False
        return picks


def _bins(degrees: float) -> int:
    return max(1, int(round(degrees / math.degrees(ANGLE_BIN))))
