"""From a path through a house to a :class:`RouteDescription` that is true of it.

Everything here is read off the geometry, so the instruction writer can only say what happens:

- rooms: ``HouseSpec.room_at`` along the path, every 0.1 m; a room change that lasts less
  than 0.3 m (the wall's thickness, a path grazing a doorway) is not a change.
- turns: the path simplified (Douglas-Peucker, 0.15 m), heading changes at its corners summed
  over corners closer than 1 m (a rounded corner on a grid path is several small bends), kept
  when at least 35 degrees; the first and last metre carry no turn (the first turn is measured
  from the start heading to the path's first metre instead).
- landmarks: an object whose footprint comes within 2 m of the path, seen from a path point
  in its own room (rooms are convex rectangles, so walls cannot hide it) with no tall object
  (over 1.3 m, above the camera's 1.25 m) across the line of sight; its side is the side of
  the travel direction it is on both just before and just after the closest approach.
- the target: the object the goal was sampled next to; "in front of" when the goal is within
  50 degrees of the object's front, "between" when a second object is on the goal's other side.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from himemvln.core.geometry import heading_towards, wrap_angle
from himemvln.datasets.instructions import (
    Landmark,
    RouteDescription,
    RouteSegment,
    Side,
    TargetDescription,
    Turn,
)
from himemvln.envs.house.spec import HouseSpec, ObjectSpec
from himemvln.language.directions import (
    SHARP_FROM_DEG,
    SLIGHT_BELOW_DEG,
    STRAIGHT_BELOW_DEG,
    turn_of_angle,
)

# Objects with a front a person would stand "in front of".
FRONT_CATEGORIES = frozenset(
    {
        "sofa",
        "tv",
        "fridge",
        "stove",
        "oven",
        "sink",
        "counter",
        "wardrobe",
        "bookshelf",
        "desk",
        "piano",
        "cabinet",
        "washing machine",
        "dryer",
        "mirror",
        "toilet",
        "fireplace",
        "dresser",
        "dishwasher",
        "armchair",
        "shelf",
        "washbasin",
        "painting",
        "tv stand",
        "shoe rack",
    }
)
# Flat or floor-level things one walks over rather than past.
NOT_LANDMARKS = frozenset({"rug"})


@dataclass(frozen=True)
class RouteConfig:
    """Thresholds of the description (metres and degrees); see the module docstring."""

    turn_deg: float = STRAIGHT_BELOW_DEG  # the direction bands shared with every reader
    slight_deg: float = SLIGHT_BELOW_DEG
    sharp_deg: float = SHARP_FROM_DEG
    simplify_tol: float = 0.15
    merge_corners: float = 1.0
    quiet_ends: float = 1.0  # no turn within this of the start or the goal
    min_room_run: float = 0.3
    sample_step: float = 0.1
    landmark_radius: float = 2.0
    turn_landmark_radius: float = 1.2
    ahead_max_deg: float = 25.0
    occluder_height: float = 1.3
    max_landmarks_per_leg: int = 3
    front_deg: float = 50.0
    between_radius: float = 1.0
    between_deg: float = 130.0


@dataclass(frozen=True)
class DecisionPoint:
    """Where the route changes: a turn (``angle`` radians, CCW = left) or a doorway."""

    s: float  # arc length from the start, metres
    position: tuple[float, float]  # (x, z)
    kind: Literal["turn", "door"]
    angle: float = 0.0
    room_entered: str | None = None
    room_id: int | None = None  # the room entered, for a doorway


@dataclass(frozen=True)
class RouteAnalysis:
    """The description plus the geometry it was read from (reference nodes, tests)."""

    description: RouteDescription
    decision_points: tuple[DecisionPoint, ...]
    length: float
    initial_angle: float  # from the start heading to the path's first metre, CCW


# --- polyline helpers --------------------------------------------------------------------


def arc_lengths(path: np.ndarray) -> np.ndarray:
    """Cumulative length at each vertex of an [N, 2] polyline (first 0)."""
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def path_length(path: np.ndarray) -> float:
    return float(arc_lengths(np.asarray(path, dtype=float))[-1])


def resample(path: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` metres of arc length, the first and last vertex kept exactly."""
    path = np.asarray(path, dtype=float)
    s = arc_lengths(path)
    total = s[-1]
    if total <= 0:
        return path[:1].copy()
    n = int(math.floor(total / step + 1e-9))
    targets = np.arange(n + 1) * step
    if total - targets[-1] > 1e-6:
        targets = np.append(targets, total)
    x = np.interp(targets, s, path[:, 0])
    z = np.interp(targets, s, path[:, 1])
    return np.stack([x, z], axis=1)


