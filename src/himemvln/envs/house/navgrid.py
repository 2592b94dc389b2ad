"""Navigable space of a house: an occupancy grid, geodesic fields, shortest paths.

The floor is rasterised into square cells (5 cm by default). A cell is *free* when it lies
inside the house and no wall, door frame or blocking furniture covers it; it is *navigable*
when it is free and its centre is more than the agent radius from the centre of every
occupied cell (an erosion by the radius, so the agent is a point on this grid; the clearance
has up to half a cell of slack). Connectivity is 4-neighbour, as the fast-marching stencil.

Geodesic distance fields come from fast marching (``scikit-fmm``) over the navigable cells and
are cached per goal: the grid frame, the fields and the queries are the shared
:class:`himemvln.envs.grid.NavigableGrid`, which this class builds from the spec. Points are
(x, z) floor coordinates or (x, y, z) positions (y ignored).

Array layout: ``grid[row, col]`` with row along +z and col along +x; cell (row, col) has its
centre at ``origin + ((col + 0.5) * cell, (row + 0.5) * cell)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Protocol

import numpy as np
from scipy import ndimage

# The grid machinery is shared with the mesh scenes; these names stay importable from here.
from himemvln.envs.grid import (  # noqa: F401 - re-exported
    GeodesicField,
    GridFrame,
    NavigableGrid,
    components,
    erode,
    path_length,
    xz,
)
from himemvln.envs.house.spec import HouseSpec
from himemvln.envs.house.walls import door_frame_boxes, wall_boxes

DEFAULT_CELL = 0.05
DEFAULT_AGENT_RADIUS = 0.18
# A path keeps this much more than the agent radius from obstacles where the floor allows, and
# the marching front runs this many times slower in the band it avoids (see clear_path).
CLEAR_PATH_MARGIN = 0.05
CLEAR_PATH_SLOWDOWN = 5.0
_MARGIN = 0.25  # grid margin outside the outer walls, metres
# Categories that never block motion (flat on the floor, or hung on a wall above it).
NON_BLOCKING: frozenset[str] = frozenset({"rug", "painting", "mirror"})

Point = Sequence[float]


class _Random(Protocol):
    def random(self) -> float: ...


def structure_free_mask(spec: HouseSpec, frame: GridFrame) -> np.ndarray:
    """Cells inside the house that no wall or door frame covers (furniture ignored)."""
    free = np.zeros(frame.shape, dtype=bool)
    for room in spec.rooms:
        free[frame.cells_centred_in(room.bounds)] = True
    for box in wall_boxes(spec):
        if box.lo[1] < 1.0:  # lintels above the doors do not block
            free[frame.cells_covering(box.footprint())] = False
    for door in spec.doors:
        for box in door_frame_boxes(spec, door):
            if box.lo[1] < 1.0:
                free[frame.cells_covering(box.footprint())] = False
    return free


def stamp_objects(free: np.ndarray, frame: GridFrame, spec_objects: Iterable) -> np.ndarray:
    """Clear the cells under every blocking object's footprint (in place; returns ``free``)."""
    for obj in spec_objects:
        if obj.category not in NON_BLOCKING:
            free[frame.cells_covering(obj.footprint())] = False
    return free


