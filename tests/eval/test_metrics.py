"""VLN-CE and navigation-amnesia metrics against hand-computed trajectories."""

from __future__ import annotations

import ast
import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

import himemvln.eval.metrics as metrics_module
from himemvln.core.types import Episode, Goal, Instruction, TrajectoryRecord, Vec3
from himemvln.datasets.r2r import load_episodes, load_ground_truth
from himemvln.eval.metrics import (
    METRIC_KEYS,
    EpisodeMetrics,
    aggregate,
    decision_ends,
    dtw_distance,
    episode_metrics,
    loop_count,
    ndtw,
    returning_steps,
    reversal_rate,
    revisit_rate,
    trajectory_length,
)

# An L-shaped gt path: 3 m along +x, then 4 m along +z, 0.25 m apart (29 locations, 7 m).
GT_L: tuple[Vec3, ...] = tuple(
    [(0.25 * i, 0.0, 0.0) for i in range(12)] + [(3.0, 0.0, 0.25 * i) for i in range(17)]
)
GOAL: Vec3 = (3.0, 0.0, 4.0)


def _episode(d0: float = 6.5, episode_id: str = "1") -> Episode:
    # d0 below the 7 m walked: the geodesic cuts the corner a little
    return Episode(
        episode_id=episode_id,
        trajectory_id=1,
        scene_id="test",
        start_position=GT_L[0],
        start_rotation=(0.0, 0.0, 0.0, 1.0),
        goals=(Goal(GOAL, 3.0),),
        instruction=Instruction("walk"),
        geodesic_distance=d0,
    )


def _remaining(positions: Sequence[Vec3]) -> tuple[float, ...]:
    """Geodesic to GOAL along the L (distance to the corner, then along z)."""
    out = []
    for x, _, z in positions:
        out.append(abs(3.0 - x) + 4.0 if z == 0.0 else 4.0 - z)
    return tuple(out)


def _record(
    positions: Sequence[Vec3],
    dists: Sequence[float] | None = None,
    *,
    stopped: bool = True,
    decision_indices: Sequence[int] = (),
    episode_id: str = "1",
) -> TrajectoryRecord:
    return TrajectoryRecord(
        episode_id=episode_id,
        positions=tuple(positions),
        geodesic_distances=tuple(dists if dists is not None else _remaining(positions)),
        stopped=stopped,
        collisions=0,
        steps=len(decision_indices) or 1,
        decision_indices=tuple(decision_indices),
    )


def _naive_dtw(a: np.ndarray, b: np.ndarray) -> float:
    n, m = len(a), len(b)
    d = [[math.inf] * (m + 1) for _ in range(n + 1)]
    d[0][0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            c = math.dist(a[i - 1], b[j - 1])
            d[i][j] = c + min(d[i - 1][j], d[i][j - 1], d[i - 1][j - 1])
    return d[n][m]


# --- standard metrics -----------------------------------------------------------------------


def test_following_the_gt_and_stopping() -> None:
    m = episode_metrics(_record(GT_L), _episode(6.5), GT_L, "vlnce")
    assert m.TL == pytest.approx(7.0)
    assert m.NE == 0.0
    assert m.nDTW == 1.0
    assert m.SR == 1.0 and m.OSR == 1.0
    assert m.SPL == pytest.approx(6.5 / 7.0)  # d0 / TL
    assert m.SDTW == 1.0
    assert m.revisit_rate != m.revisit_rate  # NaN: no decision indices


def test_following_every_real_gt_path(r2r_episodes_path: Path, r2r_gt_path: Path) -> None:
    episodes = load_episodes(r2r_episodes_path)
    gt = load_ground_truth(r2r_gt_path, episodes=episodes)
    for ep in episodes:
        locs = gt[ep.episode_id].locations
        goal = np.asarray(ep.goal_position)
        dists = [float(np.linalg.norm(np.asarray(p) - goal)) for p in locs]
        m = episode_metrics(_record(locs, dists, episode_id=ep.episode_id), ep, locs, "vlnce")
        tl = trajectory_length(locs)
        assert m.nDTW == 1.0 and m.SR == 1.0 and m.SDTW == 1.0
        assert m.TL == pytest.approx(tl)
        assert m.SPL == pytest.approx(ep.geodesic_distance / max(ep.geodesic_distance, tl))


def test_trajectory_length_sums_euclidean_steps() -> None:
    assert trajectory_length([(0, 0, 0), (3, 0, 4)]) == 5.0
    assert trajectory_length([(0, 0, 0), (3, 0, 4), (3, 0, 4), (3, 2, 4)]) == 7.0
    assert trajectory_length([(1, 2, 3)]) == 0.0


def test_dtw_by_hand() -> None:
    # cost rows [0, 1, 2] and [2, 1, 0]: best warp (0,0) (1,1) (1,2) costs 0 + 1 + 0
    a = [(0.0, 0.0, 0.0), (2.0, 0.0, 0.0)]
    b = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)]
    assert dtw_distance(a, b) == 1.0
    assert ndtw(a, b) == pytest.approx(math.exp(-1.0 / (3 * 3.0)))
    assert dtw_distance([(0, 0, 0)], [(3, 0, 4), (0, 0, 0)]) == 5.0


