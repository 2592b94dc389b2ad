"""A navigable floor as a boolean grid: geodesic fields, shortest paths, and walking on it.

Shared by the environments that compute their own navigable space (the mesh scenes, whose
mask comes from ray-cast floor heights, and the house world, whose mask comes from its spec):
a :class:`NavigableGrid` is built from a :class:`GridFrame` (origin, cell size, shape) and a
boolean mask of navigable cells, optionally with a floor height per cell.

Array layout: ``grid[row, col]`` with row along +z and col along +x; cell (row, col) has its
centre at ``origin + ((col + 0.5) * cell, (row + 0.5) * cell)``. Points are (x, z) floor
coordinates or (x, y, z) positions (y ignored). Connectivity is 4-neighbour, as the
fast-marching stencil.

Geodesic fields come from fast marching (``scikit-fmm``) over the navigable cells, cached per
goal. Where the floor is not level (stairs, ramps) the marching runs at speed
``1 / sqrt(1 + |grad h|^2)`` over a smoothed height map, so the field measures the length
of the walk along the floor, as a navmesh path does (a flight of stairs counts as its ramp).

:func:`walk` is the motion model: forward sub-steps checked on the grid, sliding along
obstacles by the axis projections of a blocked step.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy import ndimage

from himemvln.core import Episode, forward_vector
from himemvln.errors import EnvError

Point = Sequence[float]
Rect = tuple[float, float, float, float]  # x0, z0, x1, z1


class _Random(Protocol):
    def random(self) -> float: ...


def xz(p: Point) -> tuple[float, float]:
    """(x, z) of an (x, z) or (x, y, z) point."""
    if len(p) == 2:
        return (float(p[0]), float(p[1]))
    if len(p) == 3:
        return (float(p[0]), float(p[2]))
    raise ValueError(f"expected an (x, z) or (x, y, z) point, got {tuple(p)!r}")


def path_length(path: Iterable[Point]) -> float:
    """Euclidean length of a polyline on the floor plane."""
    pts = [xz(p) for p in path]
    return float(sum(math.dist(a, b) for a, b in zip(pts[:-1], pts[1:], strict=True)))


@dataclass(frozen=True)
class GridFrame:
    """Where the grid lies: the world (x, z) of the corner of cell (0, 0), cell size, shape."""

    origin: tuple[float, float]
    cell: float
    shape: tuple[int, int]  # rows (z), cols (x)

    @classmethod
    def around(cls, bounds: Rect, cell: float, margin: float = 0.25) -> GridFrame:
        x0, z0, x1, z1 = bounds
        ox, oz = x0 - margin, z0 - margin
        cols = int(math.ceil((x1 - x0 + 2 * margin) / cell))
        rows = int(math.ceil((z1 - z0 + 2 * margin) / cell))
        return cls((ox, oz), cell, (rows, cols))

    def to_cell(self, p: Point) -> tuple[int, int]:
        """(row, col) of the cell containing the point (may be outside the grid)."""
        x, z = xz(p)
        return (
            int(math.floor((z - self.origin[1]) / self.cell)),
            int(math.floor((x - self.origin[0]) / self.cell)),
        )

    def to_world(self, row: int, col: int) -> tuple[float, float]:
        """(x, z) of a cell centre."""
        return (self.origin[0] + (col + 0.5) * self.cell, self.origin[1] + (row + 0.5) * self.cell)

    def inside(self, row: int, col: int) -> bool:
        return 0 <= row < self.shape[0] and 0 <= col < self.shape[1]

    def cells_covering(self, rect: Rect) -> tuple[slice, slice]:
        """Every cell that overlaps the rectangle's interior (conservative, for obstacles)."""
        x0, z0, x1, z1 = rect
        c0 = max(int(math.floor((x0 - self.origin[0]) / self.cell + 1e-9)), 0)
        c1 = min(int(math.ceil((x1 - self.origin[0]) / self.cell - 1e-9)), self.shape[1])
        r0 = max(int(math.floor((z0 - self.origin[1]) / self.cell + 1e-9)), 0)
        r1 = min(int(math.ceil((z1 - self.origin[1]) / self.cell - 1e-9)), self.shape[0])
        return (slice(r0, max(r1, r0)), slice(c0, max(c1, c0)))

    def cells_centred_in(self, rect: Rect) -> tuple[slice, slice]:
        """Cells whose centre lies in the rectangle (for areas such as a floor)."""
        x0, z0, x1, z1 = rect
        c0 = max(int(math.ceil((x0 - self.origin[0]) / self.cell - 0.5 - 1e-9)), 0)
        c1 = min(int(math.floor((x1 - self.origin[0]) / self.cell - 0.5 + 1e-9)) + 1, self.shape[1])
        r0 = max(int(math.ceil((z0 - self.origin[1]) / self.cell - 0.5 - 1e-9)), 0)
        r1 = min(int(math.floor((z1 - self.origin[1]) / self.cell - 0.5 + 1e-9)) + 1, self.shape[0])
        return (slice(r0, max(r1, r0)), slice(c0, max(c1, c0)))

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World x and z of every cell centre, each [rows, cols]."""
        xs = self.origin[0] + (np.arange(self.shape[1]) + 0.5) * self.cell
        zs = self.origin[1] + (np.arange(self.shape[0]) + 0.5) * self.cell
        return np.meshgrid(xs, zs)


def erode(free: np.ndarray, radius: float, cell: float) -> np.ndarray:
    """Cells whose centre is more than ``radius`` from every occupied cell centre."""
    return ndimage.distance_transform_edt(free) * cell > radius


def components(navigable: np.ndarray) -> tuple[np.ndarray, int]:
    """4-connected components of the navigable cells: (labels with 0 = none, count)."""
    labels, n = ndimage.label(navigable)
    return labels.astype(np.int32), int(n)


def slope_speed(
    heights: np.ndarray, mask: np.ndarray, cell: float, smooth: float = 0.3
) -> np.ndarray | None:
    """Marching speed ``1 / sqrt(1 + |grad h|^2)`` over the masked height map, or None when
    the floor is level everywhere (then the field is the plain distance).

    Heights are smoothed over ``smooth`` metres (a masked Gaussian) first, so a stair's risers
    and treads read as its ramp, as a navmesh sees them.
    """
    h = np.where(mask, heights, 0.0).astype(np.float64)
    if not mask.any() or float(np.ptp(h[mask])) < 1e-3:
        return None
    sigma = max(smooth / cell / 2.0, 0.5)
    w = ndimage.gaussian_filter(mask.astype(np.float64), sigma)
    hs = ndimage.gaussian_filter(h, sigma) / np.maximum(w, 1e-9)
    gz, gx = np.gradient(hs, cell)
    speed = 1.0 / np.sqrt(1.0 + gx * gx + gz * gz)
    return np.where(mask, speed, 1.0)


def _axis_gradient(d: np.ndarray, axis: int, cell: float) -> np.ndarray:
    """Derivative along one axis: central where both neighbours are reachable, one-sided next
    to obstacles, 0 where neither is."""
    lo = np.roll(d, 1, axis=axis)
    hi = np.roll(d, -1, axis=axis)
    edge: list[slice | int] = [slice(None), slice(None)]
    edge[axis] = 0
    lo[tuple(edge)] = np.inf
    edge[axis] = -1
    hi[tuple(edge)] = np.inf
    ok_lo, ok_hi, ok = np.isfinite(lo), np.isfinite(hi), np.isfinite(d)
    with np.errstate(invalid="ignore"):
        g = np.where(
            ok_lo & ok_hi,
            (hi - lo) / (2 * cell),
            np.where(ok_hi, (hi - d) / cell, np.where(ok_lo, (d - lo) / cell, 0.0)),
        )
    g[~ok] = 0.0
    return np.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)


class GeodesicField:
    """Geodesic distance (metres) from every navigable cell to one goal; inf where unreachable."""

    def __init__(
        self,
        grid: NavigableGrid,
        goal: tuple[float, float],
        snapped: tuple[float, float],
        distance: np.ndarray,
    ) -> None:
        self.grid = grid
        self.goal = goal  # the requested goal (x, z)
        self.snapped_goal = snapped  # where the field is zero (goal moved onto the grid)
        self.distance = distance  # float64 [rows, cols], inf off the goal's component
        self._gradient: tuple[np.ndarray, np.ndarray] | None = None

    def gradient(self) -> tuple[np.ndarray, np.ndarray]:
        """(d/dx, d/dz) of the field per cell (cached); its descent lines are geodesics."""
        if self._gradient is None:
            self._gradient = (
                _axis_gradient(self.distance, 1, self.grid.cell),
                _axis_gradient(self.distance, 0, self.grid.cell),
            )
        return self._gradient

    def distance_at(self, p: Point) -> float:
        """Bilinear over the cell centres around the point; the containing cell's value where
        a neighbour is unreachable; inf off the navigable area or the goal's component."""
        x, z = xz(p)
        f = self.grid.frame
        u = (x - f.origin[0]) / f.cell - 0.5
        v = (z - f.origin[1]) / f.cell - 0.5
        c0, r0 = int(math.floor(u)), int(math.floor(v))
        row, col = f.to_cell((x, z))
        if not f.inside(row, col):
            return math.inf
        here = float(self.distance[row, col])
        if not math.isfinite(here):
            return math.inf
        if 0 <= r0 and r0 + 1 < f.shape[0] and 0 <= c0 and c0 + 1 < f.shape[1]:
            q = self.distance[r0 : r0 + 2, c0 : c0 + 2]
            if np.all(np.isfinite(q)):
                a, b = u - c0, v - r0
                return float(
                    (q[0, 0] * (1 - a) + q[0, 1] * a) * (1 - b)
                    + (q[1, 0] * (1 - a) + q[1, 1] * a) * b
                )
        return here

    def __call__(self, p: Point) -> float:
        return self.distance_at(p)