def point_at(path: np.ndarray, s_query: float) -> tuple[float, float]:
    s = arc_lengths(path)
    return (float(np.interp(s_query, s, path[:, 0])), float(np.interp(s_query, s, path[:, 1])))


def simplify(path: np.ndarray, tol: float) -> np.ndarray:
    """Indices of the Douglas-Peucker simplification (iterative, endpoints kept)."""
    n = len(path)
    if n <= 2:
        return np.arange(n)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = path[i], path[j]
        ab = b - a
        norm = float(np.hypot(*ab))
        pts = path[i + 1 : j]
        if norm < 1e-12:
            d = np.linalg.norm(pts - a, axis=1)
        else:
            d = np.abs(ab[0] * (pts[:, 1] - a[1]) - ab[1] * (pts[:, 0] - a[0])) / norm
        k = int(np.argmax(d))
        if d[k] > tol:
            m = i + 1 + k
            keep[m] = True
            stack += [(i, m), (m, j)]
    return np.flatnonzero(keep)


def rect_distance(rect: Sequence[float], x: float, z: float) -> float:
    """Distance from (x, z) to an axis-aligned rectangle (x0, z0, x1, z1); 0 inside."""
    x0, z0, x1, z1 = rect
    dx = max(x0 - x, 0.0, x - x1)
    dz = max(z0 - z, 0.0, z - z1)
    return math.hypot(dx, dz)


def _rect_distances(rect: Sequence[float], pts: np.ndarray) -> np.ndarray:
    x0, z0, x1, z1 = rect
    dx = np.maximum.reduce([x0 - pts[:, 0], np.zeros(len(pts)), pts[:, 0] - x1])
    dz = np.maximum.reduce([z0 - pts[:, 1], np.zeros(len(pts)), pts[:, 1] - z1])
    return np.hypot(dx, dz)


def segment_hits_rect(p: Sequence[float], q: Sequence[float], rect: Sequence[float]) -> bool:
    """Whether the segment p->q crosses the rectangle (slab test)."""
    x0, z0, x1, z1 = rect
    t0, t1 = 0.0, 1.0
    for a, d, lo, hi in ((p[0], q[0] - p[0], x0, x1), (p[1], q[1] - p[1], z0, z1)):
        if abs(d) < 1e-12:
            if a < lo or a > hi:
                return False
            continue
        u, v = (lo - a) / d, (hi - a) / d
        t0, t1 = max(t0, min(u, v)), min(t1, max(u, v))
        if t0 > t1:
            return False
    return True


def nearest_point(rect: Sequence[float], x: float, z: float) -> tuple[float, float]:
    x0, z0, x1, z1 = rect
    return (min(max(x, x0), x1), min(max(z, z0), z1))


# --- the analysis ------------------------------------------------------------------------


def classify_turn(angle: float, cfg: RouteConfig, *, initial: bool = False) -> Turn:
    """Turn key of a heading change (radians, CCW positive = left), by the language layer's
    bands (:func:`himemvln.language.turn_of_angle`) with this config's thresholds."""
    return turn_of_angle(
        math.degrees(wrap_angle(angle)),
        initial=initial,
        straight_below=cfg.turn_deg,
        slight_below=cfg.slight_deg,
        sharp_from=cfg.sharp_deg,
    )


