"""Distances and left/ahead/right relations from depth: the embedded stand-in for SpatialBot.

Given a view's depth and where something is in that view (a pixel mask, or a coarse third of
the image when a VLM only says "on the left"), it reports the floor-plane range to it (median
over its pixels, so a few background pixels at a mask's edge do not move it) and its bearing,
worded relative to the view's centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RELATIONS = ("left", "ahead", "right")


@dataclass(frozen=True)
class SpatialFact:
    """Where something is in a view: range (m) on the floor plane, bearing (radians CCW from
    the view's centre), and the bearing as a word."""

    distance: float | None
    bearing: float
    relation: str


def _resample_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of a boolean mask to the depth image's size."""
    if mask.shape == shape:
        return mask
    rows = (np.arange(shape[0]) * mask.shape[0] // shape[0]).astype(np.int64)
    cols = (np.arange(shape[1]) * mask.shape[1] // shape[1]).astype(np.int64)
    return mask[np.ix_(rows, cols)]


class SpatialDescriber:
    """Turns (depth view, region) into a :class:`SpatialFact`.

    ``ahead_half_angle_deg``: bearings within this of the centre are "ahead" (15 degrees:
    half the spacing of the panorama's views, so "ahead" never leaks into the next view).
    """

    def __init__(self, ahead_half_angle_deg: float = 15.0) -> None:
        self.ahead_half_angle = math.radians(ahead_half_angle_deg)

    def relation(self, bearing: float) -> str:
        if bearing > self.ahead_half_angle:
            return "left"
        if bearing < -self.ahead_half_angle:
            return "right"
        return "ahead"

    @staticmethod
    def column_bearing(column: float, width: int, hfov_deg: float) -> float:
        """CCW bearing of an image column (0 = left edge) from the view's centre."""
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return -math.atan((column + 0.5 - width / 2.0) / f)

    def locate(self, depth: np.ndarray, mask: np.ndarray, hfov_deg: float) -> SpatialFact:
        """Range and bearing of the pixels in ``mask`` (any resolution) of a depth view."""
        h, w = depth.shape
        m = _resample_mask(mask.astype(bool), (h, w))
        rows, cols = np.nonzero(m)
        if cols.size == 0:
            # The mask vanished at depth resolution (a sliver): fall back to its own centroid.
            mr, mc = np.nonzero(mask)
            if mc.size == 0:
                raise ValueError("SpatialDescriber.locate: empty mask")
            col = float(np.median(mc)) * w / mask.shape[1]
            bearing = self.column_bearing(col, w, hfov_deg)
            return SpatialFact(None, bearing, self.relation(bearing))
        bearing = self.column_bearing(float(np.median(cols)), w, hfov_deg)
        return SpatialFact(self._median_range(depth, rows, cols, hfov_deg), bearing,
                           self.relation(bearing))  # fmt: skip

    def locate_region(self, depth: np.ndarray, relation: str, hfov_deg: float) -> SpatialFact:
        """Range to whatever fills the centre rows of the left, middle or right third."""
        if relation not in RELATIONS:
            raise ValueError(f"relation {relation!r}: use one of {RELATIONS}")
        h, w = depth.shape
        third = RELATIONS.index(relation)
        c0, c1 = third * w // 3, (third + 1) * w // 3
        r0, r1 = h // 3, 2 * h // 3  # around the horizon: objects, not floor or ceiling
        rows, cols = np.mgrid[r0:r1, c0:c1]
        bearing = self.column_bearing((c0 + c1 - 1) / 2.0, w, hfov_deg)
        return SpatialFact(self._median_range(depth, rows.ravel(), cols.ravel(), hfov_deg),
                           bearing, relation)  # fmt: skip

    @staticmethod
    def _median_range(
        depth: np.ndarray, rows: np.ndarray, cols: np.ndarray, hfov_deg: float
    ) -> float | None:
        z = depth[rows, cols].astype(np.float64)
        ok = z > 0
        if not ok.any():
            return None
        w = depth.shape[1]
        f = (w / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        inv_cos = np.sqrt(1.0 + ((cols[ok] + 0.5 - w / 2.0) / f) ** 2)
        return float(np.median(z[ok] * inv_cos))
