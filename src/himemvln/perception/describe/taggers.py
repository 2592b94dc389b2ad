"""Taggers: which objects a view shows (and the room, when known).

* :class:`SimSemanticsTagger` reads the simulator's instance ids: the embedded stand-in for
  RAM, exact and free.
* :class:`VLMTagger` asks an OpenAI-compatible vision model to list the objects: for robots,
  where no labels exist. It takes the chat call as a plain callable so perception does not
  depend on the navigator's client.
* :class:`RAMTagger` runs Recognize-Anything when ``recognize-anything`` is installed.

Distances and left/ahead/right come from :class:`~.spatial.SpatialDescriber` over the depth.
"""

from __future__ import annotations

import base64
import io
import json
import logging
import re
import threading
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from himemvln.core import NO_LABEL, VIEW_SPACING, Panorama, Waypoint, wrap_angle
from himemvln.errors import CheckpointError, ConfigError, MissingExtraError
from himemvln.perception.describe.spatial import RELATIONS, IdRuns, SpatialDescriber

logger = logging.getLogger(__name__)

# Structure, not landmarks: naming them in every candidate line only adds tokens.
STRUCTURAL_CATEGORIES = frozenset(
    {"wall", "floor", "ceiling", "doorway", "door frame", "doorframe", "door_frame", "void",
     "misc", "unknown", "objects", "beam", "column", "railing"}
)  # fmt: skip
ROOM_WORDS = frozenset(
    {"kitchen", "living room", "bedroom", "bathroom", "dining room", "office", "hallway",
     "corridor", "laundry room", "closet", "garage", "study", "toilet", "lobby", "foyer",
     "entryway", "family room", "lounge", "stairs", "balcony", "porch"}
)  # fmt: skip


@dataclass(frozen=True)
class VisibleObject:
    """One object seen in a view. Fields a tagger cannot know are None."""

    category: str
    distance: float | None = None  # floor-plane range, metres
    relation: str | None = None  # left | ahead | right within the view
    share: float | None = None  # fraction of the view's pixels
    instance: int | None = None


@dataclass(frozen=True)
class ViewTags:
    objects: tuple[VisibleObject, ...] = ()
    room: str | None = None


@runtime_checkable
class Tagger(Protocol):
    """``tag(panorama, view, target)`` -> the objects in view ``view`` (largest first).

    ``target``, when given, is the waypoint the view was chosen for: a tagger that can tell
    which room the waypoint lands in reports that room.
    """

    def tag(self, panorama: Panorama, view: int, target: Waypoint | None = None) -> ViewTags: ...


@runtime_checkable
class ObjectLister(Protocol):
    """A tagger that can also list a view's objects alone, i.e. ``tag(...).objects`` without
    the room, which costs a look at the target's floor (and objects do not depend on it)."""

    def view_objects(self, panorama: Panorama, view: int) -> tuple[VisibleObject, ...]: ...