class _Route:
    """One path in one house, sampled every ``cfg.sample_step`` metres."""

    def __init__(self, spec: HouseSpec, path: np.ndarray, cfg: RouteConfig) -> None:
        self.spec, self.cfg = spec, cfg
        self.raw = np.asarray(path, dtype=float)
        self.pts = resample(self.raw, cfg.sample_step)
        self.s = arc_lengths(self.pts)
        self.length = float(self.s[-1])
        self.room_ids = self._rooms()

    def _rooms(self) -> list[int]:
        ids: list[int] = []
        last: int | None = None
        for x, z in self.pts:
            room = self.spec.room_at(float(x), float(z))
            rid = room.room_id if room is not None else last
            ids.append(rid if rid is not None else -1)
            last = rid
        if ids and ids[0] == -1:
            first = next((r for r in ids if r != -1), -1)
            ids = [first if r == -1 else r for r in ids]
        return ids

    def kind(self, room_id: int) -> str:
        return self.spec.room(room_id).kind

    def room_runs(self) -> list[tuple[int, float]]:
        """(room id, start arc length) of each stay in a room, flicker removed."""
        runs: list[list[float]] = []
        for rid, s in zip(self.room_ids, self.s, strict=True):
            if runs and runs[-1][0] == rid:
                continue
            runs.append([rid, float(s)])
        ends = [r[1] for r in runs[1:]] + [self.length]
        kept: list[tuple[int, float]] = []
        for (room, start), end in zip(runs, ends, strict=True):
            is_last = end >= self.length
            if kept and end - start < self.cfg.min_room_run and not is_last:
                continue  # too short to be a stay: belongs to the room around it
            if kept and kept[-1][0] == room:
                continue
            kept.append((int(room), start))
        return kept

    def turns(self) -> list[tuple[float, float]]:
        """(arc length, heading change) of each corner of at least ``cfg.turn_deg``."""
        cfg = self.cfg
        idx = simplify(self.raw, cfg.simplify_tol)
        verts = self.raw[idx]
        sv = arc_lengths(self.raw)[idx]
        if len(verts) < 3:
            return []
        d = np.diff(verts, axis=0)
        heads = [heading_towards(float(dx), float(dz)) for dx, dz in d]
        edge = np.linalg.norm(d, axis=1)
        out: list[tuple[float, float]] = []
        acc, group = 0.0, []
        for j in range(1, len(verts) - 1):
            acc += wrap_angle(heads[j] - heads[j - 1])
            group.append(float(sv[j]))
            if edge[j] >= cfg.merge_corners or j == len(verts) - 2:
                s_turn = float(np.mean(group))
                quiet = s_turn < cfg.quiet_ends or s_turn > self.length - cfg.quiet_ends
                if abs(math.degrees(acc)) >= cfg.turn_deg and not quiet:
                    out.append((s_turn, acc))
                acc, group = 0.0, []
        return out

    def heading_at(self, s: float, span: float = 0.5) -> float:
        a = point_at(self.pts, max(0.0, s - span))
        b = point_at(self.pts, min(self.length, s + span))
        return heading_towards(b[0] - a[0], b[1] - a[1])

    def room_of(self, s: float) -> int:
        k = int(np.clip(np.searchsorted(self.s, s), 0, len(self.s) - 1))
        return self.room_ids[k]


def _initial_angle(route: _Route, start_heading: float) -> float:
    a = route.pts[0]
    b = point_at(route.pts, min(route.length, 1.0))
    return wrap_angle(heading_towards(b[0] - a[0], b[1] - a[1]) - start_heading)


def _decision_points(route: _Route) -> list[DecisionPoint]:
    points: list[DecisionPoint] = []
    for rid, s in route.room_runs()[1:]:
        points.append(DecisionPoint(s, point_at(route.pts, s), "door", 0.0, route.kind(rid), rid))
    for s, angle in route.turns():
        points.append(DecisionPoint(s, point_at(route.pts, s), "turn", angle))
    points.sort(key=lambda p: (p.s, p.kind))
    return points


@dataclass
class _Leg:
    turn: Turn
    room_id: int
    s0: float
    s1: float
    room_entered: int | None = None


def _legs(route: _Route, points: list[DecisionPoint], initial: Turn) -> list[_Leg]:
    cfg = route.cfg
    legs: list[_Leg] = []
    cur = _Leg(initial, route.room_of(0.0), 0.0, 0.0)
    for p in points:
        cur.s1 = p.s
        if p.kind == "door" and p.room_id is not None:
            cur.room_entered = p.room_id
            legs.append(cur)
            cur = _Leg("straight", cur.room_entered, p.s, p.s)
        else:
            legs.append(cur)
            cur = _Leg(classify_turn(p.angle, cfg), cur.room_id, p.s, p.s)
    cur.s1 = route.length
    legs.append(cur)
    # A short straight stub after a doorway folds into the leg after it, so the turn that
    # follows right away is made "once in the hallway".
    merged: list[_Leg] = []
    for leg in legs:
        if merged:
            prev = merged[-1]
            stub = prev.turn == "straight" and prev.room_entered is None
            if stub and prev.s1 - prev.s0 < 0.75 and len(merged) > 1:
                merged[-1] = _Leg(leg.turn, leg.room_id, prev.s0, leg.s1, leg.room_entered)
                continue
        merged.append(leg)
    return merged


