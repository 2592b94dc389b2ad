"""A tiny analytic renderer of 2-D floor plans into panoramas, for tests and benchmarks.

Perception may not import the house simulator (layers point downward), yet its tests need
depth, RGB and instance ids whose geometry is known exactly. A scene here is a set of vertical
segments (walls to the ceiling, furniture sides of some height) on a flat floor; each pixel's
ray hits the nearest segment whose height range it crosses at that range, else the floor or
the ceiling. Same camera conventions as ARCHITECTURE.md: view k looks at ``heading + k*30deg``,
column 0 is the left of the image, depth is z-depth in metres.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from himemvln.core import (
    CAMERA_HEIGHT,
    HFOV_DEG,
    MAX_DEPTH,
    NUM_VIEWS,
    VIEW_SPACING,
    ObjectLabel,
    Panorama,
    forward_vector,
)

FLOOR_ID = 1
CEILING_ID = 2
CEILING_HEIGHT = 2.6


@dataclass(frozen=True)
class Segment:
    """A vertical face from the floor up to ``top`` metres between two floor points (x, z)."""

    start: tuple[float, float]
    end: tuple[float, float]
    top: float
    instance: int


@dataclass(frozen=True)
class FloorRegion:
    """An axis-aligned patch of floor with its own instance id (a room's floor)."""

    x0: float
    z0: float
    x1: float
    z1: float
    instance: int


@dataclass(frozen=True)
class Top:
    """The horizontal top face of a box: an axis-aligned rectangle at ``height``."""

    x0: float
    z0: float
    x1: float
    z1: float
    height: float
    instance: int


@dataclass(frozen=True)
class Scene:
    segments: tuple[Segment, ...]
    labels: Mapping[int, ObjectLabel] = field(default_factory=dict)
    floors: tuple[FloorRegion, ...] = ()
    ceiling_height: float = CEILING_HEIGHT
    tops: tuple[Top, ...] = ()


def box(x0: float, z0: float, x1: float, z1: float, top: float, instance: int) -> list[Segment]:
    """The four sides of an axis-aligned box (furniture); add :func:`box_top` for its lid."""
    corners = [(x0, z0), (x1, z0), (x1, z1), (x0, z1)]
    return [Segment(corners[i], corners[(i + 1) % 4], top, instance) for i in range(4)]


def box_top(x0: float, z0: float, x1: float, z1: float, top: float, instance: int) -> Top:
    return Top(min(x0, x1), min(z0, z1), max(x0, x1), max(z0, z1), top, instance)


def wall_with_gaps(
    start: tuple[float, float],
    end: tuple[float, float],
    instance: int,
    gaps: Sequence[tuple[float, float]] = (),
    top: float = CEILING_HEIGHT,
) -> list[Segment]:
    """A straight wall from ``start`` to ``end`` with door gaps given as (centre, width) metres
    measured from ``start`` along the wall."""
    (x0, z0), (x1, z1) = start, end
    length = math.hypot(x1 - x0, z1 - z0)
    ux, uz = (x1 - x0) / length, (z1 - z0) / length
    cuts = sorted((c - w / 2.0, c + w / 2.0) for c, w in gaps)
    pieces, pos = [], 0.0
    for lo, hi in cuts:
        if lo > pos:
            pieces.append((pos, lo))
        pos = max(pos, hi)
    if pos < length:
        pieces.append((pos, length))
    return [
        Segment((x0 + ux * a, z0 + uz * a), (x0 + ux * b, z0 + uz * b), top, instance)
        for a, b in pieces
    ]


def _ray_hits(origin: np.ndarray, dirs: np.ndarray, scene: Scene) -> tuple[np.ndarray, ...]:
    """Ranges [C, N] along unit floor directions to every segment (inf when missed)."""
    p0 = np.array([s.start for s in scene.segments], dtype=np.float64)
    p1 = np.array([s.end for s in scene.segments], dtype=np.float64)
    e = p1 - p0
    w = p0 - origin[None, :]
    denom = dirs[:, None, 0] * e[None, :, 1] - dirs[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[None, :, 0] * e[None, :, 1] - w[None, :, 1] * e[None, :, 0]) / denom
        s = (w[None, :, 0] * dirs[:, None, 1] - w[None, :, 1] * dirs[:, None, 0]) / denom
    ok = (np.abs(denom) > 1e-12) & (t > 1e-9) & (s >= -1e-9) & (s <= 1 + 1e-9)
    tops = np.array([s.top for s in scene.segments])
    ids = np.array([s.instance for s in scene.segments], dtype=np.int32)
    return np.where(ok, t, np.inf), tops, ids


def _render_view(
    scene: Scene,
    origin: np.ndarray,
    view_angle: float,
    size: int,
    hfov_deg: float,
    camera_height: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal range to the hit [size, size] and the instance id hit, for one view."""
    f = (size / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    u = np.arange(size) + 0.5 - size / 2.0
    alpha = np.arctan(u / f)  # to the right
    dirs = np.array([forward_vector(view_angle - a) for a in alpha])
    ranges, tops, ids = _ray_hits(origin, dirs, scene)  # [C, N]
    v = (np.arange(size) + 0.5 - size / 2.0) / f  # below the horizon
    slope = v[:, None] * np.cos(alpha)[None, :]  # height drop per metre of horizontal range
    heights = camera_height - ranges[None, :, :] * slope[:, :, None]  # [R, C, N]
    hit = (heights >= 0.0) & (heights <= tops[None, None, :])
    cand = np.where(hit, ranges[None, :, :], np.inf)
    nearest = cand.argmin(axis=2)
    rng = np.take_along_axis(cand, nearest[..., None], axis=2)[..., 0]
    inst = ids[nearest]
    with np.errstate(divide="ignore"):
        floor = np.where(slope > 0, camera_height / slope, np.inf)
        ceiling = np.where(slope < 0, (camera_height - scene.ceiling_height) / slope, np.inf)
    for top in scene.tops:
        rng, inst = _hit_top(top, origin, dirs, slope, camera_height, rng, inst)
    inst = np.where(floor < rng, _floor_ids(scene, origin, dirs, floor), inst)
    rng = np.minimum(rng, floor)
    inst = np.where(ceiling < rng, CEILING_ID, inst)
    rng = np.minimum(rng, ceiling)
    return rng * np.cos(alpha)[None, :], inst.astype(np.int32)


def _hit_top(
    top: Top,
    origin: np.ndarray,
    dirs: np.ndarray,
    slope: np.ndarray,
    camera_height: float,
    rng: np.ndarray,
    inst: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Where a descending ray meets the top face before anything else, it hits the top."""
    with np.errstate(divide="ignore"):
        r = np.where(slope > 0, (camera_height - top.height) / slope, np.inf)
    finite = np.isfinite(r)
    x = origin[0] + dirs[None, :, 0] * np.where(finite, r, 0.0)
    z = origin[1] + dirs[None, :, 1] * np.where(finite, r, 0.0)
    inside = finite & (x >= top.x0) & (x <= top.x1) & (z >= top.z0) & (z <= top.z1) & (r < rng)
    return np.where(inside, r, rng), np.where(inside, top.instance, inst)


def _floor_ids(scene: Scene, origin: np.ndarray, dirs: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """Instance id of the floor patch under each pixel's floor hit point."""
    ids = np.full(floor.shape, FLOOR_ID, np.int32)
    finite = np.isfinite(floor)
    x = origin[0] + dirs[None, :, 0] * np.where(finite, floor, 0.0)
    z = origin[1] + dirs[None, :, 1] * np.where(finite, floor, 0.0)
    for region in scene.floors:
        inside = finite & (x >= region.x0) & (x <= region.x1) & (z >= region.z0) & (z <= region.z1)
        ids = np.where(inside & (ids == FLOOR_ID), region.instance, ids)
    return ids


def instance_color(instance: int) -> np.ndarray:
    """A fixed colour per instance id, so RGB differs between objects deterministically."""
    h = zlib.crc32(str(instance).encode())
    return np.array([(h >> 16) & 255, (h >> 8) & 255, h & 255], dtype=np.float64)


def render_panorama(
    scene: Scene,
    position: tuple[float, float],
    heading: float,
    *,
    depth_size: int = 64,
    rgb_size: int = 64,
    hfov_deg: float = HFOV_DEG,
    camera_height: float = CAMERA_HEIGHT,
    max_depth: float = MAX_DEPTH,
) -> Panorama:
    """Render the 12 views at floor position (x, z) and heading (radians CCW)."""
    origin = np.array(position, dtype=np.float64)
    depth = np.zeros((NUM_VIEWS, depth_size, depth_size), np.float32)
    semantic = np.zeros((NUM_VIEWS, depth_size, depth_size), np.int32)
    rgb = np.zeros((NUM_VIEWS, rgb_size, rgb_size, 3), np.uint8)
    ids = sorted(
        {s.instance for s in scene.segments}
        | {r.instance for r in scene.floors}
        | {FLOOR_ID, CEILING_ID}
    )
    palette = {i: instance_color(i) for i in ids}
    for k in range(NUM_VIEWS):
        angle = heading + k * VIEW_SPACING
        z, inst = _render_view(scene, origin, angle, depth_size, hfov_deg, camera_height)
        depth[k] = np.minimum(z, max_depth).astype(np.float32)
        semantic[k] = inst
        zc, ic = (
            (z, inst)
            if rgb_size == depth_size
            else _render_view(scene, origin, angle, rgb_size, hfov_deg, camera_height)
        )
        shade = 1.0 / (1.0 + 0.08 * np.minimum(zc, max_depth))
        colors = np.stack([palette[int(i)] for i in ic.ravel()]).reshape(*ic.shape, 3)
        rgb[k] = np.clip(colors * shade[..., None], 0, 255).astype(np.uint8)
    labels = dict(scene.labels)
    labels.setdefault(FLOOR_ID, ObjectLabel("floor"))
    labels.setdefault(CEILING_ID, ObjectLabel("ceiling"))
    return Panorama(
        rgb=rgb,
        depth=depth,
        semantic=semantic,
        labels=labels,
        hfov_deg=hfov_deg,
        max_depth=max_depth,
    )


def demo_scene() -> Scene:
    """Two rooms joined by a doorway: a kitchen (fridge, counter) and a living room (sofa,
    tv, plant). The agent typically stands at (0, 0) in the kitchen, the door is 2 m ahead."""
    segs: list[Segment] = []
    # Kitchen: x in [-2, 2], z in [-2, 2]; living room: x in [-3, 3], z in [-7, -2].
    segs += wall_with_gaps((-2.0, -2.0), (2.0, -2.0), 10, gaps=[(2.0, 1.0)])  # shared wall
    segs += wall_with_gaps((2.0, -2.0), (2.0, 2.0), 11)
    segs += wall_with_gaps((2.0, 2.0), (-2.0, 2.0), 12)
    segs += wall_with_gaps((-2.0, 2.0), (-2.0, -2.0), 13)
    segs += wall_with_gaps((-3.0, -7.0), (3.0, -7.0), 14)
    segs += wall_with_gaps((3.0, -7.0), (3.0, -2.0), 15)
    segs += wall_with_gaps((-3.0, -2.0), (-3.0, -7.0), 16)
    segs += wall_with_gaps((-3.0, -2.0), (-2.0, -2.0), 17)
    segs += wall_with_gaps((2.0, -2.0), (3.0, -2.0), 18)
    segs += box(-1.9, -1.9, -1.2, -1.3, 1.8, 20)  # fridge, front-left corner
    segs += box(1.3, -1.0, 1.9, 1.0, 0.9, 21)  # counter along the right wall
    segs += box(-2.5, -6.9, -0.5, -6.0, 0.8, 22)  # sofa
    segs += box(1.0, -6.95, 2.0, -6.8, 1.2, 23)  # tv
    segs += box(2.4, -3.0, 2.8, -2.6, 1.0, 24)  # plant
    labels = {
        10: ObjectLabel("wall", "kitchen"),
        11: ObjectLabel("wall", "kitchen"),
        12: ObjectLabel("wall", "kitchen"),
        13: ObjectLabel("wall", "kitchen"),
        14: ObjectLabel("wall", "living room"),
        15: ObjectLabel("wall", "living room"),
        16: ObjectLabel("wall", "living room"),
        17: ObjectLabel("wall", "living room"),
        18: ObjectLabel("wall", "living room"),
        20: ObjectLabel("fridge", "kitchen", 20),
        21: ObjectLabel("counter", "kitchen", 21),
        22: ObjectLabel("sofa", "living room", 22),
        23: ObjectLabel("tv", "living room", 23),
        24: ObjectLabel("plant", "living room", 24),
        30: ObjectLabel("floor", "kitchen"),
        31: ObjectLabel("floor", "living room"),
        FLOOR_ID: ObjectLabel("floor"),
        CEILING_ID: ObjectLabel("ceiling"),
    }
    floors = (FloorRegion(-2.0, -2.0, 2.0, 2.0, 30), FloorRegion(-3.0, -7.0, 3.0, -2.0, 31))
    tops = (box_top(1.3, -1.0, 1.9, 1.0, 0.9, 21), box_top(-2.5, -6.9, -0.5, -6.0, 0.8, 22))
    return Scene(tuple(segs), labels, floors, tops=tops)
