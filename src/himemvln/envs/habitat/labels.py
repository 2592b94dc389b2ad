"""Semantic instance id -> :class:`ObjectLabel` (category, room) from a scene's annotations.

habitat-sim's semantic camera writes, per pixel, the instance id of the object seen; the
scene's ``semantic_scene.objects`` says what each object is. The sidecar reads them into
plain records (:func:`~.sidecar.semantic_object_records`, the bindings' attribute names);
here a record becomes a label:

* the instance id: ``semantic_id`` (habitat-sim >= 0.2) or the last ``_`` field of ``id``
  (0.1.7 Matterport ids are ``"<level>_<region>_<object>"``);
* the category: ``category.name(mapping)`` (Matterport: ``"mpcat40"`` gives the 40 coarse
  classes, ``"raw"`` the annotators' names; HM3D: its raw names), cleaned of ``_`` and ``#``;
* the room: the region category's name, a Matterport region name such as
  ``"familyroom/lounge"``, turned into a plain room word (``"family room"``).

The Matterport room table is shared with the mesh scenes (``.house`` files), which give
region label codes (``'k'`` kitchen, ``'l'`` living room, ...).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from typing import Any, Literal

from himemvln.core import ObjectLabel
from himemvln.envs.habitat.sidecar import semantic_object_records

logger = logging.getLogger(__name__)

CategoryMapping = Literal["mpcat40", "raw"]

# Matterport3D region label codes (the .house file's R lines) -> the name habitat-sim reports
# (esp/scene/Mp3dSemanticScene.cpp) and the plain room word the prompts use. 'Z' (junk:
# mirror reflections, floating points) and '-' (unlabelled) have no room.
MP3D_REGIONS: dict[str, tuple[str, str | None]] = {
    "a": ("bathroom", "bathroom"),
    "b": ("bedroom", "bedroom"),
    "c": ("closet", "closet"),
    "d": ("dining room", "dining room"),
    "e": ("entryway/foyer/lobby", "entryway"),
    "f": ("familyroom/lounge", "family room"),
    "g": ("garage", "garage"),
    "h": ("hallway", "hallway"),
    "i": ("library", "library"),
    "j": ("laundryroom/mudroom", "laundry room"),
    "k": ("kitchen", "kitchen"),
    "l": ("living room", "living room"),
    "m": ("meetingroom/conferenceroom", "meeting room"),
    "n": ("lounge", "lounge"),
    "o": ("office", "office"),
    "p": ("porch/terrace/deck", "porch"),
    "r": ("rec/game", "game room"),
    "s": ("stairs", "stairs"),
    "t": ("toilet", "toilet"),
    "u": ("utilityroom/toolroom", "utility room"),
    "v": ("tv", "tv room"),
    "w": ("workout/gym/exercise", "gym"),
    "x": ("outdoor", "outdoor"),
    "y": ("balcony", "balcony"),
    "z": ("other room", "other room"),
    "B": ("bar", "bar"),
    "C": ("classroom", "classroom"),
    "D": ("dining booth", "dining booth"),
    "S": ("spa/sauna", "spa"),
    "Z": ("junk", None),
    "-": ("no label", None),
}
_ROOM_BY_HABITAT_NAME: dict[str, str | None] = {name: room for name, room in MP3D_REGIONS.values()}


def mp3d_room_from_code(code: str) -> str | None:
    """Plain room word of a Matterport region label code (None: junk, unlabelled, unknown)."""
    entry = MP3D_REGIONS.get(code[:1]) if code else None
    return entry[1] if entry else None


def room_from_region_name(name: str | None) -> str | None:
    """Plain room word of a region category name as habitat-sim reports it."""
    if not name:
        return None
    key = name.strip()
    if key in _ROOM_BY_HABITAT_NAME:
        return _ROOM_BY_HABITAT_NAME[key]
    low = key.lower()
    if low in ("", "unknown", "none", "no label"):
        return None
    return low.replace("_", " ")


def clean_category(name: str) -> str:
    """``"tv_monitor"`` -> ``"tv monitor"``; Matterport's ``#`` stands for a space."""
    return " ".join(name.replace("_", " ").replace("#", " ").strip().lower().split())


def semantic_instance_id(record: Mapping[str, Any]) -> int | None:
    """The id the semantic camera writes for an object record (None if it cannot be told):
    ``semantic_id`` (habitat-sim >= 0.2), else the last ``_`` field of ``id`` (0.1.7)."""
    sid = record.get("semantic_id")
    if isinstance(sid, int) and not isinstance(sid, bool) and sid >= 0:
        return sid
    raw = record.get("id")
    if raw is None:
        return None
    try:
        return int(str(raw).rsplit("_", 1)[-1])
    except ValueError:
        return None


def labels_from_records(
    records: Iterable[Mapping[str, Any]], *, background_id: int | None = 0
) -> dict[int, ObjectLabel]:
    """``{instance id: ObjectLabel(category, room, instance)}`` of the sidecar's object records.

    ``background_id`` (default 0) is left out of the table, so its pixels read "unknown":
    habitat-sim clears semantic images to 0 where nothing is hit, and Matterport numbers its
    objects from 0, so without this empty space would be labelled as object 0. ``None`` keeps
    it, for scenes whose id 0 is never the clear value. Objects without an id or a category
    are skipped; their pixels then have no label, which the taggers ignore.
    """
    labels: dict[int, ObjectLabel] = {}
    skipped = 0
    for record in records:
        inst = semantic_instance_id(record)
        cat = record.get("category")
        if inst is None or not cat:
            skipped += 1
            continue
        if inst == background_id:
            continue
        labels[inst] = ObjectLabel(
            clean_category(str(cat)), room_from_region_name(record.get("region")), instance=inst
        )
    if skipped:
        logger.debug("semantic scene: %d objects without an id or category skipped", skipped)
    return labels


def labels_from_semantic_objects(
    objects: Iterable[Any],
    *,
    mapping: CategoryMapping = "mpcat40",
    background_id: int | None = 0,
) -> dict[int, ObjectLabel]:
    """:func:`labels_from_records` of habitat-sim's ``semantic_scene.objects`` (read here,
    in-process, the way the sidecar reads them)."""
    records = semantic_object_records(objects, mapping)
    return labels_from_records(records, background_id=background_id)


__all__ = [
    "MP3D_REGIONS",
    "CategoryMapping",
    "clean_category",
    "labels_from_records",
    "labels_from_semantic_objects",
    "mp3d_room_from_code",
    "room_from_region_name",
    "semantic_instance_id",
]
