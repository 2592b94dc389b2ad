"""The furniture catalogue: object classes, their size and colour variants, and which rooms
furnish themselves with what.

Sizes are (width, height, depth) in metres: width across the front, depth front to back.
Colours are RGB in 0..1. ``placement`` tells the generator where a class goes:

- ``wall``: back against a wall, facing into the room;
- ``corner``: against a wall, pushed into a corner;
- ``centre``: free-standing, away from the walls;
- ``wall_mounted``: hung on a wall at ``elevation`` (does not block motion);
- ``floor``: flat on the floor (rugs; does not block motion);
- ``group``: only placed by another class's group (chairs round a table, a tv on its stand).
"""

from __future__ import annotations

from dataclasses import dataclass

Vec3 = tuple[float, float, float]
Colour = tuple[float, float, float]

WOODS: tuple[Colour, ...] = (
    (0.55, 0.38, 0.22), (0.40, 0.26, 0.15), (0.70, 0.55, 0.38), (0.30, 0.20, 0.13),
    (0.80, 0.68, 0.50),
)  # fmt: skip
FABRICS: tuple[Colour, ...] = (
    (0.25, 0.32, 0.50), (0.55, 0.20, 0.20), (0.35, 0.45, 0.30), (0.60, 0.58, 0.55),
    (0.20, 0.20, 0.22), (0.75, 0.62, 0.40), (0.45, 0.30, 0.45),
)  # fmt: skip
WHITES: tuple[Colour, ...] = ((0.93, 0.93, 0.92), (0.86, 0.87, 0.88), (0.95, 0.92, 0.86))
METALS: tuple[Colour, ...] = ((0.75, 0.76, 0.78), (0.18, 0.18, 0.19), (0.55, 0.56, 0.58))
PAINTS: tuple[Colour, ...] = (
    (0.85, 0.85, 0.83), (0.20, 0.35, 0.45), (0.60, 0.25, 0.20), (0.30, 0.30, 0.32),
    (0.82, 0.72, 0.52),
)  # fmt: skip


@dataclass(frozen=True)
class ObjectClass:
    name: str
    shape: str  # the mesh builder (mesh.SHAPES)
    sizes: tuple[Vec3, ...]
    colours: tuple[Colour, ...]
    placement: str = "wall"
    elevation: float = 0.0  # base height of wall-mounted objects


