"""Navigable space of a scene mesh, from the mesh alone (no navmesh, no habitat-sim).

1. Floor candidates: a vertical ray per grid cell centre, cast down through the whole scene
   and continued past every hit, lists the surfaces above that cell. A surface is a floor
   candidate where the ray meets its front side and it is level enough (its normal within
   ``max_slope_deg`` of up, by the triangle winding, as Recast's walkable test). A candidate
   is *clear* when the next surface above it is at least ``agent_height`` higher and no steep
   triangle (wall, furniture side) standing in the cell reaches into the space between
   ``max_step`` and ``agent_height`` above it (each steep triangle's footprint is rasterised
   with its height range, so walls block the cells they pass through even where no vertical
   ray meets them).
2. Connected steps: clear candidates of 4-neighbouring cells connect when their heights
   differ by at most ``max_step``, so stairs connect floors. The level of an episode is the
   component holding the candidate under its start position (the one nearest the start's
   height).
3. That component becomes one height map (where it covers a cell twice, the height nearest
   the start's is kept); cells next to a drop of more than ``max_step`` are blocked, so the
   flat grid cannot step off a ledge; the free cells are eroded by the agent radius.

The result is a :class:`~himemvln.envs.grid.NavigableGrid` with the floor height of every cell,
whose fields measure walks along the floor (stairs by their slope).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from himemvln.envs.grid import GridFrame, NavigableGrid, erode
from himemvln.envs.raycast import RayCaster, SurfaceMesh
from himemvln.errors import EnvError

logger = logging.getLogger(__name__)

_EPS = 1e-4  # restart a continued ray this far below its last hit
# Ray columns sit a hair off the cell centres so they do not run exactly along mesh edges
# laid on round coordinates (a ray on a shared edge may slip between its two triangles).
_JITTER = (1.3e-4, 0.7e-4)


@dataclass(frozen=True)
class FloorSettings:
    """How the navigable space is found. Defaults follow Habitat's navmesh settings
    (``agent_max_climb`` 0.2 m, ``agent_max_slope`` 45 deg, agent height 1.5 m)."""

    cell: float = 0.05
    agent_radius: float = 0.1
    agent_height: float = 1.5
    max_step: float = 0.2
    max_slope_deg: float = 45.0
    max_layers: int = 32
    margin: float = 0.25

    def __post_init__(self) -> None:
        if not 0 < self.cell <= 0.2:
            raise ValueError(f"cell must be in (0, 0.2] metres, got {self.cell}")
        if self.agent_height <= self.max_step:
            raise ValueError("agent_height must exceed max_step")


@dataclass(frozen=True, eq=False)
class FloorLayers:
    """Every clear floor candidate of a scene: node i lies in cell ``cells[i]`` at
    ``heights[i]``; ``component[i]`` labels the step-connected pieces."""

    frame: GridFrame
    cells: np.ndarray  # int64 [N] flat cell index (row * cols + col)
    heights: np.ndarray  # float64 [N]
    component: np.ndarray  # int32 [N]
    settings: FloorSettings

    def nodes_at(self, row: int, col: int) -> np.ndarray:
        flat = row * self.frame.shape[1] + col
        lo, hi = np.searchsorted(self.cells, [flat, flat + 1])
        return np.arange(lo, hi)


def _column_hits(
    caster: RayCaster, mesh: SurfaceMesh, frame: GridFrame, max_layers: int
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Per layer: (column indices, hit heights, front-facing-up flag) of continued rays."""
    xs, zs = frame.centres()
    xs, zs = xs.ravel() + _JITTER[0], zs.ravel() + _JITTER[1]
    top = float(mesh.vertices[:, 1].max()) + 1.0
    normals_y = mesh.face_normals()[:, 1]
    cols_all = np.arange(xs.size)
    active = cols_all
    y = np.full(xs.size, top)
    out_cols, out_h, out_ny = [], [], []
    for _ in range(max_layers):
        if not len(active):
            break
        origins = np.stack([xs[active], y[active], zs[active]], axis=1)
        dirs = np.broadcast_to(np.array([0.0, -1.0, 0.0]), origins.shape)
        res = caster.cast(origins, dirs)
        prim = res["primID"]
        hit = prim >= 0
        active = active[hit]
        h = y[active] - res["tfar"][hit].astype(np.float64)
        out_cols.append(active)
        out_h.append(h)
        out_ny.append(normals_y[prim[hit]])
        y[active] = h - _EPS
    return out_cols, out_h, out_ny


_CHUNK = 200_000  # steep triangles rasterised at a time (bounds the memory of the samples)


