"""``himemvln bench waypoints``: are the waypoint candidates useful and safe on real paths?

Along every gt path of a house split, at positions ``--stride`` gt locations apart (1 m by
default), the agent's panorama is rendered facing the way the path arrives there (the start
heading at the start), the predictor is told the way back is behind (none at the start, as
the agent tells it), and its candidates are scored:

* ``reference_recall``: share of positions where some candidate lies within 30 degrees of the
  direction to the gt location 2 m further along the path (the move a perfect navigator would
  want to pick);
* ``reachable``: share of candidates a straight move reaches: every point of the segment from
  the position to the candidate is navigable on the house's grid (eroded by the agent radius,
  the same test the env's forward sub-steps pass).

Targets: reference_recall >= 0.9, reachable >= 0.95.

Also reported, to read those two against: ``oracle_recall``, the share of positions where
*some* straight move of at least 0.5 m within 30 degrees of that direction is navigable on
the grid, an upper bound on the recall of any predictor whose candidates are all reachable.
It is below 1 because gt paths bend round door frames and furniture close by (5 cm beyond
the agent radius where the floor allows, see ``NavGrid.clear_path``): where a path bends round
a corner, the straight line to the point 2 m on cuts through the corner, and so does
everything near it. (On plain shortest paths, which graze every corner at the radius, the
bound was 0.895 on ``house-val``: below the recall target itself.)
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from dataclasses import dataclass
from typing import Any

TARGETS = {"reference_recall": 0.9, "reachable": 0.95}
LOOKAHEAD_M = 2.0
RECALL_ANGLE_DEG = 30.0
GT_STEP_M = 0.25
ORACLE_MOVE_M = 0.5


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "waypoints",
        help="candidate quality along gt paths: reference recall and straight-move reachability",
        description="Walk the gt paths of a house split and score the waypoint predictor: "
        "reference_recall (a candidate within 30 deg of the gt location 2 m ahead; target "
        ">= 0.9) and reachable (share of candidates a straight move reaches; target >= 0.95).",
    )
    parser.add_argument("--split", default="house-val", help="built-in house split")
    parser.add_argument("--limit", type=int, default=None, help="first N episodes only")
    parser.add_argument("--stride", type=int, default=4, help="gt locations between positions")
    parser.add_argument("--predictor", default="depth", help="waypoint predictor name")
    parser.add_argument(
        "--forward-bonus",
        type=float,
        default=None,
        metavar="W",
        help="depth predictor: bonus of the directions ahead (default: the predictor's, 0)",
    )
    parser.add_argument(
        "--back-weight",
        type=float,
        default=None,
        metavar="W",
        help="depth predictor: worth of covering the way back after a move, 0..1 (default: "
        "the predictor's, 0; 1 spreads the candidates evenly all round)",
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


@dataclass
class Tally:
    positions: int = 0
    recalled: int = 0
    candidates: int = 0
    reachable: int = 0
    empty: int = 0  # positions with no candidate at all
    feasible: int = 0  # positions where some reachable move lies within 30 deg (oracle)

    def add(self, other: Tally) -> None:
        for name in self.__dataclass_fields__:
            setattr(self, name, getattr(self, name) + getattr(other, name))


def _positions(locations: list[tuple[float, float]], stride: int) -> list[tuple[int, int]]:
    """(index, index of the location 2 m ahead) pairs; positions within 0.5 m of the end and
    repeated locations are skipped."""
    ahead = int(round(LOOKAHEAD_M / GT_STEP_M))
    out = []
    last = len(locations) - 1
    for i in range(0, last, max(stride, 1)):
        j = min(i + ahead, last)
        if math.dist(locations[i], locations[j]) >= 0.5:
            out.append((i, j))
    return out


def score_episode(scene: Any, predictor: Any, episode: Any, gt: Any, stride: int) -> Tally:
    """Tally one episode: render at each sampled gt position and test the candidates."""
    from himemvln.core import (
        angle_difference,
        forward_vector,
        heading_from_quaternion,
        heading_towards,
    )

    locs = [(float(p[0]), float(p[2])) for p in gt.locations]
    tally = Tally()
    for i, j in _positions(locs, stride):
        here = locs[i]
        if i == 0:
            heading = heading_from_quaternion(episode.start_rotation)
        else:
            prev = locs[i - 1]
            heading = heading_towards(here[0] - prev[0], here[1] - prev[1])
        pano = scene.renderer.render(here, heading)
        # The agent faces the way it arrived, so the way back is behind it; at the start
        # there is none.
        candidates = predictor.predict(pano, came_from=None if i == 0 else math.pi)
        target = heading_towards(locs[j][0] - here[0], locs[j][1] - here[1])
        tally.positions += 1
        tally.empty += not candidates
        hit = False
        for wp in candidates:
            world = heading + wp.angle
            if angle_difference(world, target) <= math.radians(RECALL_ANGLE_DEG):
                hit = True
            dx, dz = forward_vector(world)
            end = (here[0] + wp.distance * dx, here[1] + wp.distance * dz)
            tally.candidates += 1
            tally.reachable += bool(scene.grid.segment_free(here, end))
        tally.recalled += hit
        tally.feasible += _feasible(scene.grid, here, target)
    return tally


def _feasible(grid: Any, here: tuple[float, float], target: float) -> bool:
    """Is some straight 0.5 m move within 30 degrees of ``target`` navigable (3-degree steps)?"""
    from himemvln.core import forward_vector

    for k in range(-10, 11):
        dx, dz = forward_vector(target + math.radians(3.0 * k))
        if grid.segment_free(here, (here[0] + ORACLE_MOVE_M * dx, here[1] + ORACLE_MOVE_M * dz)):
            return True
    return False


def measure(
    split: str,
    limit: int | None,
    stride: int,
    predictor_name: str,
    forward_bonus: float | None = None,
    back_weight: float | None = None,
) -> dict[str, Any]:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from himemvln.datasets.r2r import load_episodes, load_ground_truth
    from himemvln.datasets.splits import resolve_split
    from himemvln.envs.house.env import HouseEnv, HouseEnvConfig, house_spec_provider
    from himemvln.perception import make_waypoint_predictor

    files = resolve_split(split)
    episodes = load_episodes(files.episodes_path)[: limit if limit else None]
    gt = load_ground_truth(files.gt_path, episodes=episodes)
    config = HouseEnvConfig()
    env = HouseEnv(house_spec_provider(files.houses_dir), config)
    cfg: dict[str, Any] = {"agent_radius": config.agent_radius} if predictor_name == "depth" else {}
    if forward_bonus is not None:
        cfg["forward_bonus"] = forward_bonus
    if back_weight is not None:
        cfg["back_weight"] = back_weight
    predictor = make_waypoint_predictor(predictor_name, **cfg)
    total = Tally()
    per_episode = []
    predict_ms: list[float] = []
    timed = _Timed(predictor, predict_ms)
    columns = (
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    try:
        with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
            task = bar.add_task(f"waypoints on {split}", total=len(episodes))
            for ep in episodes:
                t = score_episode(env.scene(ep.scene_id), timed, ep, gt[ep.episode_id], stride)
                total.add(t)
                per_episode.append((ep.episode_id, t))
                bar.advance(task)
    finally:
        env.close()
    recall = total.recalled / total.positions if total.positions else float("nan")
    reachable = total.reachable / total.candidates if total.candidates else float("nan")
    worst = sorted(per_episode, key=lambda e: e[1].recalled / max(e[1].positions, 1))[:5]
    return {
        "bench": "waypoints",
        "split": split,
        "predictor": predictor_name,
        "forward_bonus": forward_bonus,
        "back_weight": back_weight,
        "agent_radius": config.agent_radius,
        "episodes": len(episodes),
        "positions": total.positions,
        "candidates": total.candidates,
        "candidates_per_position": total.candidates / max(total.positions, 1),
        "positions_without_candidates": total.empty,
        "reference_recall": recall,
        "reachable": reachable,
        "oracle_recall": total.feasible / total.positions if total.positions else float("nan"),
        "targets": TARGETS,
        "meets_targets": recall >= TARGETS["reference_recall"]
        and reachable >= TARGETS["reachable"],
        "predict_median_ms": statistics.median(predict_ms) if predict_ms else None,
        "worst_recall_episodes": [
            {"episode_id": eid, "recall": t.recalled / max(t.positions, 1)} for eid, t in worst
        ],
    }


class _Timed:
    """Wraps a predictor to record its time per call."""

    def __init__(self, predictor: Any, times: list[float]) -> None:
        self._predictor, self._times = predictor, times

    def predict(self, panorama: Any, came_from: float | None = None) -> Any:
        t0 = time.perf_counter()
        out = self._predictor.predict(panorama, came_from=came_from)
        self._times.append((time.perf_counter() - t0) * 1000.0)
        return out


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from himemvln.bench.output import print_json
    from himemvln.errors import ConfigError

    if args.limit is not None and args.limit < 1:
        raise ConfigError("bench waypoints: --limit must be >= 1")
    if args.stride < 1:
        raise ConfigError("bench waypoints: --stride must be >= 1")
    for flag, value, low, high in (
        ("--forward-bonus", args.forward_bonus, 0.0, math.inf),
        ("--back-weight", args.back_weight, 0.0, 1.0),
    ):
        if value is None:
            continue
        if args.predictor != "depth":
            raise ConfigError(f"bench waypoints: {flag} is a depth predictor option")
        if not low <= value <= high:
            bound = f">= {low:g}" if high == math.inf else f"in [{low:g}, {high:g}]"
            raise ConfigError(f"bench waypoints: {flag} must be {bound}, got {value:g}")
    report = measure(
        args.split,
        args.limit,
        args.stride,
        args.predictor,
        args.forward_bonus,
        args.back_weight,
    )
    if args.json:
        print_json(report)
        return 0
    table = Table(
        title=f"Waypoints on {report['split']} ({report['episodes']} episodes, "
        f"{report['positions']} positions, predictor {report['predictor']})"
    )
    for col in ("metric", "value", "target", "ok"):
        table.add_column(col, justify="right")
    for metric, target in TARGETS.items():
        value = report[metric]
        table.add_row(metric, f"{value:.3f}", f">= {target}", "yes" if value >= target else "NO")
    table.add_row("oracle_recall (upper bound)", f"{report['oracle_recall']:.3f}", "", "")
    table.add_row("candidates / position", f"{report['candidates_per_position']:.2f}", "", "")
    table.add_row("predict median ms", f"{report['predict_median_ms']:.1f}", "", "")
    Console().print(table)
    return 0