def test_offset_path_gives_the_hand_computed_dtw() -> None:
    # The gt shifted 0.5 m sideways on its first leg (straight, 12 points): every warp needs at
    # least 12 cells, each at least 0.5 m away, and the diagonal achieves that: DTW = 12 * 0.5.
    leg = GT_L[:12]
    shifted = [(x, y, z - 0.5) for x, y, z in leg]
    assert dtw_distance(shifted, leg) == pytest.approx(6.0)
    assert ndtw(shifted, leg) == pytest.approx(math.exp(-6.0 / (12 * 3.0)))
    # the same 0.5 m up (y) on the whole L
    lifted = [(x, y + 0.5, z) for x, y, z in GT_L]
    m = episode_metrics(_record(lifted, _remaining(GT_L)), _episode(), GT_L, "vlnce")
    assert m.nDTW == pytest.approx(math.exp(-(29 * 0.5) / (29 * 3.0)))
    assert m.SDTW == pytest.approx(m.nDTW)


def test_dtw_matches_the_textbook_double_loop() -> None:
    rng = np.random.default_rng(7)
    for n, m in [(1, 1), (1, 9), (9, 1), (13, 5), (40, 60)]:
        a, b = rng.normal(size=(n, 3)) * 3, rng.normal(size=(m, 3)) * 3
        assert dtw_distance(a, b) == pytest.approx(_naive_dtw(a, b), rel=1e-12)


def test_dtw_200_by_200_is_quick() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.random((200, 3)), rng.random((200, 3))
    start = time.perf_counter()
    dtw_distance(a, b)
    assert time.perf_counter() - start < 0.5


def test_ndtw_drops_repeated_positions() -> None:
    # a blocked sub-step records the same position again; VLN-CE's measure ignores it
    path = list(GT_L[:5]) + [GT_L[4]] * 3 + list(GT_L[5:])
    assert ndtw(path, GT_L) == 1.0


def test_stop_missing_flips_sr_only_under_vlnce() -> None:
    rec = _record(GT_L, stopped=False)
    vlnce = episode_metrics(rec, _episode(), GT_L, "vlnce")
    opennav = episode_metrics(rec, _episode(), GT_L, "opennav")
    assert vlnce.SR == 0.0 and vlnce.SPL == 0.0 and vlnce.SDTW == 0.0
    assert opennav.SR == 1.0 and opennav.SPL == pytest.approx(6.5 / 7.0)
    assert vlnce.OSR == opennav.OSR == 1.0
    assert vlnce.nDTW == opennav.nDTW == 1.0


def test_three_metres_exactly_succeeds_only_under_opennav() -> None:
    path = list(GT_L[:17])  # ends 3 m before the goal along the path
    dists = _remaining(path)
    assert dists[-1] == 3.0
    assert episode_metrics(_record(path, dists), _episode(), GT_L, "vlnce").SR == 0.0
    assert episode_metrics(_record(path, dists), _episode(), GT_L, "vlnce").OSR == 0.0
    assert episode_metrics(_record(path, dists), _episode(), GT_L, "opennav").SR == 1.0
    assert episode_metrics(_record(path, dists), _episode(), GT_L, "opennav").OSR == 1.0


