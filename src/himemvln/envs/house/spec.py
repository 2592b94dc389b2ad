"""The house spec: a small JSON document from which a house regenerates exactly.

A spec holds the whole layout (rooms, doors, furniture, materials), not only the seed, so a
house saved today renders the same tomorrow even if the generator changes. Everything that
builds geometry (``mesh``, ``navgrid``) reads only this spec.

Frame: the Habitat world frame (y up, floor at y = 0). Plans live on the (x, z) floor plane.
Room bounds run along wall centre lines, so neighbouring rooms share an edge and the wall
between them is centred on it. Object ``yaw`` follows the heading convention: radians
counter-clockwise seen from above, and an object's front (its local -z) faces heading ``yaw``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from himemvln.errors import EnvError, where

SPEC_FORMAT = "himemvln-house"
SPEC_VERSION = 1

# Room kinds the generator produces (the label a room carries in ObjectLabel.room).
ROOM_KINDS: tuple[str, ...] = (
    "living room",
    "kitchen",
    "bedroom",
    "bathroom",
    "dining room",
    "office",
    "hallway",
    "laundry room",
)

# Procedural surface patterns the renderer knows (render.PATTERN_IDS).
PATTERNS: tuple[str, ...] = ("plain", "tiles", "wood", "carpet", "stripes", "checker")

Vec3 = tuple[float, float, float]
Colour = tuple[float, float, float]
Rect = tuple[float, float, float, float]  # x0, z0, x1, z1 with x0 < x1 and z0 < z1


@dataclass(frozen=True)
class Material:
    """A surface: base colour (RGB in 0..1), a procedural pattern and its period in metres."""

    colour: Colour
    pattern: str = "plain"
    scale: float = 0.5

    def to_json(self) -> dict[str, Any]:
        return {"colour": list(self.colour), "pattern": self.pattern, "scale": self.scale}


@dataclass(frozen=True)
class RoomSpec:
    """An axis-aligned rectangular room; ``bounds`` run along the wall centre lines."""

    room_id: int
    kind: str
    bounds: Rect
    floor: Material
    wall: Material

    @property
    def width(self) -> float:
        return self.bounds[2] - self.bounds[0]

    @property
    def depth(self) -> float:
        return self.bounds[3] - self.bounds[1]

    @property
    def area(self) -> float:
        return self.width * self.depth

    @property
    def center(self) -> tuple[float, float]:
        x0, z0, x1, z1 = self.bounds
        return ((x0 + x1) / 2.0, (z0 + z1) / 2.0)

    def contains(self, x: float, z: float, margin: float = 0.0) -> bool:
        x0, z0, x1, z1 = self.bounds
        return x0 + margin <= x <= x1 - margin and z0 + margin <= z <= z1 - margin

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.room_id,
            "kind": self.kind,
            "bounds": list(self.bounds),
            "floor": self.floor.to_json(),
            "wall": self.wall.to_json(),
        }


@dataclass(frozen=True)
class DoorSpec:
    """A doorway (an opening with a frame, no door leaf) in the wall between two rooms.

    ``axis`` is the direction the wall runs: ``"x"`` for a wall along x (at constant z, so the
    passage goes along z), ``"z"`` for a wall along z (at constant x). ``center`` is on the
    wall's centre line; ``width`` is the clear opening.
    """

    door_id: int
    rooms: tuple[int, int]
    center: tuple[float, float]
    axis: str
    width: float = 1.0
    height: float = 2.1

    @property
    def span(self) -> tuple[float, float]:
        """The opening along the wall: (start, end) in x for axis "x", in z for axis "z"."""
        c = self.center[0] if self.axis == "x" else self.center[1]
        return (c - self.width / 2.0, c + self.width / 2.0)

    @property
    def wall_coordinate(self) -> float:
        """The constant coordinate of the wall line (z for axis "x", x for axis "z")."""
        return self.center[1] if self.axis == "x" else self.center[0]

    def normal(self) -> tuple[float, float]:
        """Unit (dx, dz) across the doorway (from one side to the other)."""
        return (0.0, 1.0) if self.axis == "x" else (1.0, 0.0)

    def probe_points(self, offset: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """Points ``offset`` metres either side of the doorway centre, across the wall."""
        nx, nz = self.normal()
        cx, cz = self.center
        return ((cx - nx * offset, cz - nz * offset), (cx + nx * offset, cz + nz * offset))

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.door_id,
            "rooms": list(self.rooms),
            "center": list(self.center),
            "axis": self.axis,
            "width": self.width,
            "height": self.height,
        }


@dataclass(frozen=True)
class ObjectSpec:
    """A piece of furniture: an instance of a catalogue class.

    ``position`` is the centre of its footprint at its base (y = 0 for floor-standing,
    higher for wall-mounted or stacked objects); ``size`` is (width along local x, height,
    depth along local z) before the yaw is applied.
    """

    object_id: int
    category: str
    room_id: int
    position: Vec3
    size: Vec3
    yaw: float
    colour: Colour
    variant: int = 0

    def footprint(self) -> Rect:
        """World-space floor rectangle (x0, z0, x1, z1) of the object's bounding box."""
        sx, _, sz = self.size
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        hx = (sx * c + sz * s) / 2.0
        hz = (sx * s + sz * c) / 2.0
        x, _, z = self.position
        return (x - hx, z - hz, x + hx, z + hz)

    def front(self) -> tuple[float, float]:
        """Unit (dx, dz) the object's front faces (heading convention)."""
        return (-math.sin(self.yaw), -math.cos(self.yaw))

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.object_id,
            "category": self.category,
            "room": self.room_id,
            "position": list(self.position),
            "size": list(self.size),
            "yaw": self.yaw,
            "colour": list(self.colour),
            "variant": self.variant,
        }


