"""Triangle geometry of a house: walls, door frames, floors, ceilings and furniture.

A :class:`HouseMesh` is a flat triangle soup with per-face colour, procedural pattern,
instance id and a label table (id -> :class:`ObjectLabel`). Ids: 0 is "nothing" (a ray that
hits nothing); then, room by room, the floor, the ceiling and the walls as seen from that room
(category "floor", "ceiling", "wall", room = the room's kind, instance = the room id); the
outside of the outer walls; each doorway's frame ("doorway", instance = door id); and each
piece of furniture (its class, its room's kind, instance = object id). Ids follow the spec's
order, so one spec always gives the same ids.

``export_glb`` writes the mesh as one glTF node per instance id, with the id and label in the
node mesh's ``extras`` and the whole label table in the scene's ``extras`` (and a
``.labels.json`` sidecar), so a loader can recover the id of every face (``load_glb``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from himemvln.core import NO_LABEL, ObjectLabel
from himemvln.envs.house.catalogue import CATALOGUE
from himemvln.envs.house.spec import PATTERNS, HouseSpec, ObjectSpec
from himemvln.envs.house.walls import Box, door_frame_boxes, wall_boxes
from himemvln.errors import EnvError

PATTERN_IDS: dict[str, int] = {name: i for i, name in enumerate(PATTERNS)}
CEILING_COLOUR = (0.95, 0.95, 0.94)
EXTERIOR_COLOUR = (0.55, 0.55, 0.55)
FRAME_COLOUR = (0.58, 0.42, 0.28)

Colour = tuple[float, float, float]
# A furniture part: shape ("box", "cyl" upright cylinder, "cylz" cylinder along local z,
# "sphere"), centre and size in the object's local frame, colour.
Part = tuple[str, tuple[float, float, float], tuple[float, float, float], Colour]


@dataclass(frozen=True, eq=False)
class HouseMesh:
    """Triangle soup with per-face attributes (arrays are read-only by convention)."""

    triangles: np.ndarray  # float32 [F, 3, 3]
    normals: np.ndarray  # float32 [F, 3], unit, from the triangle winding
    colours: np.ndarray  # float32 [F, 3] in 0..1
    patterns: np.ndarray  # uint8 [F] (PATTERN_IDS)
    pattern_scales: np.ndarray  # float32 [F] metres
    instance_ids: np.ndarray  # int32 [F]
    labels: dict[int, ObjectLabel]
    house_id: str = ""

    @property
    def num_faces(self) -> int:
        return int(self.triangles.shape[0])


# -- unit templates --------------------------------------------------------------------------


def _box_template() -> np.ndarray:
    """12 triangles of the unit cube centred at the origin, wound outward."""
    v = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    # vertex index = 4*ix + 2*iy + iz
    quads = [
        (0, 1, 3, 2),
        (4, 6, 7, 5),  # -x, +x
        (0, 4, 5, 1),
        (2, 3, 7, 6),  # -y, +y
        (0, 2, 6, 4),
        (1, 5, 7, 3),  # -z, +z
    ]
    tris = []
    for a, b, c, d in quads:
        tris += [(a, b, c), (a, c, d)]
    return v[np.array(tris)]


def _cylinder_template(sections: int = 12) -> np.ndarray:
    """Upright unit cylinder (diameter 1, height 1, centred), wound outward."""
    ang = np.linspace(0, 2 * math.pi, sections, endpoint=False)
    ring = np.stack([0.5 * np.cos(ang), np.zeros(sections), 0.5 * np.sin(ang)], axis=1)
    lo, hi = ring + [0, -0.5, 0], ring + [0, 0.5, 0]
    tris = []
    for i in range(sections):
        j = (i + 1) % sections
        tris += [(lo[i], hi[j], lo[j]), (lo[i], hi[i], hi[j])]
        tris += [((0, 0.5, 0), hi[j], hi[i]), ((0, -0.5, 0), lo[i], lo[j])]
    return np.array(tris, dtype=np.float64)


def _sphere_template() -> np.ndarray:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=1, radius=0.5)
    return np.asarray(s.vertices)[np.asarray(s.faces)]


_TEMPLATES: dict[str, np.ndarray] = {}


def _template(kind: str) -> np.ndarray:
    if kind not in _TEMPLATES:
        if kind == "box":
            _TEMPLATES[kind] = _box_template()
        elif kind == "cyl":
            _TEMPLATES[kind] = _cylinder_template()
        elif kind == "cylz":  # axis along z: rotate the upright one (y -> z)
            t = _cylinder_template()
            _TEMPLATES[kind] = np.stack([t[..., 0], -t[..., 2], t[..., 1]], axis=-1)
        elif kind == "sphere":
            _TEMPLATES[kind] = _sphere_template()
        else:
            raise ValueError(f"unknown part shape {kind!r}")
    return _TEMPLATES[kind]


# -- furniture shapes ------------------------------------------------------------------------


def _shade(c: Colour, k: float) -> Colour:
    return (min(c[0] * k, 1.0), min(c[1] * k, 1.0), min(c[2] * k, 1.0))


def _legs(w: float, d: float, h: float, t: float, c: Colour, inset: float = 0.04) -> list[Part]:
    out: list[Part] = []
    for sx in (-1, 1):
        for sz in (-1, 1):
            out.append(
                (
                    "box",
                    (sx * (w / 2 - inset - t / 2), h / 2, sz * (d / 2 - inset - t / 2)),
                    (t, h, t),
                    c,
                )
            )
    return out


def _table(w: float, h: float, d: float, c: Colour) -> list[Part]:
    top = 0.04
    return [("box", (0, h - top / 2, 0), (w, top, d), c)] + _legs(
        w, d, h - top, 0.05, _shade(c, 0.8)
    )


def _desk(w: float, h: float, d: float, c: Colour) -> list[Part]:
    top = 0.04
    return [
        ("box", (0, h - top / 2, 0), (w, top, d), c),
        ("box", (-w / 2 + 0.2, (h - top) / 2, 0), (0.38, h - top, d - 0.04), _shade(c, 0.85)),
        ("box", (w / 2 - 0.03, (h - top) / 2, 0), (0.04, h - top, d - 0.04), _shade(c, 0.85)),
        ("box", (0.1, h + 0.2, d / 2 - 0.15), (0.5, 0.32, 0.03), (0.1, 0.1, 0.12)),  # monitor
    ]


def _chair(w: float, h: float, d: float, c: Colour) -> list[Part]:
    seat = 0.46
    return [
        ("box", (0, seat - 0.025, 0), (w, 0.05, d), c),
        ("box", (0, (seat + h) / 2, d / 2 - 0.03), (w, h - seat, 0.05), c),
    ] + _legs(w, d, seat - 0.05, 0.04, _shade(c, 0.8), 0.02)


def _office_chair(w: float, h: float, d: float, c: Colour) -> list[Part]:
    dark = (0.12, 0.12, 0.13)
    return [
        ("cyl", (0, 0.04, 0), (w * 0.9, 0.06, d * 0.9), dark),
        ("cyl", (0, 0.25, 0), (0.06, 0.4, 0.06), dark),
        ("box", (0, 0.49, 0), (w * 0.85, 0.08, d * 0.85), c),
        ("box", (0, 0.8, d / 2 - 0.06), (w * 0.8, 0.5, 0.06), c),
    ]


def _sofa(w: float, h: float, d: float, c: Colour) -> list[Part]:
    arm = 0.18
    return [
        ("box", (0, 0.22, 0), (w, 0.44, d), c),
        ("box", (0, 0.48, -0.05), (w - 2 * arm, 0.1, d - 0.25), _shade(c, 1.12)),  # cushion
        ("box", (0, (0.44 + h) / 2, d / 2 - 0.11), (w, h - 0.44, 0.22), _shade(c, 0.92)),
        ("box", (-w / 2 + arm / 2, 0.6, 0), (arm, 0.32, d), _shade(c, 0.9)),
        ("box", (w / 2 - arm / 2, 0.6, 0), (arm, 0.32, d), _shade(c, 0.9)),
    ]


def _bed(w: float, h: float, d: float, c: Colour) -> list[Part]:
    wood = (0.45, 0.32, 0.2)
    return [
        ("box", (0, 0.17, 0), (w, 0.34, d), wood),
        ("box", (0, 0.44, -0.03), (w - 0.06, 0.2, d - 0.1), (0.94, 0.94, 0.92)),  # mattress
        ("box", (0, 0.55, -0.25), (w - 0.04, 0.04, d * 0.7), c),  # blanket
        ("box", (0, h / 2, d / 2 - 0.03), (w, h, 0.06), wood),  # headboard
        ("box", (0, 0.6, d / 2 - 0.3), (w * 0.8, 0.1, 0.35), (0.97, 0.97, 0.97)),  # pillow
    ]


def _cabinet(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, h / 2, 0), (w, h, d), c),
        ("box", (-0.08, h * 0.6, -d / 2 - 0.01), (0.02, 0.12, 0.02), (0.7, 0.7, 0.72)),
        ("box", (0.08, h * 0.6, -d / 2 - 0.01), (0.02, 0.12, 0.02), (0.7, 0.7, 0.72)),
    ]


def _low_cabinet(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, h / 2 + 0.03, 0), (w, h - 0.06, d), c),
        ("box", (0, 0.015, 0), (w - 0.06, 0.03, d - 0.06), _shade(c, 0.6)),
        ("box", (0, h * 0.6, -d / 2 - 0.01), (w * 0.4, 0.02, 0.02), (0.7, 0.7, 0.72)),
    ]


def _wardrobe(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, h / 2, 0), (w, h, d), c),
        ("box", (0, h / 2, -d / 2 - 0.005), (0.01, h - 0.1, 0.01), _shade(c, 0.6)),
        ("box", (-0.06, h * 0.5, -d / 2 - 0.015), (0.02, 0.25, 0.02), (0.7, 0.7, 0.72)),
        ("box", (0.06, h * 0.5, -d / 2 - 0.015), (0.02, 0.25, 0.02), (0.7, 0.7, 0.72)),
    ]


def _dresser(w: float, h: float, d: float, c: Colour) -> list[Part]:
    out: list[Part] = [("box", (0, h / 2, 0), (w, h, d), c)]
    for k in range(3):
        y = h * (k + 0.5) / 3
        out.append(("box", (0, y, -d / 2 - 0.01), (w * 0.3, 0.025, 0.02), _shade(c, 0.55)))
    return out


def _bookshelf(w: float, h: float, d: float, c: Colour) -> list[Part]:
    out: list[Part] = [
        ("box", (-w / 2 + 0.02, h / 2, 0), (0.04, h, d), c),
        ("box", (w / 2 - 0.02, h / 2, 0), (0.04, h, d), c),
        ("box", (0, h / 2, d / 2 - 0.01), (w, h, 0.02), _shade(c, 0.8)),
    ]
    shelves = max(2, int(h / 0.38))
    book_colours = ((0.6, 0.15, 0.1), (0.15, 0.3, 0.55), (0.85, 0.75, 0.3), (0.2, 0.45, 0.25))
    for k in range(shelves + 1):
        y = k * (h - 0.02) / shelves + 0.01
        out.append(("box", (0, y, 0), (w - 0.08, 0.02, d), c))
        if k < shelves:
            bh = min(0.28, (h - 0.02) / shelves - 0.05)
            bc = book_colours[k % len(book_colours)]
            out.append(("box", (-w * 0.12, y + 0.01 + bh / 2, 0.02), (w * 0.55, bh, d * 0.75), bc))
    return out


def _fridge(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, h / 2, 0), (w, h, d), c),
        ("box", (0, h * 0.68, -d / 2 - 0.003), (w - 0.02, 0.01, 0.01), _shade(c, 0.6)),
        ("box", (w / 2 - 0.08, h * 0.8, -d / 2 - 0.025), (0.025, 0.3, 0.03), (0.6, 0.6, 0.62)),
        ("box", (w / 2 - 0.08, h * 0.45, -d / 2 - 0.025), (0.025, 0.3, 0.03), (0.6, 0.6, 0.62)),
    ]


def _stove(w: float, h: float, d: float, c: Colour) -> list[Part]:
    out: list[Part] = [
        ("box", (0, (h - 0.02) / 2, 0), (w, h - 0.02, d), c),
        ("box", (0, h - 0.01, 0), (w, 0.02, d), (0.08, 0.08, 0.09)),
        ("box", (0, h * 0.45, -d / 2 - 0.005), (w * 0.8, h * 0.45, 0.01), (0.15, 0.15, 0.16)),
    ]
    for sx in (-1, 1):
        for sz in (-1, 1):
            out.append(
                ("cyl", (sx * w / 4, h + 0.005, sz * d / 4), (0.16, 0.012, 0.16), (0.3, 0.3, 0.32))
            )
    return out


def _sink(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, (h - 0.04) / 2, 0), (w, h - 0.04, d), c),
        ("box", (0, h - 0.02, 0), (w, 0.04, d), (0.85, 0.85, 0.86)),
        ("box", (0, h + 0.005, -0.03), (w * 0.55, 0.012, d * 0.55), (0.55, 0.57, 0.6)),
        ("cyl", (0, h + 0.12, d / 2 - 0.08), (0.04, 0.24, 0.04), (0.75, 0.76, 0.78)),
    ]


def _counter(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, (h - 0.04) / 2, 0.01), (w, h - 0.04, d - 0.02), c),
        ("box", (0, h - 0.02, 0), (w, 0.04, d), (0.3, 0.3, 0.3)),
        ("box", (0, h * 0.55, -d / 2 - 0.005), (0.01, h * 0.7, 0.01), _shade(c, 0.6)),
    ]


def _tv(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, 0.01, 0), (w * 0.35, 0.02, 0.2), (0.1, 0.1, 0.1)),
        ("box", (0, 0.08, 0), (0.05, 0.14, 0.04), (0.1, 0.1, 0.1)),
        ("box", (0, 0.12 + h / 2, 0), (w, h, d), (0.1, 0.1, 0.1)),
        ("box", (0, 0.12 + h / 2, -d / 2 - 0.002), (w - 0.04, h - 0.04, 0.004), c),
    ]


def _rug(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, h / 2, 0), (w, h, d), c),
        ("box", (0, h + 0.0005, 0), (w * 0.8, 0.001, d * 0.75), _shade(c, 1.25)),
    ]


def _plant(w: float, h: float, d: float, c: Colour) -> list[Part]:
    pot = min(0.4, h * 0.3)
    return [
        ("cyl", (0, pot / 2, 0), (w * 0.6, pot, d * 0.6), (0.6, 0.35, 0.25)),
        ("sphere", (0, pot + (h - pot) * 0.5, 0), (w, h - pot, d), c),
        (
            "sphere",
            (w * 0.15, pot + (h - pot) * 0.75, -d * 0.1),
            (w * 0.7, (h - pot) * 0.5, d * 0.7),
            _shade(c, 1.2),
        ),
    ]


def _floor_lamp(w: float, h: float, d: float, c: Colour) -> list[Part]:
    metal = (0.3, 0.3, 0.32)
    return [
        ("cyl", (0, 0.015, 0), (w * 0.7, 0.03, d * 0.7), metal),
        ("cyl", (0, h * 0.42, 0), (0.03, h * 0.8, 0.03), metal),
        ("cyl", (0, h - 0.15, 0), (w, 0.3, d), c),
    ]


def _piano(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, (h + 0.3) / 2, 0.1), (w, h - 0.3, d - 0.2), c),
        ("box", (0, 0.72, -d / 2 + 0.1), (w - 0.1, 0.05, 0.2), (0.95, 0.95, 0.93)),
        ("box", (0, 0.68, -d / 2 + 0.1), (w, 0.04, 0.22), c),
        ("box", (-w / 2 + 0.05, 0.34, -d / 2 + 0.1), (0.05, 0.68, 0.05), c),
        ("box", (w / 2 - 0.05, 0.34, -d / 2 + 0.1), (0.05, 0.68, 0.05), c),
        ("box", (0, 0.15, 0.1), (w, 0.3, d - 0.2), c),
    ]


def _fireplace(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, h / 2, 0.05), (w, h, d - 0.1), c),
        ("box", (0, h - 0.04, 0), (w + 0.1, 0.08, d), _shade(c, 0.8)),
        ("box", (0, h * 0.3, -d / 2 + 0.045), (w * 0.55, h * 0.5, 0.02), (0.08, 0.06, 0.05)),
        ("box", (0, 0.12, -d / 2 + 0.05), (w * 0.3, 0.06, 0.03), (0.9, 0.45, 0.1)),
    ]


def _mirror(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, h / 2, 0), (w, h, d), (0.5, 0.4, 0.3)),
        ("box", (0, h / 2, -d / 2 - 0.003), (w - 0.06, h - 0.06, 0.006), c),
    ]


def _painting(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, h / 2, 0), (w, h, d), (0.2, 0.15, 0.1)),
        ("box", (0, h / 2, -d / 2 - 0.003), (w - 0.08, h - 0.08, 0.006), c),
        ("box", (-w * 0.12, h * 0.45, -d / 2 - 0.007), (w * 0.3, h * 0.35, 0.004), _shade(c, 0.55)),
    ]


def _toilet(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, 0.2, -0.05), (w * 0.8, 0.4, d * 0.6), c),
        ("box", (0, 0.41, -0.06), (w, 0.03, d * 0.7), _shade(c, 0.95)),
        ("box", (0, (0.4 + h) / 2, d / 2 - 0.1), (w, h - 0.4, 0.2), c),
    ]


def _bathtub(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, h / 2, 0), (w, h, d), c),
        ("box", (0, h + 0.001, 0), (w - 0.12, 0.002, d - 0.12), (0.7, 0.78, 0.82)),
        ("cyl", (w / 2 - 0.15, h + 0.1, d / 2 - 0.05), (0.04, 0.2, 0.04), (0.75, 0.76, 0.78)),
    ]


def _shower(w: float, h: float, d: float, c: Colour) -> list[Part]:
    glass = c
    return [
        ("box", (0, 0.05, 0), (w, 0.1, d), (0.93, 0.93, 0.93)),
        ("box", (0, h / 2, -d / 2 + 0.01), (w, h, 0.02), glass),
        ("box", (-w / 2 + 0.01, h / 2, 0), (0.02, h, d), glass),
        ("cyl", (0, h - 0.2, d / 2 - 0.08), (0.15, 0.02, 0.15), (0.75, 0.76, 0.78)),
    ]


def _washing_machine(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("box", (0, h / 2, 0), (w, h, d), c),
        ("cylz", (0, h * 0.45, -d / 2 - 0.01), (w * 0.6, w * 0.6, 0.02), (0.3, 0.32, 0.35)),
        ("box", (0, h - 0.08, -d / 2 - 0.005), (w * 0.8, 0.08, 0.01), (0.6, 0.6, 0.62)),
    ]


def _trash_can(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("cyl", (0, h / 2, 0), (w, h, d), c),
        ("cyl", (0, h + 0.01, 0), (w * 1.04, 0.02, d * 1.04), _shade(c, 0.7)),
    ]


def _coat_rack(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return [
        ("cyl", (0, 0.02, 0), (w, 0.04, d), c),
        ("cyl", (0, h / 2, 0), (0.04, h, 0.04), c),
        ("box", (0, h - 0.15, 0), (w * 0.8, 0.03, 0.03), c),
        ("box", (0, h - 0.15, 0), (0.03, 0.03, d * 0.8), c),
        ("box", (0.12, h - 0.45, 0), (0.2, 0.5, 0.12), (0.25, 0.3, 0.5)),
    ]  # a coat


def _armchair(w: float, h: float, d: float, c: Colour) -> list[Part]:
    return _sofa(w, h, d, c)


SHAPES: dict[str, Callable[[float, float, float, Colour], list[Part]]] = {
    "table": _table,
    "desk": _desk,
    "chair": _chair,
    "office_chair": _office_chair,
    "sofa": _sofa,
    "armchair": _armchair,
    "bed": _bed,
    "cabinet": _cabinet,
    "low_cabinet": _low_cabinet,
    "wardrobe": _wardrobe,
    "dresser": _dresser,
    "bookshelf": _bookshelf,
    "fridge": _fridge,
    "stove": _stove,
    "sink": _sink,
    "counter": _counter,
    "tv": _tv,
    "rug": _rug,
    "plant": _plant,
    "floor_lamp": _floor_lamp,
    "piano": _piano,
    "fireplace": _fireplace,
    "mirror": _mirror,
    "painting": _painting,
    "toilet": _toilet,
    "bathtub": _bathtub,
    "shower": _shower,
    "washing_machine": _washing_machine,
    "trash_can": _trash_can,
    "coat_rack": _coat_rack,
}


def object_parts(obj: ObjectSpec) -> list[Part]:
    """The parts of one object in its local frame (front = local -z)."""
    cls = CATALOGUE.get(obj.category)
    shape = SHAPES[cls.shape] if cls is not None else None
    w, h, d = obj.size
    if shape is None:  # a category this version does not know: a plain box
        return [("box", (0.0, h / 2, 0.0), (w, h, d), obj.colour)]
    return shape(w, h, d, obj.colour)


# -- assembly --------------------------------------------------------------------------------


class _Builder:
    def __init__(self) -> None:
        self.tris: list[np.ndarray] = []
        self.colours: list[np.ndarray] = []
        self.patterns: list[np.ndarray] = []
        self.scales: list[np.ndarray] = []
        self.ids: list[np.ndarray] = []

    def add(
        self,
        tris: np.ndarray,
        colour: Colour | np.ndarray,
        inst: int,
        pattern: str = "plain",
        scale: float = 0.5,
    ) -> None:
        n = len(tris)
        self.tris.append(np.asarray(tris, dtype=np.float64))
        col = np.asarray(colour, dtype=np.float32)
        self.colours.append(np.broadcast_to(col, (n, 3)) if col.ndim == 1 else col)
        self.patterns.append(np.full(n, PATTERN_IDS[pattern], np.uint8))
        self.scales.append(np.full(n, scale, np.float32))
        self.ids.append(np.full(n, inst, np.int32))

    def build(self, labels: dict[int, ObjectLabel], house_id: str) -> HouseMesh:
        tris = np.concatenate(self.tris).astype(np.float32)
        n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        keep = norm[:, 0] > 1e-12
        n = (n / np.where(norm > 0, norm, 1.0)).astype(np.float32)
        return HouseMesh(
            triangles=np.ascontiguousarray(tris[keep]),
            normals=n[keep],
            colours=np.concatenate(self.colours).astype(np.float32)[keep],
            patterns=np.concatenate(self.patterns)[keep],
            pattern_scales=np.concatenate(self.scales)[keep],
            instance_ids=np.concatenate(self.ids)[keep],
            labels=labels,
            house_id=house_id,
        )


def _box_tris(box: Box) -> np.ndarray:
    lo, hi = np.array(box.lo), np.array(box.hi)
    return _template("box") * (hi - lo) + (lo + hi) / 2


def _quad(x0: float, z0: float, x1: float, z1: float, y: float, up: bool) -> np.ndarray:
    a, b, c, d = (x0, y, z0), (x1, y, z0), (x1, y, z1), (x0, y, z1)
    # counter-clockwise seen from above (+y) gives an upward normal
    tris = [(a, d, c), (a, c, b)] if up else [(a, b, c), (a, c, d)]
    return np.array(tris, dtype=np.float64)


def _object_tris(obj: ObjectSpec) -> tuple[np.ndarray, np.ndarray]:
    parts = object_parts(obj)
    tris, cols = [], []
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    # local (x, z) -> world: x' = x c + z s, z' = -x s + z c (the heading convention)
    rot = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])  # row vectors: v @ rot
    for kind, centre, size, colour in parts:
        t = _template(kind) * np.array(size) + np.array(centre)
        tris.append(t)
        cols.append(np.broadcast_to(np.asarray(colour, np.float32), (len(t), 3)))
    local = np.concatenate(tris)
    world = local @ rot + np.array(obj.position)
    return world, np.concatenate(cols)


def _rooms_at(spec: HouseSpec, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Index into ``spec.rooms`` of the first room containing each point, -1 for none."""
    out = np.full(len(x), -1, np.int64)
    for k in range(len(spec.rooms) - 1, -1, -1):  # reversed: the lowest index wins
        x0, z0, x1, z1 = spec.rooms[k].bounds
        out[(x >= x0) & (x <= x1) & (z >= z0) & (z <= z1)] = k
    return out


