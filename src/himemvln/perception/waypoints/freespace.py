"""Polar free space from the 12 depth views: how far the floor is clear in each direction.

Every depth pixel is lifted to a floor-plane range and a height above the floor (pinhole with
a horizontal optical axis, square pixels, camera ``camera_height`` above the floor). A pixel is
an *obstacle* when its height lies between ``min_obstacle_height`` and ``max_obstacle_height``
(or below ``-min_obstacle_height``: a drop), *floor* when it lies lower. Per direction:

    free = min(nearest obstacle range, farthest floor seen)

so a direction is never called clear further than the floor was actually seen, and a low
obstacle in front of a visible floor still counts. Pixels at the sensor's max range are seen
free space, not obstacles; pixels with no reading (0) are ignored, except below the horizon
where the floor should have been hit short of the max range: there "no return" (0, or the max
reading) is a *drop* (an open edge of a scan, a stairwell) and blocks the direction short of
where the row below it meets the floor (a drop in the lowest row: short of that row's own
floor point; a direction where every column's lowest row is a drop is blocked at 0: the
edge is in the blind zone). Closed floors never show one. The cameras never see the
floor within ~1.25 m (the lowest row looks 45 degrees down), so a low obstacle whose top is
all they see there has its near edge estimated (:func:`_occluded_near`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from himemvln.core import CAMERA_HEIGHT, NUM_VIEWS, VIEW_SPACING

FINE_BINS = 720  # half a degree: 1.7 cm of arc at 2 m


@dataclass(frozen=True)
class FreeSpaceConfig:
    """How depth pixels become free space; the defaults were set on ``house-val`` and are not
    re-checked on ``house-train`` yet (issue #21)."""

    camera_height: float = CAMERA_HEIGHT
    min_obstacle_height: float = 0.1  # below this a point is floor (sensor noise, rugs)
    max_obstacle_height: float = 1.6  # above this nothing blocks the agent (it is 1.5 m tall)
    row_stride: int = 2  # use every 2nd image row: enough for 3-degree bins, half the cost
    occlusion_rows: int = 8  # sampled rows between the two that test for a flat surface
    flat_tolerance: float = 0.05  # metres of height difference that still count as flat
    occluded_fraction: float = 0.7  # 0: a hidden near edge may touch the agent; 1: ignore
    fine_bins: int = FINE_BINS
    no_return_drops: bool = True  # no return below the horizon is a drop (False: ignored)


@lru_cache(maxsize=8)
def _pixel_geometry(
    height: int, width: int, hfov_deg: float, row_stride: int, fine_bins: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per column: 1/cos(alpha) and the fine bin of each (view, column); per row: v / f."""
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    u = np.arange(width, dtype=np.float64) + 0.5 - width / 2.0  # positive to the right
    alpha_right = np.arctan(u / f)
    inv_cos = 1.0 / np.cos(alpha_right)
    rows = np.arange(0, height, row_stride, dtype=np.float64) + 0.5 - height / 2.0
    v_over_f = rows / f  # positive below the horizon
    # Column 0 is the LEFT of the image, so CCW angles grow towards column 0.
    angles = np.arange(NUM_VIEWS)[:, None] * VIEW_SPACING - alpha_right[None, :]
    bins = np.round(angles / (2 * math.pi / fine_bins)).astype(np.int64) % fine_bins
    return inv_cos, v_over_f, bins


def free_range_profile(
    depth: np.ndarray, hfov_deg: float, max_depth: float, config: FreeSpaceConfig
) -> np.ndarray:
    """Free range (m) per fine angle bin, bin b at ``b * 360 / fine_bins`` degrees CCW.

    ``depth`` is the panorama's z-depth [12, H, W]; a direction no pixel saw gets 0.
    """
    _, height, width = depth.shape
    inv_cos, v_over_f, bins = _pixel_geometry(
        height, width, float(hfov_deg), config.row_stride, config.fine_bins
    )
    # The numbers are those of the plain float64 formulas, with one float64 image (h) instead
    # of a dozen: those 3 MB temporaries, page-faulted in afresh every step, were most of the
    # time. z stays float32; it is promoted exactly wherever float64 matters.
    z = depth[:, :: config.row_stride, :]  # [12, R, W]
    m = config.min_obstacle_height
    valid = z > 0.0
    far = z >= np.float64(0.99 * max_depth)  # a float64 compare, as against float64 depths
    h = z * v_over_f[None, :, None]
    np.subtract(config.camera_height, h, out=h)
    near = valid & ~far
    obstacle = near & (((h > m) & (h < config.max_obstacle_height)) | (h < -m))
    # z-depth at which each row meets the floor (inf at and above the horizon)
    with np.errstate(divide="ignore"):
        floor_z = np.where(v_over_f > 0, config.camera_height / v_over_f, np.inf)
    drop = (~valid | far) & (floor_z < 0.99 * max_depth)[None, :, None]
    if not config.no_return_drops:
        drop[:] = False
    seen_free = valid & ~drop & (far | ((h <= m) & (h >= -m)))  # |h| <= m
    # A column's min/max of z * inv_cos is its min/max of z times inv_cos (> 0): rounding is
    # monotonic, so the range image itself is never needed.
    nearest = np.min(z, axis=1, where=obstacle, initial=np.inf) * inv_cos[None, :]
    hidden = _occluded_near(obstacle, h, z, inv_cos, v_over_f, config)
    obstacle_min = np.minimum(nearest, hidden)
    if drop.any():
        # the edge lies short of the floor point of the sampled row below the drop's (that row
        # saw floor, or would have); a drop in the lowest row bounds it by that row's own
        edge_z = np.append(floor_z[1:], floor_z[-1])
        drop_z = np.min(
            np.broadcast_to(edge_z[None, :, None], drop.shape), axis=1, where=drop, initial=np.inf
        )
        obstacle_min = np.minimum(obstacle_min, drop_z * inv_cos[None, :])
    obstacle_min = obstacle_min.ravel()
    floor_max = (np.max(z, axis=1, where=seen_free, initial=-np.inf) * inv_cos[None, :]).ravel()
    flat_bins = bins.ravel()
    obs = np.full(config.fine_bins, np.inf)
    np.minimum.at(obs, flat_bins, obstacle_min)
    seen = np.full(config.fine_bins, -np.inf)
    np.maximum.at(seen, flat_bins, floor_max)
    free = np.minimum(obs, np.where(np.isfinite(seen), seen, np.inf))
    if drop.any():  # every column's lowest row a drop: the edge is in the blind zone
        columns = np.zeros(config.fine_bins, np.int64)
        np.add.at(columns, flat_bins, 1)
        blind = np.zeros(config.fine_bins, np.int64)
        np.add.at(blind, flat_bins, drop[:, -1, :].ravel().astype(np.int64))
        free = np.where((columns > 0) & (blind == columns), 0.0, free)
    free = np.where(np.isfinite(free), free, 0.0)
    sampled = np.zeros(config.fine_bins, bool)
    sampled[flat_bins] = True
    return _fill_gaps(free, sampled)


def _occluded_near(
    obstacle: np.ndarray,
    h: np.ndarray,
    z: np.ndarray,
    inv_cos: np.ndarray,
    v_over_f: np.ndarray,
    config: FreeSpaceConfig,
) -> np.ndarray:
    """Per (view, column): where a low obstacle may reach, nearer than any pixel saw it.

    The lowest image row looks 45 degrees down, so the floor within ~1.25 m is never seen and
    a low obstacle there (a coffee table, a bathtub) shows only its top surface, from the
    range where the lowest ray meets it. A column whose bottom row and the row
    ``occlusion_rows`` above it both hit one horizontal surface (same height, z-depth growing
    as 1/v, where a vertical face keeps z constant) hides that surface's near edge: it is then
    put ``occluded_fraction`` of the way from the agent to the nearest pixel that saw it.
    """
    i, j = -1, -1 - config.occlusion_rows
    both = obstacle[:, i, :] & obstacle[:, j, :]
    same_height = np.abs(h[:, i, :] - h[:, j, :]) < config.flat_tolerance
    horizontal_ratio = v_over_f[i] / v_over_f[j]  # z_j / z_i for a horizontal surface
    z_i = z[:, i, :].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = z[:, j, :].astype(np.float64) / z_i
    horizontal = ratio > 0.5 * (1.0 + horizontal_ratio)
    near = z_i * inv_cos[None, :] * config.occluded_fraction
    return np.where(both & same_height & horizontal, near, np.inf)


def _fill_gaps(values: np.ndarray, sampled: np.ndarray) -> np.ndarray:
    """Give bins no column fell into (narrow images) the smaller of their sampled neighbours'
    values, going round the circle: conservative, never clearer than either side."""
    if sampled.all() or not sampled.any():
        return values
    n = values.size
    idx = np.arange(2 * n)
    marks = np.concatenate([sampled, sampled])
    prev = np.maximum.accumulate(np.where(marks, idx, -1))[n:] % n  # last sampled at/before
    nxt = np.minimum.accumulate(np.where(marks, idx, 2 * n)[::-1])[::-1][:n] % n  # first after
    filled = np.minimum(values[prev % n], values[nxt])
    return np.where(sampled, values, filled)


def corridor_reach(
    free: np.ndarray,
    query_angles: np.ndarray,
    clearance: float,
    clearance_per_metre: float = 0.0,
) -> np.ndarray:
    """How far a disc can slide straight along each query angle before touching anything.

    Every fine bin's free-range end is an obstacle point. The disc's radius grows with the
    point's range, ``clearance + clearance_per_metre * R``, because a bearing error of a
    fraction of a degree moves a far point sideways by more. A point at range R and angle
    offset delta blocks the corridor when its lateral offset ``R |sin delta|`` is under that
    radius c; the disc then stops ``sqrt(c^2 - lat^2)`` before the point's along-track
    distance ``R cos delta``. Points behind the agent never block. A point already inside the
    disc (the agent stands next to a wall) blocks every move that goes towards it at all,
    and no move that goes away from it. Along the query direction itself nothing is clear
    beyond what was seen.
    """
    n = free.shape[0]
    query_angles = np.ascontiguousarray(query_angles, dtype=np.float64)
    cos_delta, abs_sin_delta = _offset_trig(n, query_angles.tobytes())  # [Q, n]
    radius = clearance + clearance_per_metre * free  # [n]
    along = free[None, :] * cos_delta
    # |free * sin| exactly: a product's magnitude does not depend on the signs
    lateral = np.abs(free)[None, :] * abs_sin_delta
    blocks = (along > 1e-3) & (lateral < radius[None, :])
    # The stop distance only where a point blocks (about one pair in 13).
    q, p = np.nonzero(blocks)
    r = radius[p]
    stop = along[q, p] - np.sqrt(np.maximum(r**2 - lateral[q, p] ** 2, 0.0))
    stop = np.where(free[p] <= r, 0.0, stop)  # the point is inside the disc already
    reach = np.full(query_angles.shape[0], np.inf)
    np.minimum.at(reach, q, stop)
    own = np.round(query_angles / (2 * math.pi / n)).astype(np.int64) % n
    reach = np.minimum(reach, free[own] - clearance)
    return np.maximum(reach, 0.0)


@lru_cache(maxsize=8)
def _offset_trig(n: int, query: bytes) -> tuple[np.ndarray, np.ndarray]:
    """cos and |sin| of (fine bin angle - query angle), [Q, n]: the same every step for the
    predictor's fixed query angles, and the trigonometry was most of corridor_reach's time."""
    query_angles = np.frombuffer(query, dtype=np.float64)
    point_angles = np.arange(n) * (2 * math.pi / n)
    delta = point_angles[None, :] - query_angles[:, None]
    cos_delta, abs_sin_delta = np.cos(delta), np.abs(np.sin(delta))
    cos_delta.flags.writeable = abs_sin_delta.flags.writeable = False  # shared by every call
    return cos_delta, abs_sin_delta
