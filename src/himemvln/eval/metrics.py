"""VLN-CE metrics and three navigation-amnesia metrics, as pure functions of a trajectory.

Inputs are a :class:`TrajectoryRecord` (every recorded position with its geodesic distance to
the goal, STOP, collisions, decision steps), the :class:`Episode` and its dense gt locations.
Nothing here reads a simulator: the record is the whole truth.

Standard metrics (VLN-CE; ``d_i`` = geodesic distance at recorded position ``i``):

- ``TL``  trajectory length: sum of the Euclidean (3-D) distances between consecutive positions.
- ``NE``  navigation error: ``d_last``, the geodesic distance to the goal where the agent ended.
- ``OSR`` oracle success: ``min_i d_i < 3 m`` (``<= 3 m`` under ``opennav``).
- ``SR``  success: ``vlnce``: STOP was called and ``NE < 3 m``; ``opennav``: ``NE <= 3 m``,
  STOP not needed (the evaluation of the zero-shot papers this project compares with).
- ``SPL`` ``SR * d0 / max(d0, TL)``, ``d0`` = the episode's geodesic start distance
  (``SR`` when ``d0 = TL = 0``).
- ``nDTW`` ``exp(-DTW(path, gt) / (|gt| * 3 m))``: exact dynamic time warping with Euclidean
  point distance between the recorded positions (consecutive repeats dropped, as VLN-CE's
  measure does) and the gt locations.
- ``SDTW`` ``SR * nDTW``.

Navigation-amnesia metrics (no standard exists; defined here). They look at *decision ends*
``p_0, ..., p_K``: ``p_0`` the start, ``p_k`` the position where decision step ``k`` ended
(``record.decision_indices``; repeated indices, e.g. the STOP step, are collapsed). A record
without ``decision_indices`` has no decision steps to look at: the three are then NaN, and
:func:`aggregate` skips NaNs (a JSON report writes them as null).

- ``revisit_rate`` (see :func:`revisit_rate`), ``loop_count`` (:func:`loop_count`),
  ``reversal_rate`` (:func:`reversal_rate`).

This module imports only ``himemvln.core`` and numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Literal, get_args

import numpy as np

from himemvln.core.geometry import angle_difference, heading_towards
from himemvln.core.types import Episode, TrajectoryRecord

SuccessProtocol = Literal["vlnce", "opennav"]
PROTOCOLS: tuple[SuccessProtocol, ...] = get_args(SuccessProtocol)

SUCCESS_DISTANCE = 3.0  # metres; R2R-CE's goal radius, also the nDTW normaliser
# metres: "the same place" for the amnesia metrics over decision ends (moves are 0.25-3 m);
# wider than calibration's TRUE_REVISIT_RADIUS (0.5 m, two panoramas showing the same place)
AMNESIA_RADIUS = 1.0
REVERSAL_ANGLE_DEG = 150.0  # a move turning back by at least this much is a reversal
_ANGLE_EPS = 1e-9  # so a move of exactly 150 degrees counts despite float rounding
_ZERO_MOVE = 1e-6  # metres: a move shorter than this has no heading

# The keys of a score report (steps and collisions are in EpisodeMetrics but not reported).
METRIC_KEYS: tuple[str, ...] = (
    "TL",
    "NE",
    "nDTW",
    "OSR",
    "SR",
    "SPL",
    "SDTW",
    "revisit_rate",
    "loop_count",
    "reversal_rate",
)


def _check_protocol(protocol: str) -> None:
    if protocol not in PROTOCOLS:
        raise ValueError(f"Unknown protocol {protocol!r}. Available: {', '.join(PROTOCOLS)}")


def _points(positions: Sequence[Sequence[float]] | np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(positions, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] == 0:
        raise ValueError(
            f"{name} must be a non-empty [N, 3] list of positions, got shape {arr.shape}"
        )
    return arr


# --------------------------------------------------------------------------------------------
# Standard VLN-CE metrics


def trajectory_length(positions: Sequence[Sequence[float]] | np.ndarray) -> float:
    """TL: sum of Euclidean distances between consecutive recorded positions (metres)."""
    p = _points(positions, "positions")
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def dtw_distance(
    a: Sequence[Sequence[float]] | np.ndarray, b: Sequence[Sequence[float]] | np.ndarray
) -> float:
    """Exact DTW between two point sequences with Euclidean point distance.

    The standard O(nm) recurrence ``D[i, j] = c(i, j) + min(D[i-1, j], D[i, j-1],
    D[i-1, j-1])``, evaluated one anti-diagonal ``i + j = s`` at a time so numpy does the inner
    loop (200 x 200 points take about 10 ms); the arithmetic is the textbook double loop's.
    """
    a, b = _points(a, "a"), _points(b, "b")
    n, m = len(a), len(b)
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    # Diagonals indexed by i (cell (i, s - i), 1-based; row/column 0 is the inf border).
    prev2 = np.full(n + 1, np.inf)  # diagonal s - 2
    prev1 = np.full(n + 1, np.inf)  # diagonal s - 1
    prev2[0] = 0.0  # D[0, 0]
    for s in range(2, n + m + 1):
        lo, hi = max(1, s - m), min(n, s - 1)
        i = np.arange(lo, hi + 1)
        cur = np.full(n + 1, np.inf)
        # D[i-1, j] and D[i, j-1] lie on diagonal s-1 (at i-1 and i), D[i-1, j-1] on s-2 at i-1
        best = np.minimum(np.minimum(prev1[lo - 1 : hi], prev1[lo : hi + 1]), prev2[lo - 1 : hi])
        cur[lo : hi + 1] = cost[i - 1, s - i - 1] + best
        prev2, prev1 = prev1, cur
    return float(prev1[n])


def _drop_repeats(p: np.ndarray) -> np.ndarray:
    """Drop consecutive identical positions (a blocked step records no new place)."""
    if len(p) < 2:
        return p
    keep = np.ones(len(p), dtype=bool)
    keep[1:] = np.any(p[1:] != p[:-1], axis=1)
    return p[keep]


def ndtw(
    positions: Sequence[Sequence[float]] | np.ndarray,
    gt_locations: Sequence[Sequence[float]] | np.ndarray,
    success_distance: float = SUCCESS_DISTANCE,
) -> float:
    """nDTW = exp(-DTW(path, gt) / (|gt| * success_distance)), consecutive repeats dropped."""
    path = _drop_repeats(_points(positions, "positions"))
    gt = _points(gt_locations, "gt_locations")
    return float(math.exp(-dtw_distance(path, gt) / (len(gt) * success_distance)))


def is_success(record: TrajectoryRecord, protocol: SuccessProtocol) -> bool:
    """SR of one episode: ``vlnce`` STOP and NE < 3 m; ``opennav`` NE <= 3 m."""
    _check_protocol(protocol)
    ne = float(record.geodesic_distances[-1])
    if protocol == "vlnce":
        return bool(record.stopped) and ne < SUCCESS_DISTANCE
    return ne <= SUCCESS_DISTANCE


def is_oracle_success(record: TrajectoryRecord, protocol: SuccessProtocol) -> bool:
    """OSR of one episode: some recorded position < 3 m from the goal (``<=`` under opennav)."""
    _check_protocol(protocol)
    best = float(min(record.geodesic_distances))
    return best < SUCCESS_DISTANCE if protocol == "vlnce" else best <= SUCCESS_DISTANCE


# --------------------------------------------------------------------------------------------
# Navigation amnesia


def decision_ends(record: TrajectoryRecord) -> np.ndarray | None:
    """``[K + 1, 3]`` decision ends ``p_0`` (start) .. ``p_K``; None without decision_indices.

    A missing leading 0 is added (the start is always ``p_0``), and consecutive repeated
    indices are collapsed: a step that recorded no new position (STOP) is not a move.
    """
    idx = [int(i) for i in record.decision_indices]
    if not idx:
        return None
    n = len(record.positions)
    bad = [i for i in idx if not 0 <= i < n]
    if bad:
        raise ValueError(
            f"TrajectoryRecord {record.episode_id}: decision index {bad[0]} outside the "
            f"{n} recorded positions"
        )
    if idx[0] != 0:
        idx.insert(0, 0)
    kept = [idx[0]] + [b for a, b in zip(idx, idx[1:], strict=False) if b != a]
    return np.asarray(record.positions, dtype=np.float64)[kept]


def _pairwise(p: np.ndarray) -> np.ndarray:
    dist: np.ndarray = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    return dist


def revisit_rate(
    ends: Sequence[Sequence[float]] | np.ndarray, radius: float = AMNESIA_RADIUS
) -> float:
    """Share of decision steps that end within ``radius`` of an earlier, non-adjacent end.

    With decision ends ``p_0`` (start) .. ``p_K``, step ``k`` (1..K) is a revisit when
    ``|p_k - p_j| <= radius`` for some ``j <= k - 2``; the immediately preceding end
    ``p_{k-1}`` does not count, since a short move always ends near it (the start does count:
    coming back to it is a revisit). Rate = revisits / K, NaN when K = 0.
    """
    p = _points(ends, "ends")
    k_steps = len(p) - 1
    if k_steps == 0:
        return math.nan
    near = np.tril(_pairwise(p) <= radius, k=-2)  # near[k, j] only for j <= k - 2
    return float(near[1:].any(axis=1).sum() / k_steps)


def _returns(p: np.ndarray, radius: float) -> np.ndarray:
    """``returns[k, j]``: decision end ``p_k`` returns to the earlier end ``p_j``."""
    n = len(p)
    dist = _pairwise(p)
    # first_exit[j]: the first l > j whose end is outside the ball around p_j (n if never)
    outside = np.triu(dist > radius, k=1)  # outside[j, l] for l > j
    first_exit = np.where(outside.any(axis=1), outside.argmax(axis=1), n)
    k = np.arange(n)[:, None]
    return (dist <= radius) & (first_exit[None, :] < k)  # j < first_exit < k, so j < k


def returning_steps(
    ends: Sequence[Sequence[float]] | np.ndarray, radius: float = AMNESIA_RADIUS
) -> np.ndarray:
    """Boolean ``[K + 1]``: does decision end ``p_k`` return to an earlier place?

    ``p_k`` returns to ``p_j`` (``j < k``) when ``|p_k - p_j| <= radius`` and some end strictly
    between them, ``p_l`` with ``j < l < k``, lay farther than ``radius`` from ``p_j``: the
    agent went away (at least two moves: it had to leave, then come back) and came back.
    """
    return np.asarray(_returns(_points(ends, "ends"), radius).any(axis=1), dtype=bool)


def loop_count(ends: Sequence[Sequence[float]] | np.ndarray, radius: float = AMNESIA_RADIUS) -> int:
    """Number of loops closed: returns to an earlier place, each counted once.

    Over decision ends ``p_0 .. p_K``, a loop closes at ``p_k`` when ``p_k`` returns to an
    earlier end (within ``radius`` of it, after having been farther than ``radius`` from it in
    between: :func:`returning_steps`) and either

    - ``p_{k-1}`` did not return: the agent came back onto covered ground from new ground, or
    - ``p_k`` returns to an end at or after the previous loop's closing end: while still on
      covered ground the agent went round once more.

    So staying inside the same 1 m ball, or walking on along a path already covered (a long
    backtrack), counts once; one lap of a square is 1 loop and three laps are 3; shuttling
    A-B-A-B-A is 2 (two returns to A); an end within ``radius`` of the previous end only
    never counts (the agent has not left).
    """
    returns = _returns(_points(ends, "ends"), radius)
    count, anchor = 0, -1  # anchor: end of the last closed loop, -1 when off covered ground
    for k in range(1, len(returns)):
        row = returns[k]
        if not row.any():
            anchor = -1
        elif anchor < 0 or row[anchor:].any():
            count, anchor = count + 1, k
    return count


def reversal_rate(
    ends: Sequence[Sequence[float]] | np.ndarray, threshold_deg: float = REVERSAL_ANGLE_DEG
) -> float:
    """Share of moves whose heading differs from the previous move's by >= ``threshold_deg``.

    A move is the floor-plane (x, z) displacement between consecutive decision ends; moves
    shorter than 1e-6 m have no heading and are skipped (the next move compares with the last
    real one). Rate = reversals / (M - 1) over the M real moves, NaN when M < 2.
    """
    p = _points(ends, "ends")
    moves = np.diff(p, axis=0)[:, [0, 2]]
    moves = moves[np.linalg.norm(moves, axis=1) > _ZERO_MOVE]
    if len(moves) < 2:
        return math.nan
    headings = [heading_towards(float(dx), float(dz)) for dx, dz in moves]
    threshold = math.radians(threshold_deg) - _ANGLE_EPS
    turns = [
        angle_difference(a, b) >= threshold for a, b in zip(headings, headings[1:], strict=False)
    ]
    return float(sum(turns) / len(turns))


# --------------------------------------------------------------------------------------------
# One episode, many episodes


@dataclass(frozen=True)
class EpisodeMetrics:
    """The metrics of one episode. SR, OSR, SPL, nDTW, SDTW and the rates are in [0, 1];
    the amnesia metrics are NaN when the record has no decision_indices."""

    TL: float
    NE: float
    nDTW: float
    OSR: float
    SR: float
    SPL: float
    SDTW: float
    revisit_rate: float
    loop_count: float
    reversal_rate: float
    steps: int
    collisions: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def episode_metrics(
    record: TrajectoryRecord,
    episode: Episode,
    gt_locations: Sequence[Sequence[float]] | np.ndarray,
    protocol: SuccessProtocol,
) -> EpisodeMetrics:
    """Every metric of one executed episode under ``protocol`` ("vlnce" or "opennav")."""
    _check_protocol(protocol)
    if record.episode_id != episode.episode_id:
        raise ValueError(
            f"record of episode {record.episode_id} scored against episode {episode.episode_id}"
        )
    tl = trajectory_length(record.positions)
    sr = 1.0 if is_success(record, protocol) else 0.0
    d0 = float(episode.geodesic_distance)
    longest = max(d0, tl)
    spl = sr * d0 / longest if longest > 0 else sr
    nd = ndtw(record.positions, gt_locations)
    ends = decision_ends(record)
    if ends is None:
        revisit = loops = reversal = math.nan
    else:
        revisit, loops, reversal = revisit_rate(ends), float(loop_count(ends)), reversal_rate(ends)
    return EpisodeMetrics(
        TL=tl,
        NE=float(record.geodesic_distances[-1]),
        nDTW=nd,
        OSR=1.0 if is_oracle_success(record, protocol) else 0.0,
        SR=sr,
        SPL=spl,
        SDTW=sr * nd,
        revisit_rate=revisit,
        loop_count=loops,
        reversal_rate=reversal,
        steps=int(record.steps),
        collisions=int(record.collisions),
    )


def aggregate(metrics: Sequence[EpisodeMetrics]) -> dict[str, float]:
    """Episode means of every field; NaNs (unmeasurable amnesia metrics) are skipped, and a
    metric NaN in every episode stays NaN."""
    if not metrics:
        raise ValueError("no episodes to aggregate")
    out: dict[str, float] = {}
    for f in fields(EpisodeMetrics):
        values = [float(getattr(m, f.name)) for m in metrics]
        finite = [v for v in values if not math.isnan(v)]
        out[f.name] = sum(finite) / len(finite) if finite else math.nan
    return out
