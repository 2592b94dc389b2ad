"""Walls derived from a spec's room rectangles and doorways (shared by mesh and navgrid).

Every room edge lies on a wall line; along each line the rooms on either side may change, so a
line splits into segments, each with the room below and the room above it (``None`` outside the
house). Doorways cut openings into segments; a frame ("doorway") surrounds each opening.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from himemvln.envs.house.spec import DoorSpec, HouseSpec

FRAME_WIDTH = 0.06  # door casing width beside and above the opening
FRAME_PROUD = 0.02  # how far the casing stands out of the wall surface
# Solid wall stops this far inside the casing so no wall face is coplanar with a frame face.
_FRAME_OVERLAP = 0.03
_EPS = 1e-6


@dataclass(frozen=True)
class Box:
    """Axis-aligned box: min corner and max corner (x, y, z)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def footprint(self) -> tuple[float, float, float, float]:
        return (self.lo[0], self.lo[2], self.hi[0], self.hi[2])


@dataclass(frozen=True)
class WallSegment:
    """A straight piece of wall line between two fixed neighbours.

    ``axis`` "x": the wall runs along x at z = ``coord`` from ``start`` to ``end`` (in x);
    ``below`` is the room at smaller z, ``above`` the room at larger z. Axis "z" likewise with
    the roles of x and z swapped.
    """

    axis: str
    coord: float
    start: float
    end: float
    below: int | None
    above: int | None
    doors: tuple[DoorSpec, ...] = ()


def wall_segments(spec: HouseSpec) -> list[WallSegment]:
    """Split every wall line into segments with constant neighbours, doors attached."""
    # (axis, coord) -> list of (start, end, room id, side) with side 0 = room below the line
    lines: dict[tuple[str, float], list[tuple[float, float, int, int]]] = defaultdict(list)
    for r in spec.rooms:
        x0, z0, x1, z1 = r.bounds
        lines[("x", round(z0, 6))].append((x0, x1, r.room_id, 1))
        lines[("x", round(z1, 6))].append((x0, x1, r.room_id, 0))
        lines[("z", round(x0, 6))].append((z0, z1, r.room_id, 1))
        lines[("z", round(x1, 6))].append((z0, z1, r.room_id, 0))
    segments: list[WallSegment] = []
    for (axis, coord), edges in sorted(lines.items()):
        cuts = sorted({v for s, e, _, _ in edges for v in (s, e)})
        pieces: list[list] = []
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            mid = (a + b) / 2.0
            sides: list[int | None] = [None, None]
            for s, e, rid, side in edges:
                if s - _EPS <= mid <= e + _EPS:
                    sides[side] = rid
            if sides == [None, None]:
                continue
            if pieces and pieces[-1][1] >= a - _EPS and pieces[-1][2:] == sides:
                pieces[-1][1] = b
            else:
                pieces.append([a, b, *sides])
        for a, b, below, above in pieces:
            doors = tuple(
                d
                for d in spec.doors
                if d.axis == axis
                and abs(d.wall_coordinate - coord) < 1e-4
                and a - _EPS <= (d.span[0] + d.span[1]) / 2 <= b + _EPS
            )
            segments.append(WallSegment(axis, coord, a, b, below, above, doors))
    return segments


def _box(axis: str, coord: float, s: float, e: float, half_t: float, y0: float, y1: float) -> Box:
    if axis == "x":
        return Box((s, y0, coord - half_t), (e, y1, coord + half_t))
    return Box((coord - half_t, y0, s), (coord + half_t, y1, e))


def wall_boxes(spec: HouseSpec) -> list[Box]:
    """Solid wall pieces: segments minus door openings, plus the lintels above them.

    Segments along x are lengthened by half a wall thickness at both ends so that corners
    close; segments along z are not (the x walls cover the corner squares).
    """
    t = spec.wall_thickness
    h = spec.wall_height
    out: list[Box] = []
    for seg in wall_segments(spec):
        ext = t / 2.0 if seg.axis == "x" else 0.0
        start, end = seg.start - ext, seg.end + ext
        openings = sorted((d.span[0], d.span[1], d.height) for d in seg.doors)
        cursor = start
        for s, e, dh in openings:
            if s - _FRAME_OVERLAP > cursor + _EPS:
                out.append(_box(seg.axis, seg.coord, cursor, s - _FRAME_OVERLAP, t / 2, 0.0, h))
            lintel_bottom = min(dh + _FRAME_OVERLAP, h)
            if lintel_bottom < h - _EPS:
                out.append(
                    _box(
                        seg.axis,
                        seg.coord,
                        s - _FRAME_OVERLAP,
                        e + _FRAME_OVERLAP,
                        t / 2,
                        lintel_bottom,
                        h,
                    )
                )
            cursor = e + _FRAME_OVERLAP
        if end > cursor + _EPS:
            out.append(_box(seg.axis, seg.coord, cursor, end, t / 2, 0.0, h))
    return out


def door_frame_boxes(spec: HouseSpec, door: DoorSpec) -> list[Box]:
    """The casing of one doorway: two jambs beside the opening and a header above it."""
    half = spec.wall_thickness / 2.0 + FRAME_PROUD
    s, e = door.span
    c = door.wall_coordinate
    top = min(door.height + FRAME_WIDTH, spec.wall_height)
    return [
        _box(door.axis, c, s - FRAME_WIDTH, s, half, 0.0, top),
        _box(door.axis, c, e, e + FRAME_WIDTH, half, 0.0, top),
        _box(door.axis, c, s, e, half, min(door.height, top), top),
    ]