def test_oracle_success_without_success() -> None:
    # walks to the goal's neighbourhood, then walks away again
    path = list(GT_L) + [(3.0, 0.0, 4.0 - 0.25 * i) for i in range(1, 17)]
    dists = _remaining(GT_L) + tuple(0.25 * i for i in range(1, 17))
    m = episode_metrics(_record(path, dists), _episode(), GT_L, "vlnce")
    assert m.OSR == 1.0 and m.SR == 0.0 and m.NE == 4.0
    assert m.TL == pytest.approx(11.0)


def test_spl_when_nothing_to_walk() -> None:
    ep = _episode(d0=0.0)
    m = episode_metrics(_record([GT_L[0]], [0.0]), ep, [GT_L[0]], "vlnce")
    assert m.SR == 1.0 and m.SPL == 1.0 and m.TL == 0.0


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="Unknown protocol 'habitat'"):
        episode_metrics(_record(GT_L), _episode(), GT_L, "habitat")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="scored against episode 2"):
        episode_metrics(_record(GT_L), _episode(episode_id="2"), GT_L, "vlnce")
    with pytest.raises(ValueError, match="non-empty"):
        ndtw(GT_L, [])
    with pytest.raises(ValueError, match="no episodes"):
        aggregate([])


# --- navigation amnesia ---------------------------------------------------------------------


def _ends(*xz: tuple[float, float]) -> np.ndarray:
    return np.array([(x, 0.0, z) for x, z in xz])


SQUARE = [(0, 0), (2, 0), (2, 2), (0, 2)]


def test_straight_walk_has_no_amnesia() -> None:
    ends = _ends((0, 0), (2, 0), (4, 0), (6, 0))
    assert revisit_rate(ends) == 0.0
    assert loop_count(ends) == 0
    assert reversal_rate(ends) == 0.0


def test_one_lap_of_a_square() -> None:
    ends = _ends(*SQUARE, (0, 0))
    assert revisit_rate(ends) == 1 / 4  # only the last end is back (at the start)
    assert loop_count(ends) == 1
    assert reversal_rate(ends) == 0.0  # 90 degree turns are not reversals


def test_three_laps_of_a_square_are_three_loops() -> None:
    ends = _ends(*(SQUARE * 3), (0, 0))
    assert loop_count(ends) == 3
    assert revisit_rate(ends) == 9 / 12  # every end after the first lap is on covered ground


def test_shuttling() -> None:
    # A-B-A-B-A, 2 m apart: every move reverses, every end from the second move on is a revisit
    ends = _ends((0, 0), (2, 0), (0, 0), (2, 0), (0, 0))
    assert reversal_rate(ends) == 1.0
    assert revisit_rate(ends) == 3 / 4
    assert loop_count(ends) == 2  # two returns to A (B's return sits inside the first loop)
    assert list(returning_steps(ends)) == [False, False, True, True, True]


def test_backtracking_a_corridor_is_one_loop() -> None:
    ends = _ends((0, 0), (2, 0), (4, 0), (6, 0), (8, 0), (6, 0), (4, 0), (2, 0), (0, 0))
    assert loop_count(ends) == 1
    assert revisit_rate(ends) == 4 / 8
    assert reversal_rate(ends) == pytest.approx(1 / 7)


def test_lingering_in_the_same_ball_counts_once() -> None:
    ends = _ends((0, 0), (3, 0), (0, 0), (0.3, 0), (0, 0.3), (0.2, 0.2))
    assert loop_count(ends) == 1
    assert revisit_rate(ends) == 4 / 5


def test_two_separate_returns_are_two_loops() -> None:
    # out east and back, then out north and back
    ends = _ends((0, 0), (3, 0), (0, 0), (0, 3), (0, 0))
    assert loop_count(ends) == 2
    assert revisit_rate(ends) == 2 / 4
    assert reversal_rate(ends) == 2 / 3  # back, turn north (90 deg), back