@dataclass(frozen=True)
class HouseSpec:
    """One single-floor house: rooms on a plan, doorways between them, furniture."""

    house_id: str
    seed: int
    rooms: tuple[RoomSpec, ...]
    doors: tuple[DoorSpec, ...]
    objects: tuple[ObjectSpec, ...] = ()
    wall_height: float = 2.6
    wall_thickness: float = 0.1
    version: int = SPEC_VERSION

    @property
    def scene_id(self) -> str:
        """The episode ``scene_id`` of this house: ``house/<house_id>``."""
        return f"house/{self.house_id}"

    def bounds(self) -> Rect:
        """The footprint (x0, z0, x1, z1) along the outer walls' centre lines."""
        return (
            min(r.bounds[0] for r in self.rooms),
            min(r.bounds[1] for r in self.rooms),
            max(r.bounds[2] for r in self.rooms),
            max(r.bounds[3] for r in self.rooms),
        )

    def room(self, room_id: int) -> RoomSpec:
        for r in self.rooms:
            if r.room_id == room_id:
                return r
        raise KeyError(f"house {self.house_id} has no room {room_id}")

    def room_at(self, x: float, z: float) -> RoomSpec | None:
        """The room whose rectangle contains (x, z); on a shared edge, the lower id."""
        for r in self.rooms:
            if r.contains(x, z):
                return r
        return None

    def doors_of(self, room_id: int) -> tuple[DoorSpec, ...]:
        return tuple(d for d in self.doors if room_id in d.rooms)

    def objects_in(self, room_id: int) -> tuple[ObjectSpec, ...]:
        return tuple(o for o in self.objects if o.room_id == room_id)

    def neighbours(self, room_id: int) -> tuple[int, ...]:
        """Rooms reachable from ``room_id`` through one doorway."""
        out = []
        for d in self.doors_of(room_id):
            a, b = d.rooms
            out.append(b if a == room_id else a)
        return tuple(sorted(set(out)))

    def with_objects(self, objects: Iterable[ObjectSpec]) -> HouseSpec:
        return HouseSpec(
            self.house_id,
            self.seed,
            self.rooms,
            self.doors,
            tuple(objects),
            self.wall_height,
            self.wall_thickness,
            self.version,
        )

    # -- JSON -------------------------------------------------------------------------------

    def to_json(self) -> dict[str, Any]:
        return {
            "format": SPEC_FORMAT,
            "version": self.version,
            "house_id": self.house_id,
            "seed": self.seed,
            "wall_height": self.wall_height,
            "wall_thickness": self.wall_thickness,
            "rooms": [r.to_json() for r in self.rooms],
            "doors": [d.to_json() for d in self.doors],
            "objects": [o.to_json() for o in self.objects],
        }

    def dumps(self) -> str:
        return json.dumps(self.to_json(), separators=(",", ":"))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.dumps() + "\n", encoding="utf-8")
        return path

    @classmethod
    def from_json(cls, data: Any, *, source: object = "<house spec>") -> HouseSpec:
        """Parse and validate; a bad document raises EnvError naming the source and field."""
        return _Parser(source).house(data)

    @classmethod
    def loads(cls, text: str, *, source: object = "<house spec>") -> HouseSpec:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise EnvError(
                f"{where(source, line=exc.lineno)}: not valid JSON ({exc.msg}); "
                "a house spec is the JSON that HouseSpec.save writes"
            ) from exc
        return cls.from_json(data, source=source)

    @classmethod
    def load(cls, path: str | Path) -> HouseSpec:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError as exc:
            raise EnvError(f"{path}: house spec not found") from exc
        except OSError as exc:
            raise EnvError(f"{path}: cannot read house spec ({exc})") from exc
        return cls.loads(text, source=path)