def _steep_spans(
    mesh: SurfaceMesh, frame: GridFrame, cos_slope: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where steep triangles stand: (flat cell index, bottom, top) per cell a triangle's
    footprint touches, with the triangle's whole height range (tight for the small triangles
    of scans; a wall's two big triangles cover its full height anyway)."""
    n = mesh.face_normals()
    steep = np.flatnonzero(np.abs(n[:, 1]) < cos_slope)
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for k in range(0, len(steep), _CHUNK):
        tri = mesh.triangles()[steep[k : k + _CHUNK]].astype(np.float64)
        cells, which = _footprint_cells(tri, frame)
        y = tri[:, :, 1]
        out.append((cells, y.min(axis=1)[which], y.max(axis=1)[which]))
    if not out:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    cells, bottoms, tops = (np.concatenate(parts) for parts in zip(*out, strict=True))
    return cells, bottoms, tops


def _footprint_cells(tri: np.ndarray, frame: GridFrame) -> tuple[np.ndarray, np.ndarray]:
    """(flat cell, triangle index) of points at most half a cell apart covering each
    triangle's projection on the floor (a barycentric grid over its two shortest edges)."""
    flat = tri[:, :, [0, 2]]
    step = 0.5 * frame.cell
    lengths = np.linalg.norm(flat - np.roll(flat, -1, axis=1), axis=2)  # edge i: i -> i+1
    # the corner opposite the longest edge spans the two shorter ones
    corner = (np.argmax(lengths, axis=1) + 2) % 3
    idx = np.arange(len(tri))
    o = flat[idx, corner]
    ea = flat[idx, (corner + 1) % 3] - o
    eb = flat[idx, (corner + 2) % 3] - o
    na = np.clip(np.ceil(np.linalg.norm(ea, axis=1) / step), 1, 4000).astype(np.int64)
    nb = np.clip(np.ceil(np.linalg.norm(eb, axis=1) / step), 1, 4000).astype(np.int64)
    count = (na + 1) * (nb + 1)
    which = np.repeat(idx, count)
    local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    a = (local // (nb[which] + 1)) / na[which]
    b = (local % (nb[which] + 1)) / nb[which]
    keep = a + b <= 1.0 + 1e-9
    which, a, b = which[keep], a[keep, None], b[keep, None]
    pts = o[which] + a * ea[which] + b * eb[which]
    col = np.floor((pts[:, 0] - frame.origin[0]) / frame.cell).astype(np.int64)
    row = np.floor((pts[:, 1] - frame.origin[1]) / frame.cell).astype(np.int64)
    ok = (row >= 0) & (row < frame.shape[0]) & (col >= 0) & (col < frame.shape[1])
    return row[ok] * frame.shape[1] + col[ok], which[ok]  # repeats are harmless


def _blocked_by_steep(
    cells: np.ndarray,
    heights: np.ndarray,
    spans: tuple[np.ndarray, np.ndarray, np.ndarray],
    s: FloorSettings,
) -> np.ndarray:
    """Candidates whose body space (h + max_step, h + agent_height) a steep span overlaps.

    A span [lo, hi] in the cell overlaps (A, B) when lo < B and hi > A: among the cell's
    spans with lo < B (sorted by lo), the largest hi decides; a running maximum per cell
    (cells offset so they never mix) gives it for every query at once.
    """
    s_cells, s_lo, s_hi = spans
    if not len(s_cells):
        return np.zeros(len(cells), bool)
    y0 = min(float(s_lo.min()), float(heights.min())) - 1.0
    span = max(float(s_hi.max()), float(heights.max())) - y0 + 2.0 + s.agent_height
    order = np.lexsort((s_lo, s_cells))
    c_sorted = s_cells[order]
    key_lo = c_sorted * span + (s_lo[order] - y0)
    run_hi = np.maximum.accumulate(c_sorted * span + (s_hi[order] - y0))
    a = heights + s.max_step + 1e-6 - y0
    b = heights + s.agent_height - y0
    last = np.searchsorted(key_lo, cells * span + b, "left") - 1
    valid = last >= 0
    last_c = np.where(valid, c_sorted[np.maximum(last, 0)], -1)
    hit = valid & (last_c == cells)
    return hit & (run_hi[np.maximum(last, 0)] > cells * span + a)


def floor_layers(
    mesh: SurfaceMesh, settings: FloorSettings | None = None, *, caster: RayCaster | None = None
) -> FloorLayers:
    """All clear floor candidates of the scene, with their step-connected components."""
    s = settings or FloorSettings()
    caster = caster or RayCaster(mesh.vertices, mesh.faces)
    lo, hi = mesh.bounds()
    frame = GridFrame.around(
        (float(lo[0]), float(lo[2]), float(hi[0]), float(hi[2])), s.cell, s.margin
    )
    cos_slope = math.cos(math.radians(s.max_slope_deg))
    layer_cols, layer_h, layer_ny = _column_hits(caster, mesh, frame, s.max_layers)
    cand_cells, cand_h = [], []
    prev_h = np.full(frame.shape[0] * frame.shape[1], np.inf)
    for cols, h, ny in zip(layer_cols, layer_h, layer_ny, strict=True):
        clear = (ny >= cos_slope) & (prev_h[cols] - h >= s.agent_height)
        cand_cells.append(cols[clear])
        cand_h.append(h[clear])
        prev_h[cols] = h
    cells = np.concatenate(cand_cells) if cand_cells else np.zeros(0, np.int64)
    heights = np.concatenate(cand_h) if cand_h else np.zeros(0)
    if len(cells):
        keep = ~_blocked_by_steep(cells, heights, _steep_spans(mesh, frame, cos_slope), s)
        cells, heights = cells[keep], heights[keep]
    order = np.lexsort((heights, cells))
    cells, heights = cells[order].astype(np.int64), heights[order]
    component = _connect(frame, cells, heights, s.max_step)
    return FloorLayers(frame, cells, heights, component, s)


def _connect(
    frame: GridFrame, cells: np.ndarray, heights: np.ndarray, max_step: float
) -> np.ndarray:
    """Component label per node: 4-neighbour cells whose heights differ <= max_step."""
    n = len(cells)
    if n == 0:
        return np.zeros(0, np.int32)
    rows_n, cols_n = frame.shape
    rows, cols = cells // cols_n, cells % cols_n
    src, dst = [], []
    # nodes are sorted by (cell, height); a neighbour's nodes are found by searchsorted
    for dr, dc in ((0, 1), (1, 0)):
        r2, c2 = rows + dr, cols + dc
        ok = (r2 < rows_n) & (c2 < cols_n)
        idx = np.flatnonzero(ok)
        ncell = r2[idx] * cols_n + c2[idx]
        start = np.searchsorted(cells, ncell, "left")
        stop = np.searchsorted(cells, ncell, "right")
        counts = stop - start
        rep = np.repeat(idx, counts)
        offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        other = np.repeat(start, counts) + offsets
        close = np.abs(heights[rep] - heights[other]) <= max_step
        src.append(rep[close])
        dst.append(other[close])
    a = np.concatenate(src)
    b = np.concatenate(dst)
    graph = sparse.coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n, n))
    _, labels = csgraph.connected_components(graph, directed=False)
    return labels.astype(np.int32)