class NavigableGrid:
    """Navigable cells with cached geodesic fields (see the module doc).

    ``heights``: the floor height (world y) of every cell, for scenes that are not flat;
    ``name`` goes into error messages.
    """

    def __init__(
        self,
        frame: GridFrame,
        navigable: np.ndarray,
        *,
        heights: np.ndarray | None = None,
        name: str = "",
        cache_size: int = 64,
    ) -> None:
        if navigable.shape != frame.shape or navigable.dtype != bool:
            raise ValueError(
                f"navigable must be a bool array of shape {frame.shape}, got "
                f"{navigable.dtype} {navigable.shape}"
            )
        self.frame = frame
        self.cell = frame.cell
        self.navigable = navigable
        self.heights = heights
        self.name = name
        self.labels, self.num_components = components(navigable)
        sizes = np.bincount(self.labels.ravel(), minlength=self.num_components + 1)
        sizes[0] = 0
        self.main_component = int(np.argmax(sizes)) if self.num_components else 0
        self.speed = slope_speed(heights, navigable, frame.cell) if heights is not None else None
        self._fields: OrderedDict[tuple[float, float], GeodesicField] = OrderedDict()
        self._cache_size = cache_size
        self._nearest: tuple[np.ndarray, np.ndarray] | None = None
        self._windows: dict[int, tuple[tuple[slice, slice], np.ndarray]] = {}

    # -- queries ----------------------------------------------------------------------------

    def is_navigable(self, p: Point) -> bool:
        row, col = self.frame.to_cell(p)
        return self.frame.inside(row, col) and bool(self.navigable[row, col])

    def component_of(self, p: Point) -> int:
        """Component label of the cell under the point (0 = not navigable)."""
        row, col = self.frame.to_cell(p)
        return int(self.labels[row, col]) if self.frame.inside(row, col) else 0

    def floor_height(self, p: Point, default: float = 0.0) -> float:
        """World y of the floor under the point (``default`` off the grid or when flat)."""
        if self.heights is None:
            return default
        row, col = self.frame.to_cell(p)
        if not self.frame.inside(row, col):
            return default
        h = float(self.heights[row, col])
        return h if math.isfinite(h) else default

    def segment_cells(self, a: Point, b: Point) -> tuple[np.ndarray, np.ndarray] | None:
        """(rows, cols) of the cells under points of the segment a-b sampled every half cell,
        ends included; None when one of them is off the grid."""
        (ax, az), (bx, bz) = xz(a), xz(b)
        n = max(int(math.ceil(math.hypot(bx - ax, bz - az) / (self.cell * 0.5))), 1)
        t = np.linspace(0.0, 1.0, n + 1)
        f = self.frame
        cols = np.floor((ax + (bx - ax) * t - f.origin[0]) / f.cell).astype(np.int64)
        rows = np.floor((az + (bz - az) * t - f.origin[1]) / f.cell).astype(np.int64)
        if rows.min() < 0 or cols.min() < 0 or rows.max() >= f.shape[0] or cols.max() >= f.shape[1]:
            return None
        return rows, cols

    def segment_free(self, a: Point, b: Point) -> bool:
        """True when every point of the straight segment a-b is navigable (sampled finely)."""
        cells = self.segment_cells(a, b)
        return cells is not None and bool(self.navigable[cells].all())

    def segment_free_exact(self, a: Point, b: Point, eps: float = 1e-6) -> bool:
        """True when every cell the segment a-b touches (or passes within ``eps`` of) is
        navigable: then :meth:`segment_free` holds however finely it samples, and for any
        rounding of a and b. For moves that must replay the same everywhere (gt actions)."""
        (ax, az), (bx, bz) = xz(a), xz(b)
        f = self.frame
        lo_c = int(math.floor((min(ax, bx) - eps - f.origin[0]) / f.cell))
        hi_c = int(math.floor((max(ax, bx) + eps - f.origin[0]) / f.cell))
        lo_r = int(math.floor((min(az, bz) - eps - f.origin[1]) / f.cell))
        hi_r = int(math.floor((max(az, bz) + eps - f.origin[1]) / f.cell))
        if lo_r < 0 or lo_c < 0 or hi_r >= f.shape[0] or hi_c >= f.shape[1]:
            return False
        rows, cols = np.mgrid[lo_r : hi_r + 1, lo_c : hi_c + 1]
        x0 = f.origin[0] + cols * f.cell - eps
        z0 = f.origin[1] + rows * f.cell - eps
        x1, z1 = x0 + f.cell + 2 * eps, z0 + f.cell + 2 * eps
        # slab test of the segment against every cell square of its bounding box at once
        t0, t1 = np.zeros(rows.shape), np.ones(rows.shape)
        for start, d, lo, hi in ((ax, bx - ax, x0, x1), (az, bz - az, z0, z1)):
            if abs(d) < 1e-12:
                outside = (start < lo) | (start > hi)
                t0 = np.where(outside, 2.0, t0)
                continue
            u, v = (lo - start) / d, (hi - start) / d
            t0, t1 = np.maximum(t0, np.minimum(u, v)), np.minimum(t1, np.maximum(u, v))
        touched = t0 <= t1
        return bool(self.navigable[rows[touched], cols[touched]].all())

    def nearest_navigable(self, p: Point) -> tuple[float, float] | None:
        """Centre of the navigable cell nearest the point (None if the grid has none)."""
        if not self.navigable.any():
            return None
        row, col = self.frame.to_cell(p)
        row = min(max(row, 0), self.frame.shape[0] - 1)
        col = min(max(col, 0), self.frame.shape[1] - 1)
        if self.navigable[row, col]:
            return self.frame.to_world(row, col)
        if self._nearest is None:
            _, idx = ndimage.distance_transform_edt(~self.navigable, return_indices=True)
            self._nearest = (idx[0], idx[1])
        return self.frame.to_world(int(self._nearest[0][row, col]), int(self._nearest[1][row, col]))

    def navigable_cells(self, *, main_only: bool = True) -> np.ndarray:
        mask = (self.labels == self.main_component) if main_only else self.navigable
        return np.argwhere(mask)

    def navigable_area(self, *, main_only: bool = True) -> float:
        return float(len(self.navigable_cells(main_only=main_only))) * self.cell**2

    def sample_point(self, rng: _Random, *, main_only: bool = True) -> tuple[float, float] | None:
        """A navigable cell centre drawn uniformly (``rng.random()`` only), or None."""
        cells = self.navigable_cells(main_only=main_only)
        if len(cells) == 0:
            return None
        row, col = cells[min(int(rng.random() * len(cells)), len(cells) - 1)]
        return self.frame.to_world(int(row), int(col))

    # -- geodesics --------------------------------------------------------------------------

    def geodesic_field(self, goal: Point, *, max_snap: float = 1.0) -> GeodesicField:
        """Distance field to ``goal`` (cached). A goal off the navigable area moves to the
        nearest navigable cell within ``max_snap`` metres; farther raises EnvError."""
        g = xz(goal)
        key = (round(g[0], 4), round(g[1], 4))
        hit = self._fields.get(key)
        if hit is not None:
            self._fields.move_to_end(key)
            return hit
        result = self._compute_field(g, max_snap)
        self._fields[key] = result
        if len(self._fields) > self._cache_size:
            self._fields.popitem(last=False)
        return result

    def clear_cache(self) -> None:
        self._fields.clear()

    def _window(self, label: int) -> tuple[tuple[slice, slice], np.ndarray]:
        """The bounding box of one component and which of its cells are in that component
        (cached per label: grid geometry, kept by :meth:`clear_cache`)."""
        hit = self._windows.get(label)
        if hit is None:
            cells = self.labels == label
            rows, cols = np.flatnonzero(cells.any(axis=1)), np.flatnonzero(cells.any(axis=0))
            box = (slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1))
            hit = (box, self.labels[box] == label)
            self._windows[label] = hit
        return hit

    def _snap_goal(self, g: tuple[float, float], max_snap: float) -> tuple[float, float]:
        """The goal, or the nearest navigable cell centre within ``max_snap`` of it."""
        if self.is_navigable(g):
            return g
        near = self.nearest_navigable(g)
        if near is None or math.dist(near, g) > max_snap:
            where = f"{self.name}: " if self.name else ""
            raise EnvError(
                f"{where}goal ({g[0]:.2f}, {g[1]:.2f}) is off the navigable area and no "
                f"navigable point lies within {max_snap} m"
            )
        return near

    # The zero contour is a circle this many cells round the goal (exact distances inside it):
    # fast marching from a one-cell circle overestimates by ~1 %.
    _FRONT_CELLS = 3

    def march_input(
        self, goal: tuple[float, float]
    ) -> tuple[tuple[slice, slice], np.ndarray, np.ma.MaskedArray]:
        """What :meth:`march` hands scikit-fmm for ``goal``: the goal component's bounding box,
        the straight-line distance to the goal over it, and the level set (that distance less
        the front circle's radius) with every cell off the component masked."""
        # The front only ever reaches the goal's component, so marching runs on that
        # component's bounding box with every other cell masked: the same values as on the
        # whole grid (off the box and masked cells are both walls to the stencil), less
        # setup and post-processing on the cells around it.
        box, mine = self._window(int(self.labels[self.frame.to_cell(goal)]))
        f = self.frame
        xs = f.origin[0] + (np.arange(box[1].start, box[1].stop) + 0.5) * f.cell
        zs = f.origin[1] + (np.arange(box[0].start, box[0].stop) + 0.5) * f.cell
        euclid = np.hypot(xs[None, :] - goal[0], zs[:, None] - goal[1])
        return box, euclid, np.ma.MaskedArray(euclid - self._FRONT_CELLS * self.cell, mask=~mine)

    def march(self, goal: tuple[float, float], speed: np.ndarray | None) -> np.ndarray:
        """Fast marching from a navigable ``goal``: travel time (metres at speed 1) of every
        cell of the goal's component, inf elsewhere. ``speed`` (per cell, full grid shape)
        slows the front where it is below 1; None marches at unit speed."""
        import skfmm  # a core dependency; imported here so the module loads fast

        box, euclid, phi = self.march_input(goal)
        r0 = self._FRONT_CELLS * self.cell
        mine = ~np.ma.getmaskarray(phi)
        if speed is None:
            d = skfmm.distance(phi, dx=self.cell, order=2)
        else:
            # a copy: the box is a strided view, and skfmm reads its speed buffer as if dense
            d = skfmm.travel_time(phi, np.ascontiguousarray(speed[box]), dx=self.cell, order=2)
        local = np.where(np.ma.getmaskarray(d), np.inf, np.ma.getdata(d) + r0)
        inside = (euclid < r0) & mine & np.isfinite(local)
        local[inside] = euclid[inside]
        data = np.full(self.frame.shape, np.inf)
        data[box] = local
        return data

    def _compute_field(self, g: tuple[float, float], max_snap: float) -> GeodesicField:
        snapped = self._snap_goal(g, max_snap)
        data = self.march(snapped, self.speed)
        if snapped != g:
            data += math.dist(snapped, g)
        return GeodesicField(self, g, snapped, data)

    def geodesic_distance(self, a: Point, b: Point) -> float:
        """Geodesic distance from a to b (inf when no navigable path joins them)."""
        return self.geodesic_field(b).distance_at(a)