def load_spec(path: str | Path) -> HouseSpec:
    """Read a house spec JSON file (``HouseSpec.load``)."""
    return HouseSpec.load(path)


def save_spec(spec: HouseSpec, path: str | Path) -> Path:
    """Write a house spec JSON file (``HouseSpec.save``)."""
    return spec.save(path)


class _Parser:
    """Validating reader: every error names the source, the field and what was expected."""

    def __init__(self, source: object) -> None:
        self.source = source

    def fail(self, field: str, problem: str) -> EnvError:
        return EnvError(f"{where(self.source, field=field)}: {problem}")

    def get(self, obj: Mapping[str, Any], key: str, field: str) -> Any:
        if not isinstance(obj, Mapping):
            raise self.fail(field.rsplit(".", 1)[0] or field, "expected a JSON object")
        if key not in obj:
            raise self.fail(field, "missing")
        return obj[key]

    def number(self, value: Any, field: str, *, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(field, f"expected a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v) or (positive and v <= 0):
            raise self.fail(
                field, f"expected a {'positive ' if positive else ''}finite number, got {value!r}"
            )
        return v

    def integer(self, value: Any, field: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field, f"expected an integer, got {value!r}")
        return int(value)

    def string(self, value: Any, field: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(field, f"expected a non-empty string, got {value!r}")
        return value

    def numbers(self, value: Any, n: int, field: str) -> tuple[float, ...]:
        if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != n:
            raise self.fail(field, f"expected a list of {n} numbers, got {value!r}")
        return tuple(self.number(v, f"{field}[{i}]") for i, v in enumerate(value))

    def pair(self, value: Any, field: str) -> tuple[float, float]:
        a, b = self.numbers(value, 2, field)
        return a, b

    def triple(self, value: Any, field: str) -> tuple[float, float, float]:
        a, b, c = self.numbers(value, 3, field)
        return a, b, c

    def rect(self, value: Any, field: str) -> Rect:
        x0, z0, x1, z1 = self.numbers(value, 4, field)
        return x0, z0, x1, z1

    def material(self, obj: Any, field: str) -> Material:
        colour = self.triple(self.get(obj, "colour", f"{field}.colour"), f"{field}.colour")
        if not all(0.0 <= c <= 1.0 for c in colour):
            raise self.fail(f"{field}.colour", f"colour components must be in 0..1, got {colour}")
        pattern = self.string(obj.get("pattern", "plain"), f"{field}.pattern")
        if pattern not in PATTERNS:
            raise self.fail(
                f"{field}.pattern", f"unknown pattern {pattern!r}; known: {', '.join(PATTERNS)}"
            )
        scale = self.number(obj.get("scale", 0.5), f"{field}.scale", positive=True)
        return Material(colour, pattern, scale)

    def room(self, obj: Any, field: str) -> RoomSpec:
        rid = self.integer(self.get(obj, "id", f"{field}.id"), f"{field}.id")
        kind = self.string(self.get(obj, "kind", f"{field}.kind"), f"{field}.kind")
        b = self.rect(self.get(obj, "bounds", f"{field}.bounds"), f"{field}.bounds")
        if not (b[0] < b[2] and b[1] < b[3]):
            raise self.fail(
                f"{field}.bounds",
                f"expected [x0, z0, x1, z1] with x0 < x1 and z0 < z1, got {list(b)}",
            )
        floor = self.material(self.get(obj, "floor", f"{field}.floor"), f"{field}.floor")
        wall = self.material(self.get(obj, "wall", f"{field}.wall"), f"{field}.wall")
        return RoomSpec(rid, kind, b, floor, wall)

    def door(self, obj: Any, field: str, room_ids: set[int]) -> DoorSpec:
        did = self.integer(self.get(obj, "id", f"{field}.id"), f"{field}.id")
        rooms_raw = self.get(obj, "rooms", f"{field}.rooms")
        if not isinstance(rooms_raw, Sequence) or len(rooms_raw) != 2:
            raise self.fail(f"{field}.rooms", f"expected two room ids, got {rooms_raw!r}")
        rooms = (
            self.integer(rooms_raw[0], f"{field}.rooms[0]"),
            self.integer(rooms_raw[1], f"{field}.rooms[1]"),
        )
        for i, r in enumerate(rooms):
            if r not in room_ids:
                raise self.fail(f"{field}.rooms[{i}]", f"no room with id {r}")
        center = self.pair(self.get(obj, "center", f"{field}.center"), f"{field}.center")
        axis = self.get(obj, "axis", f"{field}.axis")
        if axis not in ("x", "z"):
            raise self.fail(f"{field}.axis", f"expected 'x' or 'z', got {axis!r}")
        width = self.number(obj.get("width", 1.0), f"{field}.width", positive=True)
        height = self.number(obj.get("height", 2.1), f"{field}.height", positive=True)
        return DoorSpec(did, rooms, center, axis, width, height)

    def object(self, obj: Any, field: str, room_ids: set[int]) -> ObjectSpec:
        oid = self.integer(self.get(obj, "id", f"{field}.id"), f"{field}.id")
        category = self.string(self.get(obj, "category", f"{field}.category"), f"{field}.category")
        room = self.integer(self.get(obj, "room", f"{field}.room"), f"{field}.room")
        if room not in room_ids:
            raise self.fail(f"{field}.room", f"no room with id {room}")
        pos = self.triple(self.get(obj, "position", f"{field}.position"), f"{field}.position")
        size = self.triple(self.get(obj, "size", f"{field}.size"), f"{field}.size")
        if not all(s > 0 for s in size):
            raise self.fail(f"{field}.size", f"sizes must be positive, got {list(size)}")
        yaw = self.number(obj.get("yaw", 0.0), f"{field}.yaw")
        colour = self.triple(self.get(obj, "colour", f"{field}.colour"), f"{field}.colour")
        variant = self.integer(obj.get("variant", 0), f"{field}.variant")
        return ObjectSpec(oid, category, room, pos, size, yaw, colour, variant)

    def house(self, data: Any) -> HouseSpec:
        if not isinstance(data, Mapping):
            raise self.fail("<root>", "expected a JSON object (a house spec)")
        fmt = data.get("format", SPEC_FORMAT)
        if fmt != SPEC_FORMAT:
            raise self.fail("format", f"expected {SPEC_FORMAT!r}, got {fmt!r}")
        version = self.integer(data.get("version", SPEC_VERSION), "version")
        if version > SPEC_VERSION:
            raise self.fail(
                "version",
                f"version {version} is newer than this himemvln "
                f"reads ({SPEC_VERSION}); upgrade himemvln",
            )
        house_id = self.string(self.get(data, "house_id", "house_id"), "house_id")
        seed = self.integer(data.get("seed", 0), "seed")
        wall_height = self.number(data.get("wall_height", 2.6), "wall_height", positive=True)
        wall_t = self.number(data.get("wall_thickness", 0.1), "wall_thickness", positive=True)
        rooms_raw = self.get(data, "rooms", "rooms")
        if not isinstance(rooms_raw, list) or not rooms_raw:
            raise self.fail("rooms", "expected a non-empty list of rooms")
        rooms = tuple(self.room(r, f"rooms[{i}]") for i, r in enumerate(rooms_raw))
        ids = [r.room_id for r in rooms]
        if len(set(ids)) != len(ids):
            raise self.fail("rooms", f"room ids must be unique, got {ids}")
        room_ids = set(ids)
        doors_raw = data.get("doors", [])
        if not isinstance(doors_raw, list):
            raise self.fail("doors", "expected a list")
        doors = tuple(self.door(d, f"doors[{i}]", room_ids) for i, d in enumerate(doors_raw))
        objects_raw = data.get("objects", [])
        if not isinstance(objects_raw, list):
            raise self.fail("objects", "expected a list")
        objects = tuple(
            self.object(o, f"objects[{i}]", room_ids) for i, o in enumerate(objects_raw)
        )
        return HouseSpec(house_id, seed, rooms, doors, objects, wall_height, wall_t, version)
