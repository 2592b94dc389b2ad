"""Candidate descriptions from geometry alone, for scenes without labels (a scan with no
annotation files, a robot without a tagger): what the depth says about each waypoint.

From the panorama's polar free space (:func:`~himemvln.perception.waypoints.freespace.
free_range_profile`) and the depth pixels of the candidate's direction:

- ``open floor N m``: how far the floor is clear along the candidate;
- ``doorway-like opening W m wide``: the direction is clear well past the candidate while
  the directions either side stop short of it (jambs); ``opening`` when wider than a door;
- ``wall N m left/right``: the nearest obstacle beside the path (lateral distance);
- ``stairs up`` / ``stairs down`` / ``drop-off``: floor rising in steps ahead, floor seen
  below the agent's, or no floor where there should be one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from himemvln.core import NO_LABEL, VIEW_SPACING, Panorama, Waypoint
from himemvln.perception.waypoints.freespace import FreeSpaceConfig, free_range_profile

DOOR_MAX_WIDTH = 1.4  # metres: a wider gap is an "opening", not doorway-like


@dataclass(frozen=True)
class GeometryDescriber:
    """Geometry facts per candidate (see the module doc); thresholds are physical sizes
    (a step 0.08-0.3 m high, a door up to 1.4 m wide), none tuned on a split."""

    free_space: FreeSpaceConfig = FreeSpaceConfig()
    jamb_ratio: float = 0.6  # beside a doorway the free range is under this share of its own
    side_deg: float = 100.0  # obstacles this far either side of the path count as walls
    wall_range: float = 2.5  # walls farther than this to the side are not mentioned
    step_min: float = 0.08
    step_max: float = 0.3

    def profile(self, panorama: Panorama) -> np.ndarray:
        return free_range_profile(
            panorama.depth, panorama.hfov_deg, panorama.max_depth, self.free_space
        )

    def facts(
        self, panorama: Panorama, waypoint: Waypoint, free: np.ndarray | None = None
    ) -> tuple[str, ...]:
        """Short phrases about one candidate, most telling first."""
        free = self.profile(panorama) if free is None else free
        n = free.shape[0]
        bin_rad = 2 * math.pi / n
        k = int(round(waypoint.angle / bin_rad)) % n
        ahead = float(free[k])
        out = [f"open floor {ahead:.1f} m"]
        opening = self._opening(free, k, waypoint.distance, bin_rad)
        if opening:
            out.append(opening)
        out.extend(self._walls(free, k, waypoint.distance, bin_rad))
        stairs = self._stairs(panorama, waypoint)
        if stairs:
            out.insert(0, stairs)
        return tuple(out)

    def _opening(self, free: np.ndarray, k: int, distance: float, bin_rad: float) -> str | None:
        """A gap: clear along k past the candidate, jambs nearer on both sides."""
        n = free.shape[0]
        own = float(free[k])
        if own < distance + 0.5:
            return None
        jamb = min(self.jamb_ratio * own, distance)  # jambs stand nearer than the target
        left = right = None
        for s in range(1, n // 4):
            if left is None and free[(k + s) % n] < jamb:
                left = s
            if right is None and free[(k - s) % n] < jamb:
                right = s
            if left is not None and right is not None:
                break
        if left is None or right is None:
            return None
        r_left, r_right = float(free[(k + left) % n]), float(free[(k - right) % n])
        # the jambs' positions in the plane: the gap is the distance between them
        a_l, a_r = left * bin_rad, -right * bin_rad
        width = math.hypot(
            r_left * math.cos(a_l) - r_right * math.cos(a_r),
            r_left * math.sin(a_l) - r_right * math.sin(a_r),
        )
        at = 0.5 * (r_left * math.cos(a_l) + r_right * math.cos(a_r))
        if width > 3.0 or at <= 0:
            return None
        kind = "doorway-like opening" if width <= DOOR_MAX_WIDTH else "opening"
        return f"{kind} {width:.1f} m wide {at:.1f} m ahead"

    def _walls(self, free: np.ndarray, k: int, distance: float, bin_rad: float) -> list[str]:
        """The nearest obstacle point beside the path (along-track within the move), per side."""
        n = free.shape[0]
        out = []
        first = max(1, int(round(math.radians(10.0) / bin_rad)))  # not the path's own end
        offsets = np.arange(first, int(round(math.radians(self.side_deg) / bin_rad)) + 1)
        delta = offsets * bin_rad
        for side, sign in (("left", 1), ("right", -1)):
            r = free[(k + sign * offsets) % n]
            along, lateral = r * np.cos(delta), r * np.abs(np.sin(delta))
            beside = (r > 0) & (along >= -0.2) & (along <= distance)
            if not beside.any():
                continue
            d = float(lateral[beside].min())
            if d <= self.wall_range:
                out.append(f"wall {d:.1f} m {side}")
        return out

    def _stairs(self, panorama: Panorama, waypoint: Waypoint) -> str | None:
        """Floor heights along the candidate's column of its view: steps up, floor below the
        agent's (steps down), or no return where the floor should be (a drop)."""
        view = waypoint.view_index()
        depth = panorama.depth[view]
        size = depth.shape[1]
        f = (size / 2.0) / math.tan(math.radians(panorama.hfov_deg) / 2.0)
        offset = math.remainder(waypoint.angle - view * VIEW_SPACING, 2 * math.pi)
        col = int(round(size / 2.0 - f * math.tan(offset)))
        cols = slice(max(col - 2, 0), min(col + 3, size))
        rows = np.arange(size // 2, size)
        v_over_f = (rows + 0.5 - size / 2.0) / f
        z = depth[rows, cols].astype(np.float64)
        h = self.free_space.camera_height - z * v_over_f[:, None]
        valid = z > 0
        floor_z = self.free_space.camera_height / v_over_f
        no_return = (~valid | (z >= 0.99 * panorama.max_depth)) & (
            floor_z < 0.99 * panorama.max_depth
        )[:, None]
        if no_return.mean() > 0.3:
            return "drop-off"
        hv = h[valid & (z < 0.99 * panorama.max_depth)]
        rng = z[valid & (z < 0.99 * panorama.max_depth)]
        if hv.size < 8:
            return None
        below = (hv < -self.step_min) & (hv > -1.5)
        if below.mean() > 0.3:
            return "stairs or a step down"
        # stairs (or a ramp) up: the surface ahead rises with range at 20-45 degrees over a metre
        up = (hv > 0.05) & (hv < 1.5)
        if up.sum() >= 8 and hv[up].min() < self.step_max:
            r, y = rng[up] / np.sqrt(1.0 + v_over_f.mean() ** 2), hv[up]
            if float(r.max() - r.min()) >= 1.0:
                slope, intercept = np.polyfit(r, y, 1)
                resid = float(np.std(y - (slope * r + intercept)))
                if 0.35 <= slope <= 1.0 and resid < 0.12:
                    return "stairs up"
        return None


def has_labels(panorama: Panorama) -> bool:
    """Whether the panorama names anything (a label other than ``NO_LABEL``)."""
    return any(label.category.lower() != NO_LABEL for label in panorama.labels.values())


__all__ = ["DOOR_MAX_WIDTH", "GeometryDescriber", "has_labels"]
