"""What perception can name: object and structure nouns, so a FinalTarget is a thing a camera
can match ("the tv stand") and not a word of the instruction's frame ("the end of the route",
"this is your goal").

The nouns cover the house catalogue (and the names the house instruction writer gives its
classes), the mpcat40 categories Matterport3D's semantics use with their common names (seating,
lighting, board_panel, ...), and what the geometry describer names where no label is seen
(floor, opening, doorway, wall, stairs). Rooms come from :mod:`himemvln.language.rooms` and the
room words below.
"""

from __future__ import annotations

from himemvln.language.rooms import room_kind

OBJECT_NOUNS = frozenset(
    """
    sofa couch armchair chair chairs table tables tv television stand rug carpet mat plant
    plants fridge refrigerator stove cooker oven sink counter countertop bed nightstand wardrobe
    dresser drawers toilet bathtub tub shower desk bookshelf bookcase shelf shelves lamp cabinet
    cabinets washer dryer machine mirror piano fireplace clock painting picture pictures vase
    stool stools barstool barstools bench dishwasher microwave island bin can trash rack basin
    washbasin chest cupboard closet curtain curtains blinds window windows door doors doorway
    doorways archway arch entrance exit stairs staircase stair steps step landing railing
    banister column columns pillar pillars bar fountain statue sculpture towel towels
    ottoman couches sofas beds desks lamps tv's monitor computer printer fan heater radiator
    sign board whiteboard shelving box boxes basket jacuzzi pool treadmill gym seating cushion
    pillow pillows vanity toiletries faucet tap appliance appliances
    refrigerators freezer counters cabinetry hutch sideboard buffet console credenza armoire
    bookcases paintings artwork art poster frame photo photos portrait plaque
    extinguisher hydrant elevator lift escalator threshold deck terrace gate fence wall railings
    pot floor floors flooring ceiling light lights lighting chandelier panel panels opening
    openings doormat stairway stairwell flower flowers pane panes seat seats seating sofa
    furniture clothes beam board equipment blind curtain
    """.split()
)
ROOM_NOUNS = frozenset(
    """
    room rooms kitchen bedroom bathroom washroom restroom toilet lounge office study hallway
    hall corridor laundry closet entrance foyer entryway lobby garage gym playroom den library
    dining living nursery pantry attic basement balcony porch patio kitchenette
    """.split()
)


def _singular(word: str) -> str:
    """'benches' -> 'bench', 'lamps' -> 'lamp'; 'glass' stays."""
    for plural, single in (("ches", "ch"), ("shes", "sh"), ("xes", "x"), ("s", "")):
        if len(word) > 3 and word.endswith(plural) and not word.endswith("ss"):
            return word[: len(word) - len(plural)] + single
    return word


def nameable(term: str) -> bool:
    """Whether perception could name the landmark: a room, or a phrase with an object noun
    ("bathroom door threshold" has 'door'; "route", "goal", "destination" have none)."""
    if room_kind(term) is not None:
        return True
    words = term.lower().split()
    return any(
        w in OBJECT_NOUNS or w in ROOM_NOUNS or _singular(w) in OBJECT_NOUNS | ROOM_NOUNS
        for w in words
    )


# Object kinds and the names people give them, so a navigator reads "cooker" as the stove it
# sees (MiniLM puts cooker/stove at 0.66, bin/trash can 0.33, picture/painting 0.40: under the
# 0.75 the heuristic needs to call an object the landmark).
OBJECT_NAMES: dict[str, tuple[str, ...]] = {
    "sofa": ("sofa", "couch", "settee"),
    "tv": ("tv", "television", "tv monitor", "television set"),
    "tv stand": ("tv stand", "television stand", "tv cabinet", "media console"),
    "plant": ("plant", "potted plant", "house plant", "flowers"),
    "fridge": ("fridge", "refrigerator"),
    "stove": ("stove", "cooker"),
    "counter": ("counter", "kitchen counter", "countertop", "worktop"),
    "nightstand": ("nightstand", "bedside table", "night table"),
    "dresser": ("dresser", "chest of drawers"),
    "bathtub": ("bathtub", "tub", "bath"),
    "bookshelf": ("bookshelf", "bookcase", "book shelf"),
    "lamp": ("lamp", "floor lamp", "standing lamp"),
    "washing machine": ("washing machine", "washer"),
    "painting": ("painting", "picture", "artwork", "framed picture"),
    "shelf": ("shelf", "shelves", "shelving"),
    "side table": ("side table", "end table"),
    "island": ("island", "kitchen island"),
    "trash can": ("trash can", "bin", "trash bin", "garbage can", "wastebasket", "rubbish bin"),
    "washbasin": ("washbasin", "basin", "wash basin"),
    "armchair": ("armchair", "arm chair"),
    "toilet": ("toilet", "wc"),
    "stairs": ("stairs", "staircase", "stairway", "steps"),
}
_KIND_OF = {name: kind for kind, names in OBJECT_NAMES.items() for name in (kind, *names)}


def object_kind(phrase: str) -> str | None:
    """The object kind a phrase names ("cooker" -> "stove"), or None if it names none."""
    return _KIND_OF.get(" ".join(phrase.strip().lower().split()))
