"""Room kinds and the names instructions give them, so a navigator reads a room name back to
its kind (MiniLM alone puts "lounge" 0.36 from "living room" and "study" 0.30 from "office").

The house instruction writer (datasets/instructions.py) words its rooms from this table."""

from __future__ import annotations

ROOM_NAMES: dict[str, tuple[str, ...]] = {
    "living room": ("living room", "lounge", "sitting room", "living area"),
    "kitchen": ("kitchen",),
    "bedroom": ("bedroom",),
    "bathroom": ("bathroom", "washroom"),
    "dining room": ("dining room", "dining area"),
    "office": ("office", "study"),
    "hallway": ("hallway", "hall", "corridor"),
    "laundry room": ("laundry room", "laundry"),
    "closet": ("closet",),
    "entrance": ("entrance hall", "entryway", "foyer"),
    "storage room": ("storage room",),
    "playroom": ("playroom",),
    "gym": ("gym", "exercise room"),
}


def room_kind(phrase: str) -> str | None:
    """The room kind a phrase names ("lounge" -> "living room"), or None if it names none."""
    key = phrase.strip().lower()
    for kind, names in ROOM_NAMES.items():
        if key == kind or key in names:
            return kind
    return None