CATALOGUE: dict[str, ObjectClass] = {c.name: c for c in (
    ObjectClass("sofa", "sofa", ((2.0, 0.85, 0.9), (2.4, 0.85, 0.95), (1.7, 0.8, 0.85)), FABRICS),
    ObjectClass("armchair", "armchair", ((0.85, 0.9, 0.85), (0.95, 1.0, 0.9)), FABRICS),
    ObjectClass("coffee table", "table", ((1.1, 0.42, 0.6), (0.9, 0.4, 0.9), (1.3, 0.45, 0.7)),
                WOODS + ((0.15, 0.15, 0.16),), "group"),
    ObjectClass("tv stand", "low_cabinet", ((1.6, 0.5, 0.45), (1.2, 0.55, 0.4)),
                WOODS + ((0.15, 0.15, 0.16), (0.9, 0.9, 0.9))),
    ObjectClass("tv", "tv", ((1.2, 0.72, 0.08), (1.0, 0.6, 0.08), (1.45, 0.85, 0.08)),
                ((0.08, 0.08, 0.09), (0.15, 0.15, 0.17)), "group"),
    ObjectClass("rug", "rug", ((2.0, 0.01, 1.4), (1.6, 0.01, 1.2), (2.4, 0.01, 1.7)),
                ((0.60, 0.20, 0.18), (0.22, 0.30, 0.48), (0.78, 0.72, 0.60), (0.35, 0.45, 0.35)),
                "floor"),
    ObjectClass("plant", "plant", ((0.45, 1.1, 0.45), (0.6, 1.5, 0.6), (0.35, 0.7, 0.35)),
                ((0.20, 0.45, 0.20), (0.30, 0.55, 0.25), (0.15, 0.38, 0.22)), "corner"),
    ObjectClass("lamp", "floor_lamp", ((0.4, 1.6, 0.4), (0.35, 1.4, 0.35)),
                ((0.95, 0.90, 0.75), (0.90, 0.90, 0.90), (0.85, 0.75, 0.55)), "corner"),
    ObjectClass("bookshelf", "bookshelf", ((0.9, 1.9, 0.35), (1.2, 2.0, 0.35), (0.8, 1.2, 0.3)),
                WOODS + ((0.92, 0.92, 0.90),)),
    ObjectClass("piano", "piano", ((1.5, 1.25, 0.6),), ((0.05, 0.05, 0.06), (0.35, 0.20, 0.12))),
    ObjectClass("fireplace", "fireplace", ((1.4, 1.1, 0.45), (1.6, 1.2, 0.5)),
                ((0.70, 0.66, 0.62), (0.55, 0.32, 0.25), (0.90, 0.90, 0.88))),
    ObjectClass("fridge", "fridge", ((0.7, 1.8, 0.7), (0.9, 1.85, 0.75)), WHITES + METALS[:2]),
    ObjectClass("stove", "stove", ((0.6, 0.9, 0.62), (0.75, 0.9, 0.62)), WHITES + METALS),
    ObjectClass("sink", "sink", ((0.8, 0.9, 0.6), (0.6, 0.85, 0.5), (1.0, 0.9, 0.6)),
                WHITES + WOODS[:2]),
    ObjectClass("counter", "counter", ((1.6, 0.9, 0.62), (2.2, 0.9, 0.62), (1.2, 0.9, 0.62)),
                WHITES + WOODS + ((0.25, 0.28, 0.35),)),
    ObjectClass("dining table", "table", ((1.6, 0.75, 0.9), (1.9, 0.76, 1.0), (1.2, 0.75, 1.2)),
                WOODS + ((0.92, 0.92, 0.90),), "centre"),
    ObjectClass("chair", "chair", ((0.45, 0.9, 0.5), (0.5, 0.95, 0.52)),
                WOODS + ((0.15, 0.15, 0.16), (0.85, 0.25, 0.20)), "group"),
    ObjectClass("bed", "bed", ((1.6, 0.95, 2.05), (1.4, 0.9, 2.0), (1.0, 0.85, 2.0),
                               (1.8, 1.0, 2.1)), FABRICS),
    ObjectClass("nightstand", "low_cabinet", ((0.45, 0.55, 0.4), (0.5, 0.6, 0.45)),
                WOODS + ((0.92, 0.92, 0.90),), "group"),
    ObjectClass("wardrobe", "wardrobe", ((1.2, 2.0, 0.6), (1.6, 2.1, 0.62), (0.9, 1.9, 0.58)),
                WOODS + WHITES[:1]),
    ObjectClass("dresser", "dresser", ((1.2, 0.85, 0.5), (0.9, 1.1, 0.48)), WOODS + WHITES[:1]),
    ObjectClass("mirror", "mirror", ((0.6, 0.9, 0.04), (0.5, 0.7, 0.04), (0.8, 1.2, 0.04)),
                ((0.82, 0.88, 0.92),), "wall_mounted", 1.0),
    ObjectClass("painting", "painting", ((0.8, 0.6, 0.04), (1.0, 0.7, 0.04), (0.6, 0.8, 0.04)),
                ((0.80, 0.45, 0.25), (0.25, 0.45, 0.70), (0.85, 0.75, 0.30), (0.40, 0.60, 0.40)),
                "wall_mounted", 1.3),
    ObjectClass("toilet", "toilet", ((0.4, 0.78, 0.68),), WHITES),
    ObjectClass("bathtub", "bathtub", ((1.6, 0.58, 0.75), (1.7, 0.6, 0.8)), WHITES),
    ObjectClass("shower", "shower", ((0.9, 2.0, 0.9), (0.8, 2.0, 0.8)), ((0.80, 0.88, 0.92),),
                "corner"),
    ObjectClass("washing machine", "washing_machine", ((0.6, 0.85, 0.6),), WHITES + METALS[:1]),
    ObjectClass("desk", "desk", ((1.2, 0.75, 0.6), (1.4, 0.76, 0.7), (1.0, 0.74, 0.55)),
                WOODS + ((0.92, 0.92, 0.90), (0.15, 0.15, 0.16))),
    ObjectClass("office chair", "office_chair", ((0.6, 1.05, 0.6),),
                ((0.12, 0.12, 0.13), (0.25, 0.30, 0.45), (0.50, 0.15, 0.15)), "group"),
    ObjectClass("cabinet", "cabinet", ((0.8, 0.9, 0.45), (1.0, 1.2, 0.45), (0.6, 1.6, 0.4)),
                WOODS + WHITES[:1] + PAINTS[1:3]),
    ObjectClass("trash can", "trash_can", ((0.3, 0.45, 0.3), (0.35, 0.6, 0.35)),
                METALS + ((0.20, 0.45, 0.25),), "corner"),
    ObjectClass("coat rack", "coat_rack", ((0.45, 1.8, 0.45),), WOODS[:2] + METALS[1:2], "corner"),
    ObjectClass("shoe rack", "low_cabinet", ((0.9, 0.5, 0.32), (0.7, 0.45, 0.3)),
                WOODS + WHITES[:1]),
)}  # fmt: skip


