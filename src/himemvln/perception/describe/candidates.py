"""Per-candidate descriptions: what the navigator's prompt says about each waypoint.

A candidate is shown through the panorama view centred on it: the view whose centre is the
nearest 30-degree step to the waypoint's angle, so a waypoint 3 degrees to the left belongs to
view 0. (Open-Nav's ``construct_image_dicts`` buckets ``0 < deg <= 30`` into view 1 and so
on, i.e. it rounds up: a waypoint 3 degrees to the left is shown through the view 30 degrees left,
27 degrees off its centre.) The text line is compact because it is
repeated for every candidate at every step:

    [2] front-left 30°, 2.25 m: kitchen; fridge 3.1 m ahead, counter 2.4 m left

A panorama that names nothing (a scan without annotation files) gets geometry instead
(:mod:`.geometry`), where the tagger found neither objects nor a room:

    [2] front-left 30°, 2.25 m: open floor 4.1 m; doorway-like opening 0.9 m wide 3.0 m ahead
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from himemvln.core import Panorama, Waypoint, direction_word, wrap_angle
from himemvln.perception.describe.geometry import GeometryDescriber, has_labels
from himemvln.perception.describe.taggers import Tagger, ViewTags, VisibleObject


@dataclass(frozen=True, eq=False)
class CandidateDescription:
    """Everything the navigator may be told about one candidate waypoint."""

    id: int
    angle: float  # radians CCW from the heading, [0, 2pi)
    distance: float  # metres
    direction: str  # one of the 12-sector words
    view: int  # the panorama view centred on it
    image: np.ndarray  # that view's RGB, [H, W, 3] uint8 (read-only)
    objects: tuple[VisibleObject, ...] = ()
    room: str | None = None
    score: float = 1.0
    geometry: tuple[str, ...] = ()  # facts from depth, for scenes without labels

    @property
    def waypoint(self) -> Waypoint:
        return Waypoint(self.angle, self.distance, self.score)

    @property
    def degrees(self) -> int:
        """Unsigned turn in degrees (the direction word says which side): 0..180."""
        return int(round(abs(math.degrees(wrap_angle(self.angle)))))

    def text(self, max_objects: int = 4) -> str:
        head = f"[{self.id}] {self.direction} {self.degrees}°, {self.distance:.2f} m"
        parts = [self.room] if self.room else []
        objs = [_object_text(o) for o in self.objects[:max_objects]]
        if objs:
            parts.append(", ".join(objs))
        if not parts:
            parts.extend(self.geometry)
        return head + (": " + "; ".join(parts) if parts else "")


def _object_text(obj: VisibleObject) -> str:
    words = [obj.category]
    if obj.distance is not None:
        words.append(f"{obj.distance:.1f} m")
    if obj.relation is not None:
        words.append(obj.relation)
    return " ".join(words)


def describe_candidates(
    panorama: Panorama,
    waypoints: Sequence[Waypoint],
    tagger: Tagger | None = None,
    *,
    first_id: int = 0,
) -> list[CandidateDescription]:
    """One description per waypoint, ids ``first_id, first_id + 1, ...`` in input order.

    Without a tagger, descriptions carry geometry and the view image only; a panorama without
    labels gets geometry facts for the candidates the tagger found nothing at.
    """
    out = []
    geometry = None if has_labels(panorama) else GeometryDescriber()
    free = geometry.profile(panorama) if geometry is not None else None
    for i, wp in enumerate(waypoints):
        view = wp.view_index()
        tags = tagger.tag(panorama, view, wp) if tagger is not None else ViewTags()
        facts: tuple[str, ...] = ()
        if geometry is not None and not tags.objects and not tags.room:
            facts = geometry.facts(panorama, wp, free)
        out.append(
            CandidateDescription(
                id=first_id + i,
                angle=wp.angle,
                distance=wp.distance,
                direction=direction_word(wp.angle),
                view=view,
                image=panorama.rgb[view],
                objects=tags.objects,
                room=tags.room,
                score=wp.score,
                geometry=facts,
            )
        )
    return out


def candidates_text(descriptions: Sequence[CandidateDescription], max_objects: int = 4) -> str:
    """The prompt's candidate block: one line per candidate."""
    return "\n".join(d.text(max_objects) for d in descriptions)