def build_mesh(spec: HouseSpec) -> HouseMesh:
    """All the triangles of a house, with colours, patterns, instance ids and labels."""
    b = _Builder()
    labels: dict[int, ObjectLabel] = {0: ObjectLabel(NO_LABEL)}
    floor_id: dict[int, int] = {}
    ceil_id: dict[int, int] = {}
    wall_id: dict[int, int] = {}
    next_id = 1
    for r in spec.rooms:
        for table, cat in ((floor_id, "floor"), (ceil_id, "ceiling"), (wall_id, "wall")):
            table[r.room_id] = next_id
            labels[next_id] = ObjectLabel(cat, r.kind, r.room_id)
            next_id += 1
    exterior = next_id
    labels[exterior] = ObjectLabel("wall", None, -1)
    next_id += 1
    door_id = {}
    for d in spec.doors:
        door_id[d.door_id] = next_id
        labels[next_id] = ObjectLabel("doorway", None, d.door_id)
        next_id += 1
    obj_id = {}
    for o in spec.objects:
        obj_id[o.object_id] = next_id
        labels[next_id] = ObjectLabel(o.category, spec.room(o.room_id).kind, o.object_id)
        next_id += 1

    for r in spec.rooms:
        x0, z0, x1, z1 = r.bounds
        b.add(
            _quad(x0, z0, x1, z1, 0.0, up=True),
            r.floor.colour,
            floor_id[r.room_id],
            r.floor.pattern,
            r.floor.scale,
        )
        b.add(_quad(x0, z0, x1, z1, spec.wall_height, up=False), CEILING_COLOUR, ceil_id[r.room_id])

    boxes = wall_boxes(spec)
    if boxes:
        tris = np.concatenate([_box_tris(bx) for bx in boxes])
        n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        # each face belongs to the room just in front of it (a wall segment has constant
        # neighbours, so its centroid decides); top and bottom faces to the room they sit in
        probe = tris.mean(axis=1) + n * 0.03
        room_of = _rooms_at(spec, probe[:, 0], probe[:, 2])
        b.add(tris, EXTERIOR_COLOUR, exterior)
        cols, ids = b.colours[-1].copy(), b.ids[-1]
        pats, scales = b.patterns[-1], b.scales[-1]
        for k, r in enumerate(spec.rooms):
            m = room_of == k
            cols[m] = r.wall.colour
            ids[m] = wall_id[r.room_id]
            pats[m] = PATTERN_IDS[r.wall.pattern]
            scales[m] = r.wall.scale
        b.colours[-1] = cols

    for d in spec.doors:
        tris = np.concatenate([_box_tris(bx) for bx in door_frame_boxes(spec, d)])
        b.add(tris, FRAME_COLOUR, door_id[d.door_id])

    for o in spec.objects:
        tris, cols = _object_tris(o)
        pattern = "carpet" if o.category == "rug" else "plain"
        b.add(tris, cols, obj_id[o.object_id], pattern, 0.05)
    return b.build(labels, spec.house_id)


