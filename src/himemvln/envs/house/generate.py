"""Procedural houses: a seed in, a :class:`HouseSpec` out.

1. Plan: the footprint is cut into 4-9 rectangular rooms by binary space partition; larger
   houses often get a hallway strip first, with the other rooms cut off it on both sides so
   that each of them opens onto it.
2. Kinds: the largest room is the living room, the smallest a bathroom, the rest drawn from
   kitchen, bedroom, dining room, office, ...
3. Doorways: a random spanning tree over the rooms that share a long enough wall (bathrooms
   preferably leaves; with a hallway, every room opens onto it), plus a few extra doors.
4. Materials per room (floor pattern and colour by kind; wall colours differ between rooms).
5. Furniture by each room kind's programme (catalogue.ROOM_PROGRAMMES), placed against walls,
   in corners or free-standing, in groups (chairs round the dining table, a tv on its stand,
   nightstands beside the bed). Nothing is placed in front of a doorway, and every placement
   is checked on the navigable grid: all doorways stay connected, and every room keeps most
   of its floor reachable.

Only ``random.Random(seed).random()`` draws are used, so a seed gives the same house on every
platform; the spec records the whole result anyway.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from himemvln.envs.house.catalogue import CATALOGUE, ROOM_PROGRAMMES
from himemvln.envs.house.navgrid import (
    DEFAULT_AGENT_RADIUS,
    DEFAULT_CELL,
    NON_BLOCKING,
    GridFrame,
    components,
    erode,
    structure_free_mask,
)
from himemvln.envs.house.spec import (
    DoorSpec,
    HouseSpec,
    Material,
    ObjectSpec,
    Rect,
    RoomSpec,
)

GENERATOR_VERSION = 1
MIN_ROOMS, MAX_ROOMS = 4, 9
MIN_SIDE = 2.4  # metres: the shortest room side
HALL_WIDTH = (1.5, 1.9)
DOOR_MARGIN = 0.35  # a doorway keeps this much wall to either end of the shared edge
DOOR_CLEARANCE = 0.9  # metres in front of a doorway (both sides) that furniture keeps free
MIN_REACHABLE_FRACTION = 0.45  # of a room's empty-room navigable floor, after furnishing
WALL_THICKNESS = 0.1
WALL_HEIGHT = 2.6
_Q = 0.05  # plan coordinates snap to 5 cm


_T = TypeVar("_T")


class _Rng:
    """The few draws the generator needs, all from ``random.Random.random()``."""

    def __init__(self, seed: int) -> None:
        self._r = random.Random(seed)

    def random(self) -> float:
        return self._r.random()

    def uniform(self, a: float, b: float) -> float:
        return a + (b - a) * self._r.random()

    def randint(self, a: int, b: int) -> int:
        return a + min(int(self._r.random() * (b - a + 1)), b - a)

    def choice(self, seq: Sequence[_T]) -> _T:
        return seq[min(int(self._r.random() * len(seq)), len(seq) - 1)]

    def index(self, n: int) -> int:
        return min(int(self._r.random() * n), n - 1)

    def shuffled(self, seq: Sequence[_T]) -> list[_T]:
        out = list(seq)
        for i in range(len(out) - 1, 0, -1):
            j = self.index(i + 1)
            out[i], out[j] = out[j], out[i]
        return out


def _q(v: float) -> float:
    return round(round(v / _Q) * _Q, 4)


def _r4(v: float) -> float:
    return round(float(v), 4)


def _r4_rect(r: Rect) -> Rect:
    return (_r4(r[0]), _r4(r[1]), _r4(r[2]), _r4(r[3]))


# -- plan ------------------------------------------------------------------------------------


def _split(rng: _Rng, rect: Rect, along_x: bool) -> tuple[Rect, Rect] | None:
    """Cut a rectangle with a line across x (``along_x``: at some x) or across z."""
    x0, z0, x1, z1 = rect
    lo, hi = (x0, x1) if along_x else (z0, z1)
    if hi - lo < 2 * MIN_SIDE:
        return None
    cut = _q(lo + (hi - lo) * rng.uniform(0.38, 0.62))
    cut = min(max(cut, _q(lo + MIN_SIDE + 0.049)), _q(hi - MIN_SIDE - 0.049))
    if cut - lo < MIN_SIDE - 1e-6 or hi - cut < MIN_SIDE - 1e-6:
        return None
    if along_x:
        return (x0, z0, cut, z1), (cut, z0, x1, z1)
    return (x0, z0, x1, cut), (x0, cut, x1, z1)


def _bsp(rng: _Rng, root: Rect, n: int, *, only_along_x: bool | None = None) -> list[Rect]:
    rects = [root]
    while len(rects) < n:
        order = sorted(range(len(rects)), key=lambda i: -(_area(rects[i]) * rng.uniform(0.8, 1.2)))
        for i in order:
            x0, z0, x1, z1 = rects[i]
            if only_along_x is None:
                w, d = x1 - x0, z1 - z0
                along_x = w > d if abs(w - d) > 0.8 else rng.random() < 0.5
            else:
                along_x = only_along_x
            parts = _split(rng, rects[i], along_x) or (
                _split(rng, rects[i], not along_x) if only_along_x is None else None
            )
            if parts:
                rects[i : i + 1] = list(parts)
                break
        else:
            break
    return rects


def _area(r: Rect) -> float:
    return (r[2] - r[0]) * (r[3] - r[1])


def _plan(
    rng: _Rng, n: int, footprint: tuple[float, float] | None
) -> tuple[list[Rect], int | None]:
    """Room rectangles and the index of the hallway (None if the plan has none)."""
    if footprint is None:
        area = n * rng.uniform(13.0, 19.0)
        aspect = rng.uniform(0.75, 1.35)
        width, depth = _q(math.sqrt(area * aspect)), _q(math.sqrt(area / aspect))
    else:
        width, depth = _q(footprint[0]), _q(footprint[1])
    width, depth = max(width, 2 * MIN_SIDE + 0.2), max(depth, 2 * MIN_SIDE + 0.2)
    root = (0.0, 0.0, width, depth)
    long_x = width >= depth
    short = depth if long_x else width
    hall_w = _q(rng.uniform(*HALL_WIDTH))
    if n >= 6 and short >= 2 * MIN_SIDE + hall_w and rng.random() < 0.65:
        a = _q((short - hall_w) * rng.uniform(0.4, 0.6))
        a = min(max(a, MIN_SIDE), _q(short - hall_w - MIN_SIDE))
        side_a: Rect
        hall: Rect
        side_b: Rect
        if long_x:
            side_a = (0.0, 0.0, width, a)
            hall = (0.0, a, width, a + hall_w)
            side_b = (0.0, a + hall_w, width, depth)
        else:
            side_a = (0.0, 0.0, a, depth)
            hall = (a, 0.0, a + hall_w, depth)
            side_b = (a + hall_w, 0.0, width, depth)
        rest = n - 1
        share_a = rest // 2 + (rest % 2 if rng.random() < 0.5 else 0)
        # cutting each side only across the hallway keeps every room on the hallway
        rooms_a = _bsp(rng, side_a, max(share_a, 1), only_along_x=long_x)
        rooms_b = _bsp(rng, side_b, max(rest - len(rooms_a), 1), only_along_x=long_x)
        rects = [*rooms_a, _r4_rect(hall), *rooms_b]
        return [_r4_rect(r) for r in rects], len(rooms_a)
    rects = _bsp(rng, root, n)
    return [_r4_rect(r) for r in rects], None


def _assign_kinds(rng: _Rng, rects: list[Rect], hall: int | None) -> list[str]:
    kinds = [""] * len(rects)
    idx = [i for i in range(len(rects)) if i != hall]
    if hall is not None:
        kinds[hall] = "hallway"
    by_area = sorted(idx, key=lambda i: -_area(rects[i]))
    kinds[by_area[0]] = "living room"
    kinds[by_area[-1]] = "bathroom"
    middle = rng.shuffled(by_area[1:-1])
    pool = ["kitchen", "bedroom"] + rng.shuffled(
        ["bedroom", "dining room", "office", "bathroom", "bedroom", "laundry room", "office"]
    )
    for i, kind in zip(middle, pool, strict=False):
        kinds[i] = kind
    return kinds


# -- doorways --------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Edge:
    a: int
    b: int
    axis: str  # direction the shared wall runs
    coord: float
    lo: float
    hi: float


def _shared_edges(rects: list[Rect], min_len: float) -> list[_Edge]:
    out = []
    for i, ra in enumerate(rects):
        for j in range(i + 1, len(rects)):
            rb = rects[j]
            for ca, cb, axis in (
                (ra[2], rb[0], "z"),
                (ra[0], rb[2], "z"),
                (ra[3], rb[1], "x"),
                (ra[1], rb[3], "x"),
            ):
                if abs(ca - cb) > 1e-6:
                    continue
                lo, hi = (
                    (max(ra[1], rb[1]), min(ra[3], rb[3]))
                    if axis == "z"
                    else (max(ra[0], rb[0]), min(ra[2], rb[2]))
                )
                if hi - lo >= min_len:
                    out.append(_Edge(i, j, axis, ca, lo, hi))
    return out


def _doors(
    rng: _Rng, rects: list[Rect], kinds: list[str], hall: int | None
) -> list[DoorSpec] | None:
    width = rng.choice((0.9, 1.0, 1.0, 1.1))
    edges = _shared_edges(rects, width + 2 * DOOR_MARGIN)
    n = len(rects)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    def weight(e: _Edge) -> float:
        w = rng.random()
        for k in (kinds[e.a], kinds[e.b]):
            w += {"bathroom": 1.5, "laundry room": 1.0, "hallway": -2.0, "living room": -0.4}.get(
                k, 0
            )
        return w

    chosen: list[_Edge] = []
    weighted = sorted(((weight(e), k, e) for k, e in enumerate(edges)), key=lambda t: (t[0], t[1]))
    for _, _, e in weighted:
        ra, rb = find(e.a), find(e.b)
        if ra != rb:
            parent[ra] = rb
            chosen.append(e)
    if len({find(i) for i in range(n)}) != 1:
        return None
    for _, _, e in weighted:
        if e in chosen or "bathroom" in (kinds[e.a], kinds[e.b]):
            continue
        if rng.random() < (0.12 if hall is not None else 0.25):
            chosen.append(e)
    doors = []
    for k, e in enumerate(sorted(chosen, key=lambda e: (e.a, e.b))):
        lo, hi = e.lo + DOOR_MARGIN + width / 2, e.hi - DOOR_MARGIN - width / 2
        c = _q(rng.uniform(lo, hi)) if hi > lo else _q((e.lo + e.hi) / 2)
        c = min(max(c, lo), hi) if hi > lo else (e.lo + e.hi) / 2
        centre = (_r4(c), _r4(e.coord)) if e.axis == "x" else (_r4(e.coord), _r4(c))
        doors.append(DoorSpec(k, (e.a, e.b), centre, e.axis, width, 2.1))
    return doors


# -- materials -------------------------------------------------------------------------------

WALL_COLOURS: tuple[tuple[float, float, float], ...] = (
    (0.92, 0.90, 0.85), (0.85, 0.88, 0.92), (0.90, 0.85, 0.78), (0.80, 0.87, 0.80),
    (0.93, 0.84, 0.84), (0.86, 0.82, 0.90), (0.95, 0.93, 0.80), (0.78, 0.84, 0.88),
    (0.88, 0.80, 0.72), (0.82, 0.90, 0.88), (0.96, 0.96, 0.96), (0.74, 0.78, 0.70),
)  # fmt: skip
FLOORS: dict[
    str, tuple[tuple[str, tuple[tuple[float, float, float], ...], tuple[float, float]], ...]
] = {
    "wood": (
        (
            "wood",
            (
                (0.60, 0.42, 0.26),
                (0.50, 0.34, 0.20),
                (0.72, 0.56, 0.38),
                (0.42, 0.30, 0.20),
                (0.80, 0.66, 0.48),
            ),
            (0.12, 0.2),
        ),
    ),
    "tiles": (
        (
            "tiles",
            (
                (0.88, 0.88, 0.86),
                (0.78, 0.80, 0.82),
                (0.75, 0.55, 0.42),
                (0.62, 0.64, 0.66),
                (0.92, 0.90, 0.82),
            ),
            (0.3, 0.6),
        ),
    ),
    "small_tiles": (
        (
            "tiles",
            ((0.92, 0.94, 0.95), (0.70, 0.80, 0.88), (0.85, 0.85, 0.85), (0.55, 0.65, 0.70)),
            (0.15, 0.3),
        ),
    ),
    "carpet": (
        (
            "carpet",
            (
                (0.55, 0.50, 0.45),
                (0.40, 0.45, 0.55),
                (0.60, 0.40, 0.40),
                (0.45, 0.52, 0.42),
                (0.70, 0.66, 0.60),
            ),
            (0.05, 0.05),
        ),
    ),
}
FLOOR_BY_KIND: dict[str, tuple[str, ...]] = {
    "living room": ("wood", "wood", "carpet", "tiles"),
    "kitchen": ("tiles", "tiles", "wood"),
    "bedroom": ("carpet", "wood", "wood"),
    "bathroom": ("small_tiles",),
    "dining room": ("wood", "tiles"),
    "office": ("wood", "carpet"),
    "hallway": ("wood", "tiles"),
    "laundry room": ("small_tiles", "tiles"),
}


def _jitter(rng: _Rng, colour: Sequence[float], amount: float) -> tuple[float, float, float]:
    r, g, b = (round(min(max(c + rng.uniform(-amount, amount), 0.0), 1.0), 3) for c in colour)
    return r, g, b


def _materials(
    rng: _Rng, kinds: list[str], doors: list[DoorSpec]
) -> list[tuple[Material, Material]]:
    neighbours: dict[int, set[int]] = {i: set() for i in range(len(kinds))}
    for d in doors:
        neighbours[d.rooms[0]].add(d.rooms[1])
        neighbours[d.rooms[1]].add(d.rooms[0])
    wall_idx: dict[int, int] = {}
    out = []
    for i, kind in enumerate(kinds):
        pattern, colours, scales = FLOORS[rng.choice(FLOOR_BY_KIND.get(kind, ("wood",)))][0]
        floor = Material(
            _jitter(rng, rng.choice(colours), 0.03), pattern, _r4(rng.uniform(*scales))
        )
        taken = {wall_idx[j] for j in neighbours[i] if j in wall_idx}
        free = [k for k in range(len(WALL_COLOURS)) if k not in taken] or list(
            range(len(WALL_COLOURS))
        )
        wall_idx[i] = rng.choice(free)
        roll = rng.random()
        wpattern, wscale = (
            ("plain", 0.5)
            if roll < 0.6
            else (
                ("stripes", _r4(rng.uniform(0.15, 0.4)))
                if roll < 0.85
                else ("checker", _r4(rng.uniform(0.2, 0.35)))
            )
        )
        wall = Material(_jitter(rng, WALL_COLOURS[wall_idx[i]], 0.02), wpattern, wscale)
        out.append((floor, wall))
    return out


# -- furniture -------------------------------------------------------------------------------


def _rect_overlap(a: Rect, b: Rect, gap: float = 0.0) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _rotate(ox: float, oz: float, yaw: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return (ox * c + oz * s, -ox * s + oz * c)


# yaw that makes an object against each wall face into the room
_SIDE_YAW = {"z0": math.pi, "z1": 0.0, "x0": 1.5 * math.pi, "x1": 0.5 * math.pi}


class _Furnisher:
    """Places furniture room by room, keeping every doorway connected on the nav grid."""

    def __init__(self, rng: _Rng, spec: HouseSpec, agent_radius: float, cell: float) -> None:
        self.rng = rng
        self.spec = spec
        self.radius = agent_radius
        self.cell = cell
        self.frame = GridFrame.around(spec.bounds(), cell)
        self.structure = structure_free_mask(spec, self.frame)
        self.blocked = np.zeros(self.frame.shape, dtype=bool)
        self.objects: list[ObjectSpec] = []
        self.room_map = np.full(self.frame.shape, -1, dtype=np.int32)
        for room in spec.rooms:
            sub = self.room_map[self.frame.cells_centred_in(room.bounds)]
            sub[sub < 0] = room.room_id
        self.probes: list[tuple[int, int]] = []
        for d in spec.doors:
            for p in (*d.probe_points(0.45), d.center):
                self.probes.append(self.frame.to_cell(p))
        nav = erode(self.structure, agent_radius, cell)
        self.baseline = np.bincount(
            self.room_map[nav & (self.room_map >= 0)], minlength=len(spec.rooms) + 1
        )
        self.clearance: dict[int, list[Rect]] = {r.room_id: [] for r in spec.rooms}
        for d in spec.doors:
            s, e = d.span
            c = d.wall_coordinate
            for rid in d.rooms:
                room = spec.room(rid)  # which side of the wall this room lies on
                rc = room.center[1] if d.axis == "x" else room.center[0]
                sgn = 1 if rc > c else -1
                lo, hi = sorted((c, c + sgn * DOOR_CLEARANCE))
                rect = (s - 0.2, lo, e + 0.2, hi) if d.axis == "x" else (lo, s - 0.2, hi, e + 0.2)
                self.clearance[rid].append(rect)

    # checks ---------------------------------------------------------------------------------

    def _interior(self, room: RoomSpec) -> Rect:
        h = self.spec.wall_thickness / 2 + 0.01
        x0, z0, x1, z1 = room.bounds
        return (x0 + h, z0 + h, x1 - h, z1 - h)

    def _fits(
        self,
        room: RoomSpec,
        objs: list[ObjectSpec],
        group_ok: set[int],
        allow: frozenset[int] = frozenset(),
    ) -> bool:
        """Rectangle tests: inside the room, clear of doorways and of other furniture."""
        inner = self._interior(room)
        for k, o in enumerate(objs):
            fp = o.footprint()
            if (
                fp[0] < inner[0] - 1e-6
                or fp[1] < inner[1] - 1e-6
                or fp[2] > inner[2] + 1e-6
                or fp[3] > inner[3] + 1e-6
            ):
                return False
            if not self._clear_of_placed(room, o, fp, allow):
                return False
            if o.category in NON_BLOCKING:
                continue
            for j, q in enumerate(objs[:k]):
                if not ({j, k} <= group_ok or q.category in NON_BLOCKING) and _rect_overlap(
                    fp, q.footprint(), 0.03
                ):
                    return False
        return True

    def _clear_of_placed(
        self, room: RoomSpec, o: ObjectSpec, fp: Rect, allow: frozenset[int]
    ) -> bool:
        """One new object against the doorways' clearance and the furniture placed so far."""
        if o.category == "rug":  # rugs only avoid other rugs
            return not any(
                p.category == "rug" and _rect_overlap(fp, p.footprint(), 0.05) for p in self.objects
            )
        if any(_rect_overlap(fp, c) for c in self.clearance[room.room_id]):
            return False
        if CATALOGUE[o.category].placement == "wall_mounted":
            # hung above the floor: only what reaches up to it is in the way
            return not any(
                p.room_id == room.room_id
                and p.category != "rug"
                and p.position[1] + p.size[1] > o.position[1]
                and _rect_overlap(fp, p.footprint(), 0.02)
                for p in self.objects
            )
        return not any(
            p.category not in NON_BLOCKING
            and p.position[1] <= 0.5
            and p.object_id not in allow
            and _rect_overlap(fp, p.footprint(), 0.03)
            for p in self.objects
        )

    def _connected(self, extra: np.ndarray) -> bool:
        nav = erode(self.structure & ~extra, self.radius, self.cell)
        labels, n = components(nav)
        if n == 0:
            return False
        probe = {int(labels[r, c]) for r, c in self.probes}
        if len(probe) != 1 or 0 in probe:
            return False
        main = probe.pop()
        got = np.bincount(
            self.room_map[(labels == main) & (self.room_map >= 0)], minlength=len(self.baseline)
        )
        return bool(np.all(got >= MIN_REACHABLE_FRACTION * self.baseline))

    def try_add(
        self,
        room: RoomSpec,
        objs: list[ObjectSpec],
        group_ok: set[int],
        allow: frozenset[int] = frozenset(),
    ) -> bool:
        """Add a group if it fits and keeps the house connected; ``group_ok`` are indices
        into ``objs`` that may overlap each other, ``allow`` ids of placed objects they may
        overlap (chairs tucked under their table)."""
        if not self._fits(room, objs, group_ok, allow):
            return False
        blockers = [o for o in objs if o.category not in NON_BLOCKING]
        if blockers:
            extra = self.blocked.copy()
            for o in blockers:
                extra[self.frame.cells_covering(o.footprint())] = True
            if not self._connected(extra):
                return False
            self.blocked = extra
        self.objects.extend(objs)
        return True

    # making objects -------------------------------------------------------------------------

    def make(
        self,
        category: str,
        room: RoomSpec,
        x: float,
        z: float,
        yaw: float,
        size: tuple[float, float, float] | None = None,
        y: float = 0.0,
        variant: int | None = None,
    ) -> ObjectSpec:
        cls = CATALOGUE[category]
        if variant is None:
            variant = self.rng.index(len(cls.sizes))
        sx, sy, sz = size or cls.sizes[variant]
        colour = _jitter(self.rng, self.rng.choice(cls.colours), 0.03)
        return ObjectSpec(
            len(self.objects),
            category,
            room.room_id,
            (_r4(x), _r4(y), _r4(z)),
            (_r4(sx), _r4(sy), _r4(sz)),
            round(yaw % (2 * math.pi), 6),
            colour,
            variant,
        )

    def _wall_spots(
        self, room: RoomSpec, width: float, depth: float, gap: float, corner: bool = False
    ) -> list[tuple[float, float, float]]:
        """Candidate (x, z, yaw) centres of an object with its back against a wall."""
        x0, z0, x1, z1 = self._interior(room)
        spots = []
        for side in self.rng.shuffled(("x0", "x1", "z0", "z1")):
            along = (x0, x1) if side[0] == "z" else (z0, z1)
            lo, hi = along[0] + width / 2 + 0.02, along[1] - width / 2 - 0.02
            if hi < lo:
                continue
            cs = [lo, hi] if corner else [self.rng.uniform(lo, hi) for _ in range(6)]
            for c in cs:
                if side == "z0":
                    spots.append((c, z0 + gap + depth / 2, _SIDE_YAW[side]))
                elif side == "z1":
                    spots.append((c, z1 - gap - depth / 2, _SIDE_YAW[side]))
                elif side == "x0":
                    spots.append((x0 + gap + depth / 2, c, _SIDE_YAW[side]))
                else:
                    spots.append((x1 - gap - depth / 2, c, _SIDE_YAW[side]))
        return spots

    def place(self, category: str, room: RoomSpec) -> bool:
        cls = CATALOGUE[category]
        variant = self.rng.index(len(cls.sizes))
        w, _, d = cls.sizes[variant]
        if cls.placement in ("wall", "corner"):
            for x, z, yaw in self._wall_spots(room, w, d, 0.01, cls.placement == "corner"):
                if self._place_group(category, room, x, z, yaw, variant):
                    return True
            return False
        if cls.placement == "wall_mounted":
            for x, z, yaw in self._wall_spots(room, w, d, 0.0):
                o = self.make(category, room, x, z, yaw, y=cls.elevation, variant=variant)
                if self.try_add(room, [o], set()):
                    return True
            return False
        if cls.placement == "floor":
            return self._place_rug(room, variant)
        if cls.placement == "centre":
            return self._place_centre(category, room, variant)
        return False  # "group" classes come with their anchor

    def _place_centre(self, category: str, room: RoomSpec, variant: int) -> bool:
        cls = CATALOGUE[category]
        w, _, d = cls.sizes[variant]
        x0, z0, x1, z1 = self._interior(room)
        for _ in range(12):
            yaw = 0.0 if (room.width >= room.depth) == (w >= d) else 0.5 * math.pi
            if self.rng.random() < 0.2:
                yaw += math.pi
            hx, hz = (w / 2, d / 2) if abs(math.sin(yaw)) < 0.5 else (d / 2, w / 2)
            m = 0.75  # leave a walkway round a free-standing table
            lo_x, hi_x, lo_z, hi_z = x0 + m + hx, x1 - m - hx, z0 + m + hz, z1 - m - hz
            if hi_x < lo_x or hi_z < lo_z:
                return False
            cx = room.center[0] + (self.rng.uniform(lo_x, hi_x) - room.center[0]) * 0.5
            cz = room.center[1] + (self.rng.uniform(lo_z, hi_z) - room.center[1]) * 0.5
            if self._place_group(category, room, cx, cz, yaw, variant):
                return True
        return False

    def _place_rug(self, room: RoomSpec, variant: int) -> bool:
        anchor = next(
            (
                o
                for o in self.objects
                if o.room_id == room.room_id
                and o.category in ("coffee table", "dining table", "bed")
            ),
            None,
        )
        cls = CATALOGUE["rug"]
        for _ in range(6):
            if anchor is not None:
                x, _, z = anchor.position
                yaw = anchor.yaw
                if anchor.category == "bed":  # under the foot end of the bed
                    fx, fz = anchor.front()
                    x, z = x + fx * anchor.size[2] * 0.35, z + fz * anchor.size[2] * 0.35
            else:
                x = room.center[0] + self.rng.uniform(-0.4, 0.4)
                z = room.center[1] + self.rng.uniform(-0.4, 0.4)
                yaw = 0.0 if room.width >= room.depth else 0.5 * math.pi
            o = self.make("rug", room, x, z, yaw, variant=variant)
            if self.try_add(room, [o], set()):
                return True
            variant = self.rng.index(len(cls.sizes))
        return False

    def _place_group(
        self, category: str, room: RoomSpec, x: float, z: float, yaw: float, variant: int
    ) -> bool:
        main = self.make(category, room, x, z, yaw, variant=variant)
        group = [main]
        optional: list[ObjectSpec] = []
        w, h, d = main.size
        if category == "sofa":
            ct = CATALOGUE["coffee table"]
            cw, ch, cd = ct.sizes[self.rng.index(len(ct.sizes))]
            cw = min(cw, w * 0.7)
            ox, oz = _rotate(0.0, -(d / 2 + 0.45 + cd / 2), yaw)
            optional.append(self.make("coffee table", room, x + ox, z + oz, yaw, (cw, ch, cd)))
        elif category == "tv stand":
            tv = CATALOGUE["tv"]
            tw, th, td = tv.sizes[self.rng.index(len(tv.sizes))]
            tw = min(tw, w)
            group.append(self.make("tv", room, x, z, yaw, (tw, th, td), y=h))
        elif category == "bed":
            ns = CATALOGUE["nightstand"]
            nw, nh, nd = ns.sizes[self.rng.index(len(ns.sizes))]
            back = d / 2 - nd / 2  # align the nightstands' backs with the headboard wall
            for sgn in (-1, 1):
                if self.rng.random() < 0.8:
                    ox, oz = _rotate(sgn * (w / 2 + 0.05 + nw / 2), back, yaw)
                    optional.append(
                        self.make("nightstand", room, x + ox, z + oz, yaw, (nw, nh, nd))
                    )
        elif category == "desk":
            oc = CATALOGUE["office chair"]
            ow, oh, od = oc.sizes[0]
            ox, oz = _rotate(0.0, -(d / 2 + od / 2 - 0.15), yaw)
            group.append(
                self.make("office chair", room, x + ox, z + oz, yaw + math.pi, (ow, oh, od))
            )
        elif category == "dining table":
            optional.extend(self._chairs(room, main))
        elif category == "sink" and room.kind == "bathroom":
            mi = CATALOGUE["mirror"]
            mw, mh, md = mi.sizes[1]
            ox, oz = _rotate(0.0, d / 2 - md / 2, yaw)
            optional.append(
                self.make("mirror", room, x + ox, z + oz, yaw, (min(mw, w), mh, md), y=1.2)
            )
        # the anchor with its mandatory parts first, then each optional part if it still fits
        ids = set(range(len(group)))
        placed = self._renumber(group)
        if not self.try_add(room, placed, ids):
            return False
        for extra in optional:
            self.try_add(room, self._renumber([extra]), set(), frozenset({placed[0].object_id}))
        return True

    def _renumber(self, objs: list[ObjectSpec]) -> list[ObjectSpec]:
        base = len(self.objects)
        return [
            ObjectSpec(
                base + k, o.category, o.room_id, o.position, o.size, o.yaw, o.colour, o.variant
            )
            for k, o in enumerate(objs)
        ]

    def _chairs(self, room: RoomSpec, table: ObjectSpec) -> list[ObjectSpec]:
        cls = CATALOGUE["chair"]
        cw, ch, cd = cls.sizes[self.rng.index(len(cls.sizes))]
        w, _, d = table.size
        x, _, z = table.position
        out = []
        per_side = max(1, min(3, int(w / 0.65)))
        for k in range(per_side):
            along = (k + 0.5) * w / per_side - w / 2
            for sgn, local_yaw in ((-1, math.pi), (1, 0.0)):
                # a chair on the table's local -z side faces +z (local yaw pi), and vice versa
                ox, oz = _rotate(along, sgn * (d / 2 + cd / 2 - 0.12), table.yaw)
                out.append(
                    self.make("chair", room, x + ox, z + oz, table.yaw + local_yaw, (cw, ch, cd))
                )
        if self.rng.random() < 0.5:
            for sgn, local_yaw in ((-1, 1.5 * math.pi), (1, 0.5 * math.pi)):
                ox, oz = _rotate(sgn * (w / 2 + cd / 2 - 0.12), 0.0, table.yaw)
                out.append(
                    self.make("chair", room, x + ox, z + oz, table.yaw + local_yaw, (cw, ch, cd))
                )
        return out

    def furnish(self) -> list[ObjectSpec]:
        for room in self.spec.rooms:
            for item in ROOM_PROGRAMMES.get(room.kind, ()):
                if self.rng.random() >= item.probability:
                    continue
                for _ in range(self.rng.randint(*item.count)):
                    self.place(item.category, room)
        return self.objects