def test_small_dither_is_a_revisit_but_no_loop() -> None:
    # 0.5 m forth and back never leaves the 1 m ball: no "two moves away"
    ends = _ends((0, 0), (0.5, 0), (0, 0))
    assert revisit_rate(ends) == 1 / 2
    assert loop_count(ends) == 0
    assert reversal_rate(ends) == 1.0


def test_adjacent_end_is_not_a_revisit() -> None:
    ends = _ends((0, 0), (2, 0), (2.5, 0))
    assert revisit_rate(ends) == 0.0


def test_reversal_threshold_is_150_degrees() -> None:
    for degrees, expected in [(150.0, 1.0), (149.0, 0.0), (180.0, 1.0), (-150.0, 1.0)]:
        a = math.radians(degrees)
        ends = _ends((0, 0), (1, 0), (1 + math.cos(a), math.sin(a)))
        assert reversal_rate(ends) == expected, degrees


def test_zero_length_moves_are_skipped() -> None:
    # a blocked move (same end) between an east move and a west move: still one reversal
    ends = _ends((0, 0), (2, 0), (2, 0), (0, 0))
    assert reversal_rate(ends) == 1.0
    assert math.isnan(reversal_rate(_ends((0, 0), (2, 0))))  # one move: no pair to compare
    assert math.isnan(revisit_rate(_ends((0, 0))))


def test_decision_ends_from_sub_steps() -> None:
    # three moves of 0.25 m sub-steps east, back west, north; then STOP (repeated index)
    east = [(0.25 * i, 0.0, 0.0) for i in range(9)]  # 0 .. 2 m
    west = [(2.0 - 0.25 * i, 0.0, 0.0) for i in range(1, 9)]  # back to 0
    north = [(0.0, 0.0, -0.25 * i) for i in range(1, 9)]
    positions = east + west + north
    rec = _record(positions, [1.0] * len(positions), decision_indices=[0, 8, 16, 24, 24])
    ends = decision_ends(rec)
    assert ends is not None
    assert ends.tolist() == [[0, 0, 0], [2, 0, 0], [0, 0, 0], [0, 0, -2]]
    m = episode_metrics(rec, _episode(), GT_L, "vlnce")
    assert m.revisit_rate == pytest.approx(1 / 3)
    assert m.loop_count == 1.0
    assert m.reversal_rate == pytest.approx(1 / 2)
    # a missing leading 0 is the start anyway
    rec2 = _record(positions, [1.0] * len(positions), decision_indices=[8, 16, 24])
    assert decision_ends(rec2).tolist() == ends.tolist()  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="outside"):
        decision_ends(_record(positions, [1.0] * len(positions), decision_indices=[0, 99]))


def test_aggregate_is_the_episode_mean_and_skips_nan() -> None:
    with_indices = episode_metrics(
        _record(GT_L, decision_indices=[0, 11, 28]), _episode(), GT_L, "vlnce"
    )
    without = episode_metrics(_record(GT_L, stopped=False), _episode(), GT_L, "vlnce")
    assert math.isnan(without.loop_count)
    agg = aggregate([with_indices, without])
    assert agg["SR"] == 0.5
    assert agg["nDTW"] == 1.0
    assert agg["revisit_rate"] == with_indices.revisit_rate == 0.0
    assert agg["loop_count"] == 0.0
    assert math.isnan(aggregate([without])["reversal_rate"])
    assert set(agg) == set(with_indices.as_dict())
    assert set(METRIC_KEYS) <= set(agg) and {"steps", "collisions"} <= set(agg)


def test_episode_metrics_is_frozen() -> None:
    m = episode_metrics(_record(GT_L), _episode(), GT_L, "vlnce")
    assert isinstance(m, EpisodeMetrics)
    with pytest.raises(AttributeError):
        m.SR = 0.0  # type: ignore[misc]


def test_metrics_module_imports_only_core_and_numpy() -> None:
    tree = ast.parse(Path(metrics_module.__file__).read_text())
    allowed_std = {"__future__", "math", "collections", "dataclasses", "typing"}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""]
        else:
            continue
        for name in names:
            top = name.split(".")[0]
            assert top in allowed_std | {"numpy"} or name.startswith("himemvln.core"), name