class SimSemanticsTagger:
    """Objects from the panorama's instance ids and label table (the stand-in for RAM).

    A decision step tags the candidates' views and then all 12 views (the agent's
    surroundings), so each view's objects are worked out once per panorama and kept until
    the next panorama comes; only the room, which depends on the target, is redone per call.
    """

    name = "sim"

    def __init__(
        self,
        *,
        min_share: float = 0.003,
        max_objects: int = 8,
        skip: Sequence[str] = tuple(sorted(STRUCTURAL_CATEGORIES)),
        describer: SpatialDescriber | None = None,
    ) -> None:
        self.min_share = min_share
        self.max_objects = max_objects
        self.skip = frozenset(s.lower() for s in skip) | {NO_LABEL}
        self.describer = describer or SpatialDescriber()
        self._cache: _PanoramaCache | None = None

    def tag(self, panorama: Panorama, view: int, target: Waypoint | None = None) -> ViewTags:
        if panorama.semantic is None:
            raise ConfigError(
                "SimSemanticsTagger needs Panorama.semantic (instance ids); this panorama has "
                "none: use the 'vlm' or 'ram' tagger on real images"
            )
        objects = self.view_objects(panorama, view)
        return ViewTags(objects, self._room(panorama, view, target, self._cache_for(panorama)))

    def view_objects(self, panorama: Panorama, view: int) -> tuple[VisibleObject, ...]:
        """``tag(panorama, view).objects``: all views' are worked out together, once per
        panorama (a decision step needs them all)."""
        if panorama.semantic is None:
            return self.tag(panorama, view).objects  # tag's error message
        cache = self._cache_for(panorama)
        if cache.objects is None:
            cache.objects = self._objects(panorama)
        return cache.objects[view]

    def _cache_for(self, panorama: Panorama) -> _PanoramaCache:
        # A weak reference: the cache never keeps a panorama alive, and a new panorama that
        # happens to get a dead one's id() is not mistaken for it.
        cache = self._cache
        if cache is None or cache.panorama() is not panorama:
            cache = self._cache = _PanoramaCache.of(panorama)
        return cache

    def _objects(self, panorama: Panorama) -> list[tuple[VisibleObject, ...]]:
        """Each view's objects, largest first: labelled, not structural, at least min_share."""
        sem, depth = panorama.semantic, panorama.depth
        assert sem is not None
        runs = IdRuns.of(sem)
        total = float(sem[0].size)
        picks = [self._pick(panorama, runs, view, total) for view in range(sem.shape[0])]
        if sem.shape[1:] == depth.shape[1:]:
            rows = [row for picked in picks for _, _, _, row in picked]
            facts = self.describer.locate_runs(depth, runs, rows, panorama.hfov_deg)
        else:  # located at the depth's resolution, one view at a time
            facts = [
                fact
                for view, picked in enumerate(picks)
                for fact in self.describer.locate_ids(
                    depth[view], sem[view], [inst for inst, *_ in picked], panorama.hfov_deg
                )
            ]
        objects, done = [], 0
        for picked in picks:
            view_facts = facts[done : done + len(picked)]
            done += len(picked)
            objects.append(
                tuple(
                    VisibleObject(name, fact.distance, fact.relation, share, inst)
                    for (inst, name, share, _), fact in zip(picked, view_facts, strict=True)
                )
            )
        return objects

    def _pick(
        self, panorama: Panorama, runs: IdRuns, view: int, total: float
    ) -> list[tuple[int, str, float, int]]:
        """(id, category, share, table row) of the view's objects, largest first."""
        rows = runs.view_entries(view)
        ids = runs.ids[rows.start : rows.stop].tolist()
        counts = runs.counts[rows.start : rows.stop].tolist()
        picked: list[tuple[int, str, float, int]] = []
        # largest first; equal counts in id order, as np.unique lists them
        for k in sorted(range(len(ids)), key=lambda k: -counts[k]):
            share = counts[k] / total
            if share < self.min_share:
                break  # every later id is as small
            label = panorama.labels.get(ids[k])
            if label is None or label.category.lower() in self.skip:
                continue
            picked.append((ids[k], label.category, share, rows.start + k))
            if len(picked) >= self.max_objects:
                break
        return picked

    def _room(
        self, panorama: Panorama, view: int, target: Waypoint | None, cache: _PanoramaCache
    ) -> str | None:
        """The room of the floor where the target lands; else the view's most-seen room."""
        assert panorama.semantic is not None
        rooms, floor_ids = cache.rooms, cache.floor_ids
        if not rooms:
            return None
        if target is not None and floor_ids:
            room = self._floor_room_at(panorama, view, target, cache)
            if room is not None:
                return room
        sem = panorama.semantic[view]
        w = sem.shape[1]
        centre = sem[:, w // 3 : 2 * w // 3]
        # Pixel counts per id stand in for counting room names pixel by pixel.
        ids, counts = np.unique(centre, return_counts=True)
        present = list(zip(ids.tolist(), counts.tolist(), strict=True))
        floors = set(floor_ids)
        pool = [p for p in present if p[0] in floors] if floors else present
        if not pool:
            pool = [p for p in present if p[0] in rooms]
        tally: dict[str, list[int]] = {}  # room -> its ids in the pool
        pixels: dict[str, int] = {}
        for inst, n in pool:
            room = rooms.get(inst)
            if room is not None:
                tally.setdefault(room, []).append(inst)
                pixels[room] = pixels.get(room, 0) + n
        if not tally:
            return None
        most = max(pixels.values())
        tied = [room for room, n in pixels.items() if n == most]
        if len(tied) == 1:
            return tied[0]
        # A tie goes to the room seen first in the strip (what Counter.most_common(1) picks).
        flat = centre.ravel()
        first = {room: min(int(np.argmax(flat == i)) for i in tally[room]) for room in tied}
        return min(tied, key=first.__getitem__)

    def _floor_room_at(
        self, panorama: Panorama, view: int, target: Waypoint, cache: _PanoramaCache
    ) -> str | None:
        assert panorama.semantic is not None
        sem = panorama.semantic[view]
        depth = panorama.depth[view]
        h, w = depth.shape
        f = (w / 2.0) / np.tan(np.radians(panorama.hfov_deg) / 2.0)
        bearing = wrap_angle(target.angle - view * VIEW_SPACING)
        col = min(max(round(w / 2.0 - f * np.tan(bearing) - 0.5), 0), w - 1)  # np.clip, faster
        band = slice(max(0, col - w // 32), min(w, col + w // 32 + 1))
        # Only the band around the target's column matters: resample and test just that.
        ids = _resample_band(sem, (h, w), band)
        rows, local = np.nonzero(cache.is_floor(ids))
        if rows.size == 0:
            return None
        cols = local + band.start
        rng = depth[rows, cols] * np.sqrt(1.0 + ((cols + 0.5 - w / 2.0) / f) ** 2)
        best = int(np.argmin(np.abs(rng - target.distance)))
        label = panorama.labels.get(int(ids[rows[best], local[best]]))
        return label.room if label is not None else None


@dataclass(eq=False)
class _PanoramaCache:
    """One panorama's label look-ups and per-view objects (see SimSemanticsTagger)."""

    panorama: weakref.ref[Panorama]
    rooms: dict[int, str]  # id -> room, for the labels that have one
    floor_ids: list[int]  # floor ids with a room
    objects: list[tuple[VisibleObject, ...]] | None = None  # per view
    floor_table: np.ndarray | None = None  # label id -> is a floor id, over 0..max(labels)

    @classmethod
    def of(cls, panorama: Panorama) -> _PanoramaCache:
        labels = panorama.labels
        floor_ids = [i for i, lab in labels.items() if lab.category == "floor" and lab.room]
        table = None
        if floor_ids and min(labels) >= 0 and max(labels) < 1 << 20:
            table = np.zeros(max(labels) + 1, bool)
            table[floor_ids] = True
        return cls(
            weakref.ref(panorama),
            {i: lab.room for i, lab in labels.items() if lab.room},
            floor_ids,
            floor_table=table,
        )

    def is_floor(self, ids: np.ndarray) -> np.ndarray:
        """``np.isin(ids, floor_ids)``; a table look-up where every id falls inside the
        table (np.isin's own overhead is most of its cost on a narrow band)."""
        table = self.floor_table
        if table is not None and ids.size and ids.min() >= 0 and ids.max() < table.size:
            return table[ids]
        return np.isin(ids, self.floor_ids)


def _resample_band(a: np.ndarray, shape: tuple[int, int], band: slice) -> np.ndarray:
    """Columns ``band`` of ``a`` resized (nearest neighbour) to ``shape``."""
    if a.shape == shape:
        return a[:, band]
    rows = np.arange(shape[0]) * a.shape[0] // shape[0]
    cols = np.arange(band.start, band.stop) * a.shape[1] // shape[1]
    return a[np.ix_(rows, cols)]


VLM_SYSTEM = (
    "You list what an indoor robot camera sees. Answer with one JSON object and nothing else."
)
VLM_PROMPT = (
    "List the distinct objects and furniture visible in this image (not walls, floor or "
    "ceiling), at most {max_objects}, largest first, and the room type if you can tell. For "
    'each object give its position in the image: "left", "ahead" (centre) or "right". '
    'Format: {{"room": "kitchen" or null, "objects": [{{"name": "fridge", "position": "left"}}]}}'
)


def png_data_url(image: np.ndarray) -> str:
    """An RGB uint8 image as a ``data:image/png;base64,...`` URL for OpenAI-style messages."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def parse_vlm_objects(text: str) -> tuple[str | None, list[tuple[str, str | None]]]:
    """(room, [(name, position)]) from a VLM answer: the first JSON object if there is one,
    else a comma- or line-separated list of names."""
    match = re.search(r"\{.*\}", text, flags=re.DOTALL)
    if match:
        try:
            data = json.loads(match.group(0))
        except json.JSONDecodeError:
            data = None
        if isinstance(data, dict):
            room = data.get("room")
            room = room.strip().lower() if isinstance(room, str) and room.strip() else None
            items: list[tuple[str, str | None]] = []
            for obj in data.get("objects") or []:
                if isinstance(obj, str):
                    items.append((obj.strip().lower(), None))
                elif isinstance(obj, dict) and isinstance(obj.get("name"), str):
                    pos = obj.get("position")
                    pos = pos.strip().lower() if isinstance(pos, str) else None
                    items.append((obj["name"].strip().lower(), pos if pos in RELATIONS else None))
            return room, [(n, p) for n, p in items if n]
    names = [n.strip(" -*.\t").lower() for n in re.split(r"[,\n]", text)]
    return None, [(n, None) for n in names if n and len(n) <= 40]


class VLMTagger:
    """Objects listed by an OpenAI-compatible vision model, placed with the depth.

    ``chat`` takes OpenAI chat ``messages`` (with the view as an ``image_url`` part) and
    returns the answer text; the navigator's LLM client provides one. Answers are cached per
    view of the current panorama, since a view can hold several candidates: that cache is one
    episode's state, so concurrent episodes each need their own instance (the robot server
    builds one per session, bound to the session's LLM client).
    """

    name = "vlm"

    def __init__(
        self,
        chat: Callable[[list[dict[str, Any]]], str],
        *,
        max_objects: int = 6,
        describer: SpatialDescriber | None = None,
    ) -> None:
        if not callable(chat):
            raise ConfigError("VLMTagger needs chat=callable(messages) -> str")
        self.chat = chat
        self.max_objects = max_objects
        self.describer = describer or SpatialDescriber()
        # Keyed by a weak reference, not id(): CPython hands a freed panorama's id to the next.
        self._panorama: weakref.ref[Panorama] | None = None
        self._cache: dict[int, ViewTags] = {}  # view -> tags of self._panorama

    def messages(self, image: np.ndarray) -> list[dict[str, Any]]:
        return [
            {"role": "system", "content": VLM_SYSTEM},
            {
                "role": "user",
                "content": [
                    {"type": "text", "text": VLM_PROMPT.format(max_objects=self.max_objects)},
                    {"type": "image_url", "image_url": {"url": png_data_url(image)}},
                ],
            },
        ]

    def tag(self, panorama: Panorama, view: int, target: Waypoint | None = None) -> ViewTags:
        if self._panorama is None or self._panorama() is not panorama:
            self._panorama, self._cache = weakref.ref(panorama), {}
        if view in self._cache:
            return self._cache[view]
        answer = self.chat(self.messages(panorama.rgb[view]))
        room, items = parse_vlm_objects(answer)
        if not items:
            logger.warning("VLMTagger: no objects parsed from the answer %r", answer[:200])
        objects = []
        for name, pos in items[: self.max_objects]:
            if name in STRUCTURAL_CATEGORIES:
                continue
            if pos is None:
                objects.append(VisibleObject(name))
                continue
            fact = self.describer.locate_region(panorama.depth[view], pos, panorama.hfov_deg)
            objects.append(VisibleObject(name, fact.distance, pos))
        tags = ViewTags(tuple(objects), room)
        self._cache[view] = tags
        return tags


RAM_INSTALL = "pip install git+https://github.com/xinyu1205/recognize-anything.git"


class RAMTagger:
    """Recognize-Anything (RAM / RAM++) tags; room words among them become the room.

    Tags carry no location, so objects have no distance or relation. One instance may serve
    several threads (the robot server's sessions share it): its model runs one call at a time.
    """

    name = "ram"

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        *,
        model: str = "ram_plus",
        image_size: int = 384,
        device: str = "cpu",
    ) -> None:
        try:
            import ram as ram_pkg
            from ram import models as ram_models
        except ImportError as exc:
            raise MissingExtraError("RAMTagger (Recognize-Anything tags)", RAM_INSTALL) from exc
        if checkpoint is None or not Path(checkpoint).is_file():
            raise CheckpointError(
                f"RAMTagger: checkpoint {checkpoint!r} not found; download "
                "ram_plus_swin_large_14m.pth (huggingface.co/xinyu1205/recognize-anything-plus-"
                "model) and pass checkpoint=PATH"
            )
        if model not in ("ram_plus", "ram"):
            raise ConfigError(f"RAMTagger model {model!r}: use 'ram_plus' or 'ram'")
        import torch

        builder = getattr(ram_models, model)
        self.device = torch.device(device)
        self._model = builder(pretrained=str(checkpoint), image_size=image_size, vit="swin_l")
        self._model = self._model.eval().to(self.device)
        self._transform = ram_pkg.get_transform(image_size=image_size)
        self._inference = ram_pkg.inference_ram
        # torch modules are not documented thread-safe, and concurrent calls would change
        # each other's intra-op thread split (and so their float results).
        self._lock = threading.Lock()

    def tag(self, panorama: Panorama, view: int, target: Waypoint | None = None) -> ViewTags:
        from PIL import Image

        with self._lock:
            image = self._transform(Image.fromarray(panorama.rgb[view])).unsqueeze(0)
            english, _ = self._inference(image.to(self.device), self._model)
        tags = [t.strip().lower() for t in str(english).split("|") if t.strip()]
        room = next((t for t in tags if t in ROOM_WORDS), None)
        objects = tuple(
            VisibleObject(t) for t in tags if t not in ROOM_WORDS and t not in STRUCTURAL_CATEGORIES
        )
        return ViewTags(objects, room)