@dataclass(frozen=True)
class WalkResult:
    """The sub-steps one move took: the (x, z) reached after each, and the collisions."""

    points: tuple[tuple[float, float], ...]
    collisions: int  # sub-steps that slid or were blocked

    @property
    def collided(self) -> bool:
        return self.collisions > 0


def free_move(
    grid: NavigableGrid, here: tuple[float, float], dx: float, dz: float, allow_sliding: bool
) -> tuple[float, float] | None:
    """Where one sub-step of (dx, dz) from ``here`` ends: the full step if its segment is free
    (and stays on the same component), else with sliding the longer free axis projection,
    else None (blocked)."""

    def ok(p: tuple[float, float]) -> bool:
        return grid.segment_free(here, p) and grid.component_of(p) == grid.component_of(here)

    full = (here[0] + dx, here[1] + dz)
    if ok(full):
        return full
    if not allow_sliding:
        return None
    slides = sorted(
        [((here[0] + dx, here[1]), abs(dx)), ((here[0], here[1] + dz), abs(dz))],
        key=lambda c: -c[1],
    )
    for p, length in slides:
        if length > 1e-3 and ok(p):
            return p
    return None


def walk(
    grid: NavigableGrid,
    start: tuple[float, float],
    heading: float,
    steps: int,
    *,
    forward_step: float = 0.25,
    allow_sliding: bool = True,
) -> WalkResult:
    """``steps`` forward sub-steps along ``heading``. A sub-step that slides counts as a
    collision and is taken; one that cannot move at all counts and ends the walk (repeating
    it from the same pose would be blocked the same way)."""
    fx, fz = forward_vector(heading)
    dx, dz = fx * forward_step, fz * forward_step
    here = (float(start[0]), float(start[1]))
    points: list[tuple[float, float]] = []
    collisions = 0
    for _ in range(steps):
        target = free_move(grid, here, dx, dz, allow_sliding)
        if target is None or target != (here[0] + dx, here[1] + dz):
            collisions += 1
        if target is None:
            break
        here = target
        points.append(here)
    return WalkResult(tuple(points), collisions)


__all__ = [
    "GeodesicField",
    "GridFrame",
    "NavigableGrid",
    "WalkResult",
    "components",
    "erode",
    "free_move",
    "path_length",
    "slope_speed",
    "walk",
    "xz",
]


def goal_field(
    grid: NavigableGrid, episode: Episode, where: str, start: tuple[float, float]
) -> tuple[GeodesicField | None, float]:
    """The goal's geodesic field and the start's distance (house and mesh envs); an episode
    without goals (an unscored leaderboard split) walks with no field and NaN distances.
    Raises EnvError, prefixed with ``where``, when no navigable path joins them."""
    if not episode.goals:
        return None, math.nan
    gx, _, gz = episode.goal_position
    try:
        field = grid.geodesic_field((gx, gz))
    except EnvError as exc:
        raise EnvError(f"{where}: {exc}") from exc
    d0 = field.distance_at(start)
    if not math.isfinite(d0):
        raise EnvError(
            f"{where}: no navigable path joins the start ({start[0]:.2f}, {start[1]:.2f}) to "
            f"the goal ({gx:.2f}, {gz:.2f})"
        )
    return field, d0