# -- glb -------------------------------------------------------------------------------------


def _label_json(label: ObjectLabel) -> dict[str, Any]:
    return {"category": label.category, "room": label.room, "instance": label.instance}


def export_glb(spec: HouseSpec, path: str | Path, *, mesh: HouseMesh | None = None) -> Path:
    """Write the house as ``.glb`` (one node per instance id) plus ``<stem>.labels.json``.

    Each node's mesh carries ``extras = {"instance_id", "category", "room", "instance"}``;
    the scene's extras hold ``{"house_id", "labels"}``. ``load_glb`` reads both back.
    """
    import trimesh

    mesh = mesh or build_mesh(spec)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    scene = trimesh.Scene()
    order = np.argsort(mesh.instance_ids, kind="stable")
    ids_sorted = mesh.instance_ids[order]
    bounds = np.flatnonzero(np.diff(ids_sorted)) + 1
    for chunk in np.split(order, bounds):
        if len(chunk) == 0:
            continue
        inst = int(mesh.instance_ids[chunk[0]])
        label = mesh.labels[inst]
        tris = mesh.triangles[chunk].reshape(-1, 3).astype(np.float64)
        f = len(chunk)
        rgba = np.concatenate(
            [
                np.clip(mesh.colours[chunk] * 255 + 0.5, 0, 255).astype(np.uint8),
                np.full((f, 1), 255, np.uint8),
            ],
            axis=1,
        )
        part = trimesh.Trimesh(
            vertices=tris,
            faces=np.arange(3 * f).reshape(f, 3),
            vertex_colors=np.repeat(rgba, 3, axis=0),
            process=False,
        )
        part.metadata.update({"instance_id": inst, **_label_json(label)})
        name = f"inst{inst:05d}_{label.category.replace(' ', '_')}"
        scene.add_geometry(part, geom_name=name, node_name=name)
    table = {str(k): _label_json(v) for k, v in sorted(mesh.labels.items())}
    scene.metadata.update({"house_id": spec.house_id, "labels": table})
    path.write_bytes(scene.export(file_type="glb"))
    sidecar = path.with_name(path.stem + ".labels.json")
    sidecar.write_text(
        json.dumps({"house_id": spec.house_id, "labels": table}) + "\n", encoding="utf-8"
    )
    return path