class NavGrid(NavigableGrid):
    """The navigable floor of one house, with cached geodesic fields (see the module doc)."""

    def __init__(
        self,
        spec: HouseSpec,
        *,
        agent_radius: float = DEFAULT_AGENT_RADIUS,
        cell: float = DEFAULT_CELL,
        cache_size: int = 64,
    ) -> None:
        if not 0 < cell <= 0.05 + 1e-9:
            raise ValueError(f"cell must be in (0, 0.05] metres, got {cell}")
        self.spec = spec
        self.agent_radius = float(agent_radius)
        self.frame = GridFrame.around(spec.bounds(), cell)
        self.cell = cell
        free = structure_free_mask(spec, self.frame)
        self.structure_free = free.copy()
        self.free = stamp_objects(free, self.frame, spec.objects)
        navigable = erode(self.free, self.agent_radius, cell)
        # components, geodesic fields and their cache: the shared grid
        super().__init__(
            self.frame, navigable, name=f"house {spec.house_id}", cache_size=cache_size
        )
        self.room_map = self._rasterise_rooms()
        self._clearance: np.ndarray | None = None

    def _rasterise_rooms(self) -> np.ndarray:
        room_map = np.full(self.frame.shape, -1, dtype=np.int32)
        for room in self.spec.rooms:
            sl = self.frame.cells_centred_in(room.bounds)
            sub = room_map[sl]
            sub[sub < 0] = room.room_id
        return room_map

    # -- queries ----------------------------------------------------------------------------

    def in_main_component(self, p: Point) -> bool:
        row, col = self.frame.to_cell(p)
        return self.frame.inside(row, col) and int(self.labels[row, col]) == self.main_component

    def room_at(self, p: Point) -> int | None:
        """Room id under the point (None outside every room)."""
        row, col = self.frame.to_cell(p)
        if not self.frame.inside(row, col):
            return None
        rid = int(self.room_map[row, col])
        return None if rid < 0 else rid

    def nearest_navigable(self, p: Point, *, main_only: bool = False) -> tuple[float, float] | None:
        """Centre of the navigable cell nearest the point (None if the grid has none);
        ``main_only``: the nearest in the main component."""
        if not main_only:
            return super().nearest_navigable(p)
        if not self.navigable.any():
            return None
        target = self.labels == self.main_component
        row, col = self.frame.to_cell(p)
        row = min(max(row, 0), self.frame.shape[0] - 1)
        col = min(max(col, 0), self.frame.shape[1] - 1)
        if target[row, col]:
            return self.frame.to_world(row, col)
        _, idx = ndimage.distance_transform_edt(~target, return_indices=True)
        return self.frame.to_world(int(idx[0][row, col]), int(idx[1][row, col]))

    def navigable_cells(self, room_id: int | None = None, *, main_only: bool = True) -> np.ndarray:
        """[n, 2] (row, col) of navigable cells, optionally in one room / the main component."""
        mask = (self.labels == self.main_component) if main_only else self.navigable.copy()
        if room_id is not None:
            mask &= self.room_map == room_id
        return np.argwhere(mask)

    def navigable_area(self, room_id: int | None = None, *, main_only: bool = True) -> float:
        return float(len(self.navigable_cells(room_id, main_only=main_only))) * self.cell**2

    def sample_point(
        self, rng: _Random, room_id: int | None = None, *, main_only: bool = True
    ) -> tuple[float, float] | None:
        """A navigable cell centre drawn uniformly (``rng.random()`` only), or None."""
        cells = self.navigable_cells(room_id, main_only=main_only)
        if len(cells) == 0:
            return None
        row, col = cells[min(int(rng.random() * len(cells)), len(cells) - 1)]
        return self.frame.to_world(int(row), int(col))

    def unreachable_rooms(self) -> list[int]:
        """Rooms with no navigable cell in the main component."""
        present = set(np.unique(self.room_map[self.labels == self.main_component]).tolist())
        return [r.room_id for r in self.spec.rooms if r.room_id not in present]

    # -- geodesics --------------------------------------------------------------------------

    def shortest_path(self, a: Point, b: Point) -> list[tuple[float, float]]:
        """A shortest navigable polyline from a to b, both included; [] when unreachable.

        Gradient descent on b's geodesic field (the field's gradient lines are geodesics),
        then string pulling (drop every vertex the polyline can see past), so the length
        tracks the field (within ~1 %; both approximate the true shortest path).
        """
        field = self.geodesic_field(b)
        start, goal = xz(a), xz(b)
        if not math.isfinite(field.distance_at(start)):
            return []
        pts = self._descend(field, start)
        pts.append(field.snapped_goal)
        if field.snapped_goal != goal:
            pts.append(goal)
        return self._pull_string(pts)

    def _descend(
        self, field: GeodesicField, start: tuple[float, float]
    ) -> list[tuple[float, float]]:
        """Dense polyline from ``start`` towards the goal down the field's gradient; where
        the gradient is unusable (next to obstacles) it steps to the lowest 8-neighbour."""
        d = field.distance
        f = self.frame
        rows, cols = d.shape
        h = 0.5 * f.cell
        gx, gz = field.gradient()
        goal = field.snapped_goal
        out = [start]
        x, z = start
        here = field.distance_at((x, z))
        # each step gains about h metres of field; the bound only stops a pathological cycle
        for _ in range(int(4 * here / h) + 400):
            if math.dist((x, z), goal) < 2 * f.cell:
                break
            row, col = f.to_cell((x, z))
            vx, vz = float(gx[row, col]), float(gz[row, col])
            norm = math.hypot(vx, vz)
            moved = False
            if norm > 1e-9 and math.isfinite(norm):
                nx, nz = x - h * vx / norm, z - h * vz / norm
                there = field.distance_at((nx, nz))
                if there < here and self.segment_free((x, z), (nx, nz)):
                    x, z, here, moved = nx, nz, there, True
            if not moved:  # the lowest 8-neighbour cell centre, not cutting corners
                best, nxt = d[row, col], None
                for dr in (-1, 0, 1):
                    for dc in (-1, 0, 1):
                        r, c = row + dr, col + dc
                        if (dr or dc) and 0 <= r < rows and 0 <= c < cols and d[r, c] < best:
                            if (
                                dr
                                and dc
                                and not (self.navigable[row, c] and self.navigable[r, col])
                            ):
                                continue
                            best, nxt = d[r, c], (r, c)
                if nxt is None:
                    break
                x, z = f.to_world(*nxt)
                here = field.distance_at((x, z))
            out.append((x, z))
        return out

    def clearance(self) -> np.ndarray:
        """Room to spare beyond the agent radius at each navigable cell, metres: 0 on the
        navigable area's edge, one cell more per cell inwards (cached; 0 off the area too)."""
        if self._clearance is None:
            edt = ndimage.distance_transform_edt(self.navigable)
            self._clearance = np.maximum(edt - 1.0, 0.0) * self.cell
        return self._clearance

    def segment_clearance(self, a: Point, b: Point) -> float:
        """The least :meth:`clearance` along the segment a-b; -1 when some point of it is not
        navigable (off the grid included)."""
        cells = self.segment_cells(a, b)
        if cells is None or not self.navigable[cells].all():
            return -1.0
        return float(self.clearance()[cells].min())

    def clear_path(
        self,
        a: Point,
        b: Point,
        *,
        margin: float = CLEAR_PATH_MARGIN,
        slowdown: float = CLEAR_PATH_SLOWDOWN,
    ) -> list[tuple[float, float]]:
        """A near-shortest navigable polyline from a to b that keeps ``margin`` metres of
        clearance beyond the agent radius wherever the floor allows; [] when unreachable.

        A shortest path grazes every door frame and furniture corner at exactly the agent
        radius, which no person (and no R2R annotator's viewpoint) does, and which leaves a
        0.25 m step replayed with 15-degree turns no room at all. Here the marching front runs
        ``1 + slowdown`` times slower where the clearance is 0 and at full speed from
        ``margin`` on (linear between), the polyline descends that travel-time field, and the
        string is pulled only where the straight segment keeps the clearance the descent had
        (up to ``margin``). Each bend round a corner costs about margin x turn angle, so a
        small margin keeps the length within ~1 % of the geodesic. ``margin=0`` is
        :meth:`shortest_path`.
        """
        if margin <= 0:
            return self.shortest_path(a, b)
        start, goal = xz(a), xz(b)
        field = self.geodesic_field(goal)
        if not math.isfinite(field.distance_at(start)):
            return []
        short = np.clip((margin - self.clearance()) / margin, 0.0, 1.0)
        speed = 1.0 / (1.0 + slowdown * short)
        if self.speed is not None:
            speed = speed * self.speed
        snapped = field.snapped_goal
        slow = GeodesicField(self, goal, snapped, self.march(snapped, speed))
        pts = self._descend(slow, start)
        pts.append(snapped)
        if snapped != goal:
            pts.append(goal)
        return self._pull_string(pts, keep_clearance=margin)

    def _pull_string(
        self, pts: list[tuple[float, float]], *, keep_clearance: float = 0.0
    ) -> list[tuple[float, float]]:
        """Drop every vertex the polyline can see past; with ``keep_clearance``, a shortcut
        must also keep the least clearance of the stretch it replaces (up to that much)."""
        if keep_clearance > 0:
            clear = self.clearance()
            here = [float(clear[self.frame.to_cell(p)]) for p in pts]
        out = [pts[0]]
        i, n = 0, len(pts)
        while i < n - 1:
            j = i + 1
            if keep_clearance <= 0:
                while j + 1 < n and self.segment_free(pts[i], pts[j + 1]):
                    j += 1
            else:
                need = min(keep_clearance, here[i], here[j])
                while j + 1 < n:
                    want = min(need, here[j + 1])
                    if self.segment_clearance(pts[i], pts[j + 1]) < want - 1e-9:
                        break
                    j, need = j + 1, want
            out.append(pts[j])
            i = j
        return out
