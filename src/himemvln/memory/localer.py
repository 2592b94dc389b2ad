"""The Short-Term Localer: where am I in the visual graph, and which candidates look new.

Each step: s_i the similarity of the current panorama to node i, i* = argmax; a revisit of i*
when s_i* >= theta_t (theta_t piecewise by graph size), else a new node. By default s_i is the
ring's (:mod:`himemvln.memory.ring`: the 12 views aligned under the best of the 12 cyclic
shifts, after a per-house normalisation); ``ring_matching=False`` is the paper's
s_i = cos(e_t, v_i) of one forward-biased location embedding. The decision uses images only
(depth too with ``depth_weight``); a position handed to ``localize`` is stored for plots,
never read.

Candidates get a novelty n(a) in [0, 1] from the largest similarity of the candidate's
embedding to the memory, and a priority (soft constraint): a candidate that looks like a place
visited many times is ranked down, never removed.

Candidate embedding: the narrow -60..+60 deg fan centred on the view that looks at the
candidate (``Waypoint.view_index()``): what lies in that direction, compared with the stored
location embeddings (see :mod:`himemvln.memory.embedding` for both fans and their figures).
The current node is excluded from that comparison: it is where the agent stands, and every
direction from here resembles it.

One step costs two matmuls: the ring's (every stored view against every current view, over
at most ``shortlist`` nodes), and one that compares the stored location embeddings against the
fans of the candidate views (all 12 unless told) at once and keeps the result, so
``score_candidates`` on the same views is an argmax.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from himemvln.core.geometry import NUM_VIEWS
from himemvln.core.priority import priority_word
from himemvln.core.types import Vec3
from himemvln.memory.depth_signature import depth_signature
from himemvln.memory.embedding import (
    CANDIDATE_WEIGHTS,
    LOCATION_WEIGHTS,
    ViewWeights,
    fan_embeddings,
)
from himemvln.memory.feature_space import FeatureSpace
from himemvln.memory.graph import VisualGraphMemory
from himemvln.memory.ring import rotate, unit_views


@dataclass(frozen=True)
class ThresholdSchedule:
    """theta_t piecewise constant in the graph size n (nodes before this step).

    ``thresholds[0]`` while n < ``sizes[0]``, ``thresholds[i]`` while
    ``sizes[i-1] <= n < sizes[i]``, the last one beyond. Strict while the graph is sparse
    (few nodes: a false revisit early merges two of the only places known), relaxed as it
    grows (a long episode returns to places seen from other angles and under other light).

    The default is for the ring (``LocalerConfig.ring_matching``): the paper's shape (relaxed
    by 0.02 at 10 and 40 nodes) starting at 0.67, fitted on house-train walks (40 episodes,
    1,686 steps, EfficientNet-Lite0, house centring 0.5): ``himemvln calibrate-localer
    --split house-train --limit 40`` gives its best constant at 0.65, and of the schedules of
    this shape around it 0.67 scored best (F1 0.926 against 0.924 at 0.66 and 0.920 at 0.68).
    The ring's similarity is a mean of per-view cosines, lower for one place than the cosine
    of two sums of views, hence a lower start than the paper's 0.85 (``PAPER_SCHEDULE``,
    meant for the single location embedding: ``ring_matching=False``). Both hold for
    embeddings whose cosines spread over [-1, 1]: the Localer removes the encoder's mean view
    embedding first (``LocalerConfig.feature_space``; raw pooled CNN features of one house
    are all alike, median 0.88 between rooms).
    """

    thresholds: tuple[float, ...] = (0.67, 0.65, 0.63)
    sizes: tuple[int, ...] = (10, 40)

    def __post_init__(self) -> None:
        if len(self.thresholds) != len(self.sizes) + 1:
            raise ValueError(
                f"ThresholdSchedule: {len(self.thresholds)} thresholds need "
                f"{len(self.thresholds) - 1} sizes, got {len(self.sizes)}"
            )
        if any(b <= a for a, b in zip(self.sizes, self.sizes[1:], strict=False)):
            raise ValueError(f"ThresholdSchedule: sizes {self.sizes} must increase")
        if any(not -1.0 <= t <= 1.0 for t in self.thresholds):
            raise ValueError(f"ThresholdSchedule: thresholds {self.thresholds} must be in [-1, 1]")
        if any(b > a for a, b in zip(self.thresholds, self.thresholds[1:], strict=False)):
            raise ValueError(
                f"ThresholdSchedule: thresholds {self.thresholds} must not increase "
                "(strict while sparse, relaxed as the graph grows)"
            )

    @classmethod
    def constant(cls, threshold: float) -> ThresholdSchedule:
        return cls(thresholds=(threshold,), sizes=())

    def threshold(self, num_nodes: int) -> float:
        i = 0
        while i < len(self.sizes) and num_nodes >= self.sizes[i]:
            i += 1
        return self.thresholds[i]


# The paper's start (0.85 while the graph has < 10 nodes), for the single location embedding
# (ring_matching=False): revisit F1 0.840 on house-val walks (20 episodes), 0.869 on the
# first house generator's.
PAPER_SCHEDULE = ThresholdSchedule(thresholds=(0.85, 0.83, 0.81), sizes=(10, 40))
# The best schedule for raw (uncentred) EfficientNet-Lite0 features, for comparison.
RAW_FEATURE_SCHEDULE = ThresholdSchedule(thresholds=(0.985, 0.9775, 0.975), sizes=(5, 20))


@dataclass(frozen=True)
class LocalerConfig:
    """Every number of the Localer. ``enabled=False`` is the ablation without it."""

    enabled: bool = True
    schedule: ThresholdSchedule = field(default_factory=ThresholdSchedule)
    view_weights: ViewWeights = LOCATION_WEIGHTS
    candidate_weights: ViewWeights = CANDIDATE_WEIGHTS
    momentum: float = 0.15  # alpha of v <- Norm((1 - alpha) v + alpha e)
    # Revisits by the ring of 12 views under all 12 cyclic shifts (memory.ring); False is the
    # paper's single location embedding e_t (view_weights), for which PAPER_SCHEDULE is meant.
    ring_matching: bool = True
    cyclic_shifts: bool = True  # False: view k against view k only (the ablation)
    ring_weights: ViewWeights = field(default_factory=ViewWeights.uniform)
    # Per-house normalisation: the ring's views less this share of the mean of every view
    # this episode has seen (0: none). 0.5 from house-train walks: revisit F1 0.924 against
    # 0.915 without and 0.921 at 0.9 (best constant threshold of each).
    house_centring: float = 0.5
    # Share of the depth signature (memory.depth_signature) in the ring's similarity
    # (0: images only; > 0 needs each step's depth thumbnail). Off: on house-train walks
    # 0.1/0.2/0.3 gave F1 0.914/0.908/0.905 against 0.915 without (0.914 with house centring
    # 0.5 against 0.924).
    depth_weight: float = 0.0
    # Past this many nodes, only the nodes nearest by the ring's mean view are aligned.
    shortlist: int = 64
    # The encoder's fitted space (centring, then the top principal directions), applied to
    # every view before the fans are built (see ``memory.feature_space``); None compares the
    # views as they come.
    feature_space: FeatureSpace | None = field(default=None, compare=False, repr=False)
    # Novelty n = clip((novelty_seen - s) / (novelty_seen - novelty_new), 0, 1) of the best
    # similarity s of the candidate's fan to a stored node. Measured with EfficientNet-Lite0
    # in the shipped feature space (calibrate-localer walks of house-val; 10-90th
    # percentiles): candidates leading to visited places s 0.48-0.77, to new ones 0.16-0.65
    # (AUC 0.83); novelty_new is the 25th percentile of the new ones, novelty_seen the 90th
    # of the visited ones.
    novelty_new: float = 0.32  # s at or below: novelty 1
    novelty_seen: float = 0.77  # s at or above: novelty 0
    # A candidate "looks visited" (its place is that node) at s >= candidate_visited (the 75th
    # percentile of visited); then priority = n / (1 + visit_penalty * (c - 1)) for a node
    # visited c times, else n.
    candidate_visited: float = 0.72
    visit_penalty: float = 0.5
    high_priority: float = 0.5  # priority >= this: "high"
    low_priority: float = 0.2  # priority < this: "low"
    exclude_current: bool = True
    recent_window: int = 5  # node ids of the last k steps in the prompt
    top_visited: int = 3  # most-visited nodes named in the prompt

    def __post_init__(self) -> None:
        if not 0.0 <= self.momentum <= 1.0:
            raise ValueError(f"LocalerConfig.momentum {self.momentum} must be in [0, 1]")
        if not 0.0 <= self.house_centring < 1.0:
            raise ValueError(
                f"LocalerConfig.house_centring {self.house_centring} must be in [0, 1)"
            )
        if not 0.0 <= self.depth_weight <= 1.0:
            raise ValueError(f"LocalerConfig.depth_weight {self.depth_weight} must be in [0, 1]")
        if self.shortlist < 0:
            raise ValueError(f"LocalerConfig.shortlist {self.shortlist} must be >= 0 (0: all)")
        if not -1.0 <= self.novelty_new < self.novelty_seen <= 1.0:
            raise ValueError(
                f"LocalerConfig: need -1 <= novelty_new ({self.novelty_new}) < novelty_seen "
                f"({self.novelty_seen}) <= 1"
            )
        if not 0.0 <= self.low_priority <= self.high_priority <= 1.0:
            raise ValueError("LocalerConfig: need 0 <= low_priority <= high_priority <= 1")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Localization:
    """The outcome of one step: the discrete state u_t = ``node`` and why."""

    step: int
    node: int  # u_t; -1 when the Localer is disabled
    is_revisit: bool
    similarity: float  # s_i* (-1.0 when the memory was empty)
    best_node: int | None  # i* before the decision (None when the memory was empty)
    threshold: float  # theta_t used
    visit_count: int  # c of u_t after this step
    num_nodes: int  # |V_t| after this step
    # the ring's best cyclic shift to i*: the agent faces ``shift`` * 30 deg to the left of
    # where it faced at i* (0 without ring matching)
    shift: int = 0

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        if not self.shift:  # written only when set: a log line from before the ring reads
            del data["shift"]  # and writes back byte for byte
        return data


@dataclass(frozen=True)
class CandidateMemory:
    """What the memory says about one candidate. ``index`` is its place in the input list."""

    index: int
    view_index: int
    novelty: float
    similarity: float  # best similarity to a stored node (-1.0 when none to compare)
    matched_node: int | None
    matched_visits: int
    looks_visited: bool  # similarity >= candidate_visited: its place looks like matched_node
    priority: float
    priority_word: str  # one of core.priority.PRIORITY_WORDS

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


class Localer:
    """Short-Term Localer over a :class:`VisualGraphMemory`; :meth:`reset` starts an
    episode's memory afresh (the agent keeps one Localer across episodes)."""

    def __init__(self, config: LocalerConfig | None = None) -> None:
        self.config = config or LocalerConfig()
        self.reset()

    def reset(self) -> None:
        self.memory = VisualGraphMemory()
        self.history: list[Localization] = []
        self._revisits = 0
        # (step, views, centre view -> column of similarities) kept by localize
        self._cache: tuple[int, np.ndarray, dict[int, np.ndarray]] | None = None
        # running sums of this episode's views (unit, in the feature space) and depth
        # signatures, for the per-house normalisation
        self._view_sum: np.ndarray | None = None
        self._depth_sum: np.ndarray | None = None
        self._seen = 0

    # -- localisation ---------------------------------------------------------------------------
    @property
    def current(self) -> Localization | None:
        return self.history[-1] if self.history else None

    @property
    def revisit_count(self) -> int:
        return self._revisits

    def _in_space(self, view_embeddings: np.ndarray) -> np.ndarray:
        space = self.config.feature_space
        return space.apply(view_embeddings) if space is not None else view_embeddings

    def _queries(self, view_embeddings: np.ndarray, centres: Sequence[int]) -> np.ndarray:
        """[1 + len(centres), D]: the location embedding, then one candidate fan per centre."""
        return self._fans(self._in_space(view_embeddings), centres)

    def _fans(self, views: np.ndarray, centres: Sequence[int]) -> np.ndarray:
        cfg = self.config
        loc = fan_embeddings(views, cfg.view_weights, [0])
        fans = fan_embeddings(views, cfg.candidate_weights, centres)
        return np.concatenate([loc, fans], axis=0)

    def place_ring(
        self, view_embeddings: np.ndarray, depth_thumbnail: np.ndarray | None = None
    ) -> np.ndarray:
        """The panorama's ring as ``localize`` builds it; counts it into this episode's
        per-house sums, as a step does."""
        return self._ring(self._in_space(view_embeddings), depth_thumbnail)

    def _ring(self, views: np.ndarray, depth_thumbnail: np.ndarray | None) -> np.ndarray:
        """[12, R] the place as the ring compares it: unit views less the share
        ``house_centring`` of the episode's mean view, then (with ``depth_weight``) the
        episode-centred depth signature beside them, the two parts weighted so that a cosine
        of rings is (1 - w) visual + w depth."""
        cfg = self.config
        v = unit_views(views)
        self._seen += 1
        if cfg.house_centring > 0.0:
            self._view_sum = v.sum(0) if self._view_sum is None else self._view_sum + v.sum(0)
            v = unit_views(v - cfg.house_centring * self._view_sum / (NUM_VIEWS * self._seen))
        if cfg.depth_weight <= 0.0:
            return v
        if depth_thumbnail is None:
            raise ValueError(
                "LocalerConfig.depth_weight > 0 needs each step's depth: pass "
                "depth_thumbnail=memory.depth_signature.depth_thumbnail(panorama.depth), or "
                "set depth_weight=0"
            )
        d = depth_signature(depth_thumbnail)
        self._depth_sum = d.sum(0) if self._depth_sum is None else self._depth_sum + d.sum(0)
        d = unit_views(d - self._depth_sum / (NUM_VIEWS * self._seen))
        w = np.float32(cfg.depth_weight)
        return np.concatenate([np.sqrt(1 - w) * v, np.sqrt(w) * d], axis=1)

    def localize(
        self,
        step: int,
        view_embeddings: np.ndarray,
        position: Vec3 | None = None,
        *,
        candidate_views: Sequence[int] | None = None,
        depth_thumbnail: np.ndarray | None = None,
    ) -> Localization:
        """Localise the panorama of ``step``; ``position`` is stored for plots only.

        ``candidate_views`` (default: all 12) are the views whose candidate fans ride along in
        the same matmul, so a following ``score_candidates`` on them costs no second pass.
        ``depth_thumbnail`` (``memory.depth_signature.depth_thumbnail`` of the panorama's
        depth) is read only with ``depth_weight`` > 0.
        """
        cfg = self.config
        if not cfg.enabled:
            loc = Localization(step, -1, False, -1.0, None, cfg.schedule.threshold(0), 0, 0)
            self.history.append(loc)
            return loc
        centres = sorted({int(v) % NUM_VIEWS for v in (candidate_views or range(NUM_VIEWS))})
        views = self._in_space(view_embeddings)
        queries = self._fans(views, centres)
        sims = self.memory.similarities(queries)  # [n, 1 + k]: e_t and the candidate fans
        n = len(self.memory)
        theta = cfg.schedule.threshold(n)
        e_t = queries[0]
        ring = shifts = None
        if cfg.ring_matching:
            ring = self._ring(views, depth_thumbnail)
            match, shifts = self.memory.ring_similarities(
                ring,
                cfg.ring_weights.vector(0),
                shifts=cfg.cyclic_shifts,
                shortlist=cfg.shortlist,
            )
        else:
            match = sims[:, 0]
        best: int | None = None
        s_best, shift = -1.0, 0
        if n:
            best = int(np.argmax(match))
            s_best = float(match[best])
            shift = int(shifts[best]) if shifts is not None else 0
        revisit = best is not None and s_best >= theta
        if revisit:
            assert best is not None
            node = best
            if ring is not None:  # the update meets the node's views the way they match
                e_t = fan_embeddings(views, cfg.view_weights, [shift])[0]
                ring = rotate(ring, shift)
            self.memory.revisit(node, e_t, step, cfg.momentum, position, ring)
            self._revisits += 1
        else:
            node = self.memory.add_node(e_t, step, position, ring)
        prev = self.current
        if prev is not None and prev.node >= 0:
            self.memory.add_edge(prev.node, node)
        columns = {c: sims[:, 1 + k] for k, c in enumerate(centres)}
        self._cache = (step, np.array(view_embeddings, copy=True), columns)
        loc = Localization(
            step=step,
            node=node,
            is_revisit=revisit,
            similarity=s_best,
            best_node=best,
            threshold=theta,
            visit_count=self.memory.visit_count(node),
            num_nodes=len(self.memory),
            shift=shift,
        )
        self.history.append(loc)
        return loc

    def remember(
        self, step: int, view_embeddings: np.ndarray, depth_thumbnail: np.ndarray | None = None
    ) -> int:
        """Store a panorama as a new node without localising it (no comparison, no edge, no
        history): to fill a memory for a benchmark or a test."""
        views = self._in_space(view_embeddings)
        e_t = fan_embeddings(views, self.config.view_weights, [0])[0]
        ring = self._ring(views, depth_thumbnail) if self.config.ring_matching else None
        return self.memory.add_node(e_t, step, None, ring)

    # -- candidates -----------------------------------------------------------------------------
    def _candidate_sims(self, view_embeddings: np.ndarray, views: Sequence[int]) -> np.ndarray:
        """[n, len(views)] similarities of the candidate fans; reuses localize's matmul."""
        cur = self.current
        if self._cache is not None and cur is not None and self._cache[0] == cur.step:
            _, cached_views, columns = self._cache
            if all(v in columns for v in views) and np.array_equal(cached_views, view_embeddings):
                return np.stack([columns[v] for v in views], axis=1)
        return self.memory.similarities(self._queries(view_embeddings, views)[1:])

    def score_candidates(
        self, candidate_view_indices: Sequence[int], view_embeddings: np.ndarray
    ) -> list[CandidateMemory]:
        """Novelty and priority of each candidate, in input order (none is ever dropped)."""
        cfg = self.config
        views = [int(v) % NUM_VIEWS for v in candidate_view_indices]
        if not views:  # a dead end: nothing to score
            return []
        if not cfg.enabled:
            return [
                CandidateMemory(i, v, 1.0, -1.0, None, 0, False, 1.0, "normal")
                for i, v in enumerate(views)
            ]
        sims = self._candidate_sims(view_embeddings, views)
        cur = self.current
        if cfg.exclude_current and cur is not None and 0 <= cur.node < sims.shape[0]:
            sims[cur.node] = -np.inf  # a fresh array on both paths of _candidate_sims
        return [self._score_one(i, v, sims[:, i]) for i, v in enumerate(views)]

    def _score_one(self, index: int, view: int, column: np.ndarray) -> CandidateMemory:
        cfg = self.config
        if column.size == 0 or not np.isfinite(column.max()):
            return CandidateMemory(index, view, 1.0, -1.0, None, 0, False, 1.0, "high")
        j = int(np.argmax(column))
        s = float(column[j])
        span = cfg.novelty_seen - cfg.novelty_new
        novelty = float(np.clip((cfg.novelty_seen - s) / span, 0.0, 1.0))
        visits = self.memory.visit_count(j)
        looks_visited = s >= cfg.candidate_visited
        priority = novelty
        if looks_visited:
            priority = novelty / (1.0 + cfg.visit_penalty * (visits - 1))
        word = priority_word(priority, high=cfg.high_priority, low=cfg.low_priority)
        return CandidateMemory(index, view, novelty, s, j, visits, looks_visited, priority, word)

    def step(
        self,
        step: int,
        view_embeddings: np.ndarray,
        candidate_view_indices: Sequence[int],
        position: Vec3 | None = None,
        depth_thumbnail: np.ndarray | None = None,
    ) -> tuple[Localization, list[CandidateMemory]]:
        """``localize`` then ``score_candidates`` on the same views (one matmul in all)."""
        loc = self.localize(
            step,
            view_embeddings,
            position,
            candidate_views=candidate_view_indices,
            depth_thumbnail=depth_thumbnail,
        )
        return loc, self.score_candidates(candidate_view_indices, view_embeddings)

    # -- prompt ---------------------------------------------------------------------------------
    def prompt_text(
        self,
        candidates: Sequence[CandidateMemory],
        candidate_ids: Sequence[int | str] | None = None,
    ) -> str:
        """The Localer's part of the prompt: a fixed number of lines, each of bounded length.

        ``candidate_ids`` names candidates as the navigator numbers them (default: index).
        """
        cfg = self.config
        cur = self.current
        if not cfg.enabled or cur is None:
            return ""
        ids = list(candidate_ids) if candidate_ids is not None else [c.index for c in candidates]
        n = len(self.memory)
        lines = [
            f"Visual memory: {n} places explored in {len(self.history)} steps, "
            f"{self._revisits} revisits so far.",
            self._current_line(cur),
            self._recent_line(),
        ]
        for cid, cand in zip(ids[:NUM_VIEWS], candidates[:NUM_VIEWS], strict=False):
            lines.append(self._candidate_line(cid, cand))
        lines.append(
            "Prefer high-priority candidates (unexplored directions) and avoid low-priority ones "
            "(places already visited several times), but never at the cost of violating the "
            "instruction."
        )
        return "\n".join(lines)

    def _current_line(self, cur: Localization) -> str:
        c = cur.visit_count
        if cur.is_revisit:
            first = self.memory.created_step(cur.node)
            return (
                f"Current place: {cur.node}, a revisit (visit {c}, first seen at step {first}, "
                f"similarity {cur.similarity:.2f})."
            )
        return f"Current place: {cur.node}, new (not seen before)."

    def _recent_line(self) -> str:
        k = self.config.recent_window
        recent = [str(loc.node) for loc in self.history[-k:]]
        counts = self.memory.visit_counts()
        top = np.argsort(-counts, kind="stable")[: self.config.top_visited]
        busy = [f"{int(i)} ({int(counts[i])}x)" for i in top if counts[i] > 1]
        text = f"Last {len(recent)} places: {' -> '.join(recent)}."
        return text + (f" Most visited: {', '.join(busy)}." if busy else "")

    @staticmethod
    def _candidate_line(cid: int | str, c: CandidateMemory) -> str:
        if c.matched_node is None:
            seen = "nothing similar in memory"
        elif c.looks_visited:
            seen = f"looks like place {c.matched_node}, visited {c.matched_visits}x"
        else:
            seen = f"closest place {c.matched_node} (similarity {c.similarity:.2f})"
        return f"Candidate {cid}: {c.priority_word} priority (novelty {c.novelty:.2f}; {seen})."

    # -- serialisation --------------------------------------------------------------------------
    def to_json(self, *, include_embeddings: bool = False) -> dict[str, Any]:
        """The graph plus the per-step localisations (u_t sequence) for logs and plots;
        ``include_embeddings`` adds what continuing the episode needs (the per-house sums)."""
        data: dict[str, Any] = {
            "enabled": self.config.enabled,
            "revisits": self._revisits,
            "graph": self.memory.to_json(include_embeddings=include_embeddings),
            "steps": [loc.to_json() for loc in self.history],
        }
        if include_embeddings:
            data["episode_views"] = {
                "seen": self._seen,
                "view_sum": None if self._view_sum is None else self._view_sum.tolist(),
                "depth_sum": None if self._depth_sum is None else self._depth_sum.tolist(),
            }
        return data

    @classmethod
    def from_json(cls, data: Mapping[str, Any], config: LocalerConfig | None = None) -> Localer:
        """Rebuild from ``to_json(include_embeddings=True)``; continue the episode from there."""
        loc = cls(config)
        loc.memory = VisualGraphMemory.from_json(data["graph"])
        loc.history = [Localization(**s) for s in data.get("steps", [])]
        loc._revisits = int(data.get("revisits", sum(s.is_revisit for s in loc.history)))
        seen = data.get("episode_views")
        if seen is not None:
            loc._seen = int(seen["seen"])
            for name in ("view_sum", "depth_sum"):
                if seen[name] is not None:
                    setattr(loc, f"_{name}", np.asarray(seen[name], dtype=np.float32))
        return loc