@dataclass(frozen=True)
class Furnishing:
    """One line of a room's programme: a class, the chance it appears, how many."""

    category: str
    probability: float = 1.0
    count: tuple[int, int] = (1, 1)


# Order matters: big anchors first so they find wall space, small fillers last.
ROOM_PROGRAMMES: dict[str, tuple[Furnishing, ...]] = {
    "living room": (
        Furnishing("sofa"),
        Furnishing("tv stand", 0.9),
        Furnishing("armchair", 0.7, (1, 2)),
        Furnishing("bookshelf", 0.5),
        Furnishing("piano", 0.2),
        Furnishing("fireplace", 0.25),
        Furnishing("cabinet", 0.3),
        Furnishing("plant", 0.8, (1, 2)),
        Furnishing("lamp", 0.6),
        Furnishing("painting", 0.7, (1, 2)),
        Furnishing("rug", 0.5),
    ),
    "kitchen": (
        Furnishing("fridge"),
        Furnishing("stove"),
        Furnishing("sink"),
        Furnishing("counter", 0.9, (1, 2)),
        Furnishing("cabinet", 0.5),
        Furnishing("dining table", 0.3),
        Furnishing("trash can", 0.7),
        Furnishing("plant", 0.3),
    ),
    "bedroom": (
        Furnishing("bed"),
        Furnishing("wardrobe", 0.85),
        Furnishing("dresser", 0.5),
        Furnishing("desk", 0.25),
        Furnishing("armchair", 0.2),
        Furnishing("mirror", 0.5),
        Furnishing("lamp", 0.4),
        Furnishing("plant", 0.4),
        Furnishing("painting", 0.5),
        Furnishing("rug", 0.4),
    ),
    "bathroom": (
        Furnishing("toilet"),
        Furnishing("sink"),
        Furnishing("bathtub", 0.55),
        Furnishing("shower", 0.5),
        Furnishing("washing machine", 0.3),
        Furnishing("cabinet", 0.3),
        Furnishing("trash can", 0.5),
        Furnishing("plant", 0.2),
    ),
    "dining room": (
        Furnishing("dining table"),
        Furnishing("cabinet", 0.7),
        Furnishing("bookshelf", 0.2),
        Furnishing("plant", 0.7, (1, 2)),
        Furnishing("lamp", 0.4),
        Furnishing("painting", 0.7, (1, 2)),
        Furnishing("rug", 0.3),
        Furnishing("piano", 0.1),
    ),
    "office": (
        Furnishing("desk"),
        Furnishing("bookshelf", 0.9, (1, 2)),
        Furnishing("cabinet", 0.5),
        Furnishing("armchair", 0.4),
        Furnishing("plant", 0.6),
        Furnishing("lamp", 0.5),
        Furnishing("painting", 0.5),
        Furnishing("trash can", 0.4),
        Furnishing("rug", 0.3),
    ),
    "hallway": (
        Furnishing("shoe rack", 0.6),
        Furnishing("coat rack", 0.5),
        Furnishing("cabinet", 0.3),
        Furnishing("plant", 0.6),
        Furnishing("mirror", 0.5),
        Furnishing("painting", 0.6, (1, 2)),
    ),
    "laundry room": (
        Furnishing("washing machine", 1.0, (1, 2)),
        Furnishing("sink", 0.6),
        Furnishing("cabinet", 0.7),
        Furnishing("counter", 0.4),
        Furnishing("trash can", 0.5),
    ),
}