class _Landmarks:
    """Visibility and side of the house's objects from the path."""

    def __init__(self, route: _Route, exclude: set[str], exclude_ids: set[int]) -> None:
        self.route = route
        cfg = route.cfg
        self.objects = [
            o
            for o in route.spec.objects
            if o.category not in exclude
            and o.object_id not in exclude_ids
            and o.category not in NOT_LANDMARKS
        ]
        counts: dict[tuple[int, str], int] = {}
        for o in route.spec.objects:
            counts[(o.room_id, o.category)] = counts.get((o.room_id, o.category), 0) + 1
        self.repeated = {key for key, n in counts.items() if n > 1}  # (room id, category)
        # Whatever spans the camera's height (1.25 m) hides what is behind it.
        eye = cfg.occluder_height
        self.occluders = [
            o for o in route.spec.objects if o.position[1] < eye < o.position[1] + o.size[1]
        ]

    def visible(self, obj: ObjectSpec, x: float, z: float, room_id: int) -> bool:
        if obj.room_id != room_id:
            return False
        target = nearest_point(obj.footprint(), x, z)
        for occ in self.occluders:
            if occ.object_id == obj.object_id:
                continue
            fp = occ.footprint()
            if rect_distance(fp, x, z) > 0 and segment_hits_rect((x, z), target, fp):
                return False
        return True

    def passed(self, obj: ObjectSpec) -> tuple[float, Landmark] | None:
        """(arc length of closest approach, landmark) if the object is passed on one side."""
        r, cfg = self.route, self.route.cfg
        fp = obj.footprint()
        d = _rect_distances(fp, r.pts)
        k = int(np.argmin(d))
        s = float(r.s[k])
        if not (0.05 < d[k] <= cfg.landmark_radius) or s < 0.5 or s > r.length - 0.5:
            return None
        x, z = (float(v) for v in r.pts[k])
        if not self.visible(obj, x, z, r.room_ids[k]):
            return None
        side = self._side(obj, x, z, s)
        if side is None:
            return None
        return s, Landmark(obj.category, side, r.spec.room(obj.room_id).kind, float(d[k]))

    def _side(self, obj: ObjectSpec, x: float, z: float, s: float) -> Side | None:
        ox, oz = nearest_point(obj.footprint(), x, z)
        sides: set[Side] = set()
        for s_dir in (s - 0.3, s + 0.3):
            h = self.route.heading_at(s_dir, span=0.3)
            fx, fz = -math.sin(h), -math.cos(h)
            left = fz * (ox - x) - fx * (oz - z)  # dot with the left vector (fz, -fx)
            sides.add("left" if left > 0 else "right")
        return sides.pop() if len(sides) == 1 else None

    def near_point(self, s: float, radius: float) -> tuple[ObjectSpec, float] | None:
        """The closest visible object within ``radius`` of the path point at ``s``."""
        r = self.route
        x, z = point_at(r.pts, s)
        room = r.room_of(s)
        best: tuple[ObjectSpec, float] | None = None
        for obj in self.objects:
            d = rect_distance(obj.footprint(), x, z)
            if 0.05 < d <= radius and self.visible(obj, x, z, room):
                if best is None or d < best[1]:
                    best = (obj, d)
        return best

    def ahead(self, leg: _Leg) -> tuple[ObjectSpec, float] | None:
        """An object the leg walks towards: within a narrow cone and at least 1 m closer."""
        r, cfg = self.route, self.route.cfg
        if leg.s1 - leg.s0 < 1.5:
            return None
        ax, az = point_at(r.pts, leg.s0)
        bx, bz = point_at(r.pts, leg.s1)
        h = heading_towards(bx - ax, bz - az)
        best: tuple[ObjectSpec, float] | None = None
        for obj in self.objects:
            if obj.room_id != leg.room_id:
                continue
            ox, oz = obj.position[0], obj.position[2]
            off = abs(wrap_angle(heading_towards(ox - ax, oz - az) - h))
            closer = math.hypot(ox - ax, oz - az) - math.hypot(ox - bx, oz - bz)
            near_end = rect_distance(obj.footprint(), bx, bz) <= 3.0
            if math.degrees(off) < cfg.ahead_max_deg and closer >= 1.0 and near_end:
                if self.visible(obj, ax, az, leg.room_id) and (best is None or off < best[1]):
                    best = (obj, off)
        return best


