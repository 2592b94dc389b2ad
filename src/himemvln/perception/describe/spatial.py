"""Distances and left/ahead/right relations from depth: the embedded stand-in for SpatialBot.

Given a view's depth and where something is in that view (a pixel mask, or a coarse third of
the image when a VLM only says "on the left"), it reports the floor-plane range to it (median
over its pixels, so a few background pixels at a mask's edge do not move it) and its bearing,
worded relative to the view's centre.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

RELATIONS = ("left", "ahead", "right")


@dataclass(frozen=True)
class SpatialFact:
    """Where something is in a view: range (m) on the floor plane, bearing (radians CCW from
    the view's centre), and the bearing as a word."""

    distance: float | None
    bearing: float
    relation: str


def _resample_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of a mask (or an id image) to the depth image's size."""
    if mask.shape == shape:
        return mask
    rows = (np.arange(shape[0]) * mask.shape[0] // shape[0]).astype(np.int64)
    cols = (np.arange(shape[1]) * mask.shape[1] // shape[1]).astype(np.int64)
    return mask[np.ix_(rows, cols)]


@dataclass(frozen=True, eq=False)
class IdRuns:
    """A stack of id images [V, H, W] as runs of equal ids along image rows, with the table
    of distinct (view, id) and their pixel counts.

    Segmentation comes in long runs (a few thousand in a 256 x 256 view), so counting ids and
    collecting one object's pixels work on the runs instead of sorting or scanning every
    pixel again; a run never crosses a row, so its pixels' columns are consecutive.
    """

    width: int
    starts: np.ndarray  # per run: flat index (into the stack) of its first pixel, ascending
    lengths: np.ndarray  # per run: pixels
    entry: np.ndarray  # per run: its row in the table
    views: np.ndarray  # the table, sorted by (view, id): view,
    ids: np.ndarray  # id,
    counts: np.ndarray  # and pixels, i.e. np.unique(images[view], return_counts=True)

    @classmethod
    def of(cls, images: np.ndarray) -> IdRuns:
        _, h, w = images.shape
        flat = images.ravel()
        if flat.size == 0:
            none = np.zeros(0, np.int64)
            return cls(w, none, none, none, none, none, none)
        change = flat[1:] != flat[:-1]
        change[w - 1 :: w] = True  # every row (so every view) starts a new run
        starts = np.concatenate(([0], np.flatnonzero(change) + 1))
        lengths = np.diff(starts, append=flat.size)
        run_ids = flat[starts].astype(np.int64)
        lo = int(run_ids.min())
        span = int(run_ids.max()) - lo + 1
        keys = (starts // (h * w)) * span + (run_ids - lo)  # (view, id), ordered
        if len(images) * span <= 1 << 20:  # ids in a modest range: count without sorting
            per_key = np.bincount(keys, weights=lengths, minlength=len(images) * span)
            table = np.flatnonzero(per_key)
            entry = (np.cumsum(per_key > 0) - 1)[keys]
            counts = per_key[table]
        else:
            table, entry = np.unique(keys, return_inverse=True)
            counts = np.bincount(entry, weights=lengths, minlength=table.size)
        # sums of ints below 2**53 are exact in float64
        return cls(
            w, starts, lengths, entry, table // span, table % span + lo, counts.astype(np.int64)
        )

    def view_entries(self, view: int) -> range:
        """The table rows of one view."""
        lo, hi = np.searchsorted(self.views, (view, view + 1))
        return range(int(lo), int(hi))

    def pixels(self, entries: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Flat indices (into the stack) and columns of the pixels of the given (distinct)
        table rows: one row's pixels after another's, each in ascending order."""
        group = np.full(self.ids.size, -1)
        group[list(entries)] = np.arange(len(entries))
        run_group = group[self.entry]
        chosen = np.flatnonzero(run_group >= 0)
        runs = chosen[np.argsort(run_group[chosen], kind="stable")]  # by row, then position
        starts, lengths = self.starts[runs], self.lengths[runs]
        ends = np.cumsum(lengths)
        step = np.arange(int(ends[-1]) if ends.size else 0)
        shift = np.repeat(ends - lengths, lengths)  # where each run begins in the output
        first_col = starts % self.width
        idx = np.repeat(starts, lengths) + (step - shift)
        return idx, np.repeat(first_col, lengths) + (step - shift)


class SpatialDescriber:
    """Turns (depth view, region) into a :class:`SpatialFact`.

    ``ahead_half_angle_deg``: bearings within this of the centre are "ahead" (15 degrees:
    half the spacing of the panorama's views, so "ahead" never leaks into the next view).
    """

    def __init__(self, ahead_half_angle_deg: float = 15.0) -> None:
        self.ahead_half_angle = math.radians(ahead_half_angle_deg)

    def relation(self, bearing: float) -> str:
        if bearing > self.ahead_half_angle:
            return "left"
        if bearing < -self.ahead_half_angle:
            return "right"
        return "ahead"

    @staticmethod
    def column_bearing(column: float, width: int, hfov_deg: float) -> float:
        """CCW bearing of an image column (0 = left edge) from the view's centre."""
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return -math.atan((column + 0.5 - width / 2.0) / f)

    def locate(self, depth: np.ndarray, mask: np.ndarray, hfov_deg: float) -> SpatialFact:
        """Range and bearing of the pixels in ``mask`` (any resolution) of a depth view."""
        h, w = depth.shape
        m = _resample_mask(mask.astype(bool), (h, w))
        rows, cols = np.nonzero(m)
        if cols.size == 0:
            # The mask vanished at depth resolution (a sliver): fall back to its own centroid.
            mr, mc = np.nonzero(mask)
            if mc.size == 0:
                raise ValueError("SpatialDescriber.locate: empty mask")
            col = float(np.median(mc)) * w / mask.shape[1]
            bearing = self.column_bearing(col, w, hfov_deg)
            return SpatialFact(None, bearing, self.relation(bearing))
        bearing = self.column_bearing(float(np.median(cols)), w, hfov_deg)
        return SpatialFact(
            self._median_range(depth, rows, cols, hfov_deg), bearing, self.relation(bearing)
        )

    def locate_ids(
        self, depth: np.ndarray, ids: np.ndarray, instances: Sequence[int], hfov_deg: float
    ) -> list[SpatialFact]:
        """``[locate(depth, ids == i, hfov_deg) for i in instances]``, with the same numbers,
        for a view's id image (any resolution), in one pass over the view."""
        h, w = depth.shape
        runs = IdRuns.of(_resample_mask(ids, (h, w))[None])
        found = {int(i): k for k, i in enumerate(runs.ids.tolist())}
        present = [inst for inst in dict.fromkeys(instances) if inst in found]  # distinct
        facts = dict(
            zip(
                present,
                self.locate_runs(depth[None], runs, [found[i] for i in present], hfov_deg),
                strict=True,
            )
        )
        # an id lost at depth resolution (a sliver): locate's own fallback
        return [
            facts[i] if i in facts else self.locate(depth, ids == i, hfov_deg) for i in instances
        ]

    def locate_runs(
        self, depth: np.ndarray, runs: IdRuns, entries: Sequence[int], hfov_deg: float
    ) -> list[SpatialFact]:
        """What ``locate`` says of each (view, id) in ``entries`` (rows of the table of
        ``runs``, an id stack at the resolution of ``depth`` [V, H, W]), with the same
        numbers: all of them at once, from the runs, with no mask or ``np.nonzero``."""
        if not entries:
            return []
        w = depth.shape[-1]
        idx, cols = runs.pixels(entries)
        sizes = runs.counts[list(entries)]
        ends = np.cumsum(sizes).tolist()
        z = depth.ravel()[idx]
        read = z > 0
        all_read = bool(read.all())
        f = (w / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        inv_cos = np.sqrt(1.0 + ((np.arange(w) + 0.5 - w / 2.0) / f) ** 2)  # as _median_range
        # float32 * float64 promotes first: the products _median_range takes the median of
        ranges = z * inv_cos[cols]
        facts = []
        for start, end in zip([0, *ends[:-1]], ends, strict=True):
            bearing = self.column_bearing(_median(cols[start:end]), w, hfov_deg)
            rng = ranges[start:end] if all_read else ranges[start:end][read[start:end]]
            distance = _median(rng) if rng.size else None
            facts.append(SpatialFact(distance, bearing, self.relation(bearing)))
        return facts

    def locate_region(self, depth: np.ndarray, relation: str, hfov_deg: float) -> SpatialFact:
        """Range to whatever fills the centre rows of the left, middle or right third."""
        if relation not in RELATIONS:
            raise ValueError(f"relation {relation!r}: use one of {RELATIONS}")
        h, w = depth.shape
        third = RELATIONS.index(relation)
        c0, c1 = third * w // 3, (third + 1) * w // 3
        r0, r1 = h // 3, 2 * h // 3  # around the horizon: objects, not floor or ceiling
        rows, cols = np.mgrid[r0:r1, c0:c1]
        bearing = self.column_bearing((c0 + c1 - 1) / 2.0, w, hfov_deg)
        return SpatialFact(
            self._median_range(depth, rows.ravel(), cols.ravel(), hfov_deg), bearing, relation
        )

    @staticmethod
    def _median_range(
        depth: np.ndarray, rows: np.ndarray, cols: np.ndarray, hfov_deg: float
    ) -> float | None:
        z = depth[rows, cols].astype(np.float64)
        ok = z > 0
        if not ok.any():
            return None
        w = depth.shape[1]
        f = (w / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        inv_cos = np.sqrt(1.0 + ((cols[ok] + 0.5 - w / 2.0) / f) ** 2)
        return float(np.median(z[ok] * inv_cos))


def _median(values: np.ndarray) -> float:
    """``float(np.median(values))`` (the middle value, or the mean of the middle two) by
    partitioning alone: np.median's own overhead is most of its cost on a few thousand
    values. ``values`` must be non-empty and free of NaN."""
    n = values.size
    k = n // 2
    if n % 2:
        return float(np.partition(values, k)[k])
    part = np.partition(values, (k - 1, k))
    return (float(part[k - 1]) + float(part[k])) / 2.0