def generate_house(
    seed: int,
    *,
    house_id: str | None = None,
    num_rooms: int | None = None,
    footprint: tuple[float, float] | None = None,
    furnish: bool = True,
) -> HouseSpec:
    """A house from a seed (see the module doc). ``num_rooms`` (4-9) and ``footprint``
    (width, depth in metres) override the drawn ones; the same arguments give the same spec."""
    if num_rooms is not None and not MIN_ROOMS <= num_rooms <= MAX_ROOMS:
        raise ValueError(f"num_rooms must be in {MIN_ROOMS}..{MAX_ROOMS}, got {num_rooms}")
    rng = _Rng(seed)
    n = num_rooms if num_rooms is not None else rng.randint(MIN_ROOMS, MAX_ROOMS)
    house_id = house_id if house_id is not None else f"h{seed:06d}" if seed >= 0 else f"hm{-seed}"
    for _attempt in range(200):
        rects, hall = _plan(rng, n, footprint)
        if len(rects) < MIN_ROOMS:
            footprint = None
            continue
        kinds = _assign_kinds(rng, rects, hall)
        doors = _doors(rng, rects, kinds, hall)
        if doors is not None:
            break
    else:  # pragma: no cover - every seed tried so far succeeds in a few attempts
        raise RuntimeError(f"could not lay out a connected house for seed {seed}")
    mats = _materials(rng, kinds, doors)
    rooms = tuple(
        RoomSpec(i, kinds[i], rects[i], mats[i][0], mats[i][1]) for i in range(len(rects))
    )
    spec = HouseSpec(house_id, seed, rooms, tuple(doors), (), WALL_HEIGHT, WALL_THICKNESS)
    if not furnish:
        return spec
    objects = _Furnisher(rng, spec, DEFAULT_AGENT_RADIUS, DEFAULT_CELL).furnish()
    return spec.with_objects(objects)