def _leg_landmarks(
    lms: _Landmarks, legs: list[_Leg], turn_ids: list[int | None]
) -> list[list[Landmark]]:
    cfg = lms.route.cfg
    found: list[list[tuple[float, Landmark, bool]]] = [[] for _ in legs]
    turn_set = {t for t in turn_ids if t is not None}
    for obj in lms.objects:
        hit = lms.passed(obj)
        if hit is None:
            continue
        s, lm = hit
        i = next((i for i, leg in enumerate(legs) if leg.s0 <= s < leg.s1), len(legs) - 1)
        if obj.object_id not in turn_set:  # named once, at its turn
            found[i].append((s, lm, (obj.room_id, obj.category) in lms.repeated))
    out: list[list[Landmark]] = []
    for i, leg in enumerate(legs):
        chosen: list[Landmark] = []
        # Prefer a thing that is alone of its kind in its room ("the sofa", not "a chair").
        for _, lm, _ in sorted(found[i], key=lambda t: (t[2], t[1].distance)):
            if lm.category not in {c.category for c in chosen}:
                chosen.append(lm)
        by_s = {id(lm): s for s, lm, _ in found[i]}
        chosen = sorted(chosen[: cfg.max_landmarks_per_leg], key=lambda lm: by_s[id(lm)])
        ahead = lms.ahead(leg)
        if ahead is not None and ahead[0].category not in {c.category for c in chosen}:
            obj = ahead[0]
            chosen.append(Landmark(obj.category, "ahead", lms.route.kind(obj.room_id), 0.0))
        out.append(chosen)
    return out


def describe_target(
    spec: HouseSpec, target: ObjectSpec, goal: tuple[float, float], cfg: RouteConfig
) -> TargetDescription:
    """Where the goal is relative to the target object."""
    room = spec.room(target.room_id).kind
    cx, cz = target.position[0], target.position[2]
    gx, gz = goal
    vx, vz = gx - cx, gz - cz
    norm = math.hypot(vx, vz)
    if target.category in FRONT_CATEGORIES and norm > 1e-6:
        fx, fz = target.front()
        if (vx * fx + vz * fz) / norm > math.cos(math.radians(cfg.front_deg)):
            return TargetDescription(target.category, room, "in_front_of")
    for other in spec.objects_in(target.room_id):
        if other.category in (target.category, *NOT_LANDMARKS):
            continue
        if rect_distance(other.footprint(), gx, gz) > cfg.between_radius:
            continue
        a = heading_towards(cx - gx, cz - gz)
        b = heading_towards(other.position[0] - gx, other.position[2] - gz)
        if math.degrees(abs(wrap_angle(a - b))) > cfg.between_deg:
            return TargetDescription(target.category, room, "between", other.category)
    return TargetDescription(target.category, room, "next_to")


def analyse_route(
    spec: HouseSpec,
    path: np.ndarray,
    start_heading: float,
    target: ObjectSpec,
    cfg: RouteConfig | None = None,
) -> RouteAnalysis:
    """Read a :class:`RouteDescription` off an [N, 2] (x, z) path from start to goal."""
    cfg = cfg or RouteConfig()
    route = _Route(spec, path, cfg)
    init = _initial_angle(route, start_heading)
    points = _decision_points(route)
    legs = _legs(route, points, classify_turn(init, cfg, initial=True))
    goal = (float(route.pts[-1][0]), float(route.pts[-1][1]))
    target_desc = describe_target(spec, target, goal, cfg)
    exclude = {target.category}
    if target_desc.other_category is not None:
        exclude.add(target_desc.other_category)
    lms = _Landmarks(route, exclude, {target.object_id})
    turn_lms: list[Landmark | None] = []
    turn_ids: list[int | None] = []
    for i, leg in enumerate(legs):
        hit = (
            None
            if i == 0 or leg.turn == "straight"
            else lms.near_point(leg.s0, cfg.turn_landmark_radius)
        )
        if hit is None:
            turn_lms.append(None)
            turn_ids.append(None)
        else:
            obj, d = hit
            turn_lms.append(Landmark(obj.category, "ahead", route.kind(obj.room_id), d))
            turn_ids.append(obj.object_id)
    passed = _leg_landmarks(lms, legs, turn_ids)
    segments = tuple(
        RouteSegment(
            turn=leg.turn,
            room=route.kind(leg.room_id),
            length=leg.s1 - leg.s0,
            room_entered=None if leg.room_entered is None else route.kind(leg.room_entered),
            landmarks=tuple(passed[i]),
            turn_landmark=turn_lms[i],
        )
        for i, leg in enumerate(legs)
    )
    desc = RouteDescription(route.kind(route.room_of(0.0)), segments, target_desc)
    return RouteAnalysis(desc, tuple(points), route.length, init)