def load_glb(path: str | Path) -> tuple[Any, np.ndarray, dict[int, ObjectLabel]]:
    """Read an ``export_glb`` file: (one concatenated trimesh, per-face instance ids, labels)."""
    import trimesh

    path = Path(path)
    try:
        scene = trimesh.load(path, force="scene", process=False)
    except Exception as exc:  # trimesh raises many kinds on a bad file
        raise EnvError(f"{path}: cannot read glb ({exc})") from exc
    if not isinstance(scene, trimesh.Scene):  # force="scene" promises one; its type says Geometry
        raise EnvError(f"{path}: trimesh read a {type(scene).__name__}, not a scene")
    meshes, ids = [], []
    for name, geom in scene.geometry.items():
        inst = geom.metadata.get("instance_id")
        if inst is None:  # fall back on the node name written by export_glb
            try:
                inst = int(str(name).split("_", 1)[0].removeprefix("inst"))
            except ValueError as exc:
                raise EnvError(f"{path}: geometry {name!r} has no instance id") from exc
        meshes.append(geom)
        ids.append(np.full(len(geom.faces), int(inst), np.int32))
    table = scene.metadata.get("labels")
    if table is None:
        sidecar = path.with_name(path.stem + ".labels.json")
        if not sidecar.is_file():
            raise EnvError(f"{path}: no label table in the file and no sidecar {sidecar.name}")
        table = json.loads(sidecar.read_text(encoding="utf-8"))["labels"]
    labels = {
        int(k): ObjectLabel(v["category"], v.get("room"), v.get("instance"))
        for k, v in table.items()
    }
    combined = trimesh.util.concatenate(meshes)
    return combined, np.concatenate(ids), labels


__all__ = [
    "HouseMesh",
    "build_mesh",
    "export_glb",
    "load_glb",
    "object_parts",
    "SHAPES",
    "PATTERN_IDS",
    "PATTERNS",
]