def start_node(
    layers: FloorLayers,
    position: tuple[float, float, float],
    *,
    search: float = 0.5,
    height_tolerance: float = 0.5,
) -> int:
    """The clear floor candidate under (or, within ``search`` metres, nearest) a position,
    the one nearest its height; EnvError when none lies within ``height_tolerance``."""
    f = layers.frame
    x, y, z = position
    r0, c0 = f.to_cell((x, z))
    reach = int(math.ceil(search / f.cell))
    best, best_cost = -1, math.inf
    for dr in range(-reach, reach + 1):
        for dc in range(-reach, reach + 1):
            r, c = r0 + dr, c0 + dc
            if not f.inside(r, c):
                continue
            nodes = layers.nodes_at(r, c)
            if not len(nodes):
                continue
            dy = np.abs(layers.heights[nodes] - y)
            k = int(np.argmin(dy))
            cost = float(dy[k]) + math.hypot(dr, dc) * f.cell
            if dy[k] <= height_tolerance and cost < best_cost:
                best, best_cost = int(nodes[k]), cost
    if best < 0:
        raise EnvError(
            f"no floor within {search} m of ({x:.2f}, {y:.2f}, {z:.2f}) at a height within "
            f"{height_tolerance} m: the position is not on a walkable floor of this mesh "
            "(wrong up axis? a z-up mesh needs up_axis='z')"
        )
    return best


def level_grid(
    layers: FloorLayers, position: tuple[float, float, float], *, name: str = ""
) -> NavigableGrid:
    """The navigable grid of the level holding ``position`` (see the module doc)."""
    s = layers.settings
    f = layers.frame
    node = start_node(layers, position)
    comp = layers.component[node]
    sel = np.flatnonzero(layers.component == comp)
    # one node per cell: the one nearest the start's height
    y0 = float(layers.heights[node])
    order = sel[np.lexsort((np.abs(layers.heights[sel] - y0), layers.cells[sel]))]
    first = np.concatenate([[True], layers.cells[order][1:] != layers.cells[order][:-1]])
    chosen = order[first]
    flat = np.full(f.shape[0] * f.shape[1], np.nan)
    flat[layers.cells[chosen]] = layers.heights[chosen]
    heights = flat.reshape(f.shape)
    free = np.isfinite(heights)
    free &= ~_ledges(heights, s.max_step)
    navigable = erode(free, s.agent_radius, f.cell)
    logger.debug(
        "level at y=%.2f: %d free, %d navigable cells", y0, int(free.sum()), int(navigable.sum())
    )
    return NavigableGrid(f, navigable, heights=heights, name=name)


def _ledges(heights: np.ndarray, max_step: float) -> np.ndarray:
    """Cells with a 4-neighbour more than ``max_step`` lower or higher (both sides of a drop
    the collapse into one height map created)."""
    out = np.zeros(heights.shape, bool)
    for axis in (0, 1):
        diff = np.abs(np.diff(heights, axis=axis))
        jump = np.nan_to_num(diff, nan=0.0) > max_step
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis] = slice(None, -1)
        hi[axis] = slice(1, None)
        out[tuple(lo)] |= jump
        out[tuple(hi)] |= jump
    return out


__all__ = ["FloorLayers", "FloorSettings", "floor_layers", "level_grid", "start_node"]
