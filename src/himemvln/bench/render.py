"""``himemvln bench render``: the house world's speed — panorama, step, geodesic field.

- panorama: one full panorama (12 x 224 RGB, 12 x 256 depth, instance ids) from a fixed pose
  set, headings varied; target <= 150 ms.
- step: one ``HouseEnv.step`` (turn, up to 8 sub-steps of 0.25 m with collision checks and
  geodesic lookups, then the panorama); no target of its own, it is a panorama plus a little.
- geodesic field: fast marching over a ~20 m x 20 m house's navigable grid (5 cm cells) to a
  fresh goal, cache cleared each time; target <= 30 ms.
- fmm floor: ``scikit-fmm`` alone, the second-order distance pass the geodesic field makes, on
  the very inputs it gets for the same goals in the same order (no setup, no post-processing):
  what a field by this solver at this cell size cannot go below on the machine (no target; it
  reads the one above).

The house is ``generate_house(seed, num_rooms=9, footprint=(20, 20))``. Times are medians of
``--repeats`` runs after two warm-up runs, in wall-clock time (what a caller waits; a busy
machine reads slower), with the CPU time of all threads beside it. The load average is
printed too, so a figure taken on a shared machine can be read for what it is.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import statistics
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from himemvln.envs.house.navgrid import NavGrid

TARGETS_MS = {"panorama": 150.0, "step": None, "geodesic_field": 30.0, "fmm_floor": None}


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "render",
        help="house world: panorama, step and geodesic field times",
        description="Median milliseconds of one panorama (12 x 224 RGB + 12 x 256 depth + "
        "ids; target <= 150 ms), one env step (move + panorama + geodesic lookups) and one "
        "geodesic field on a 20 m x 20 m house (target <= 30 ms).",
    )
    parser.add_argument("--repeats", type=int, default=15, help="timed runs per figure")
    parser.add_argument("--seed", type=int, default=7, help="house seed")
    parser.add_argument(
        "--threads", type=int, default=0, help="render threads (default 0: min(2, cpu count))"
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument(
        "--env",
        choices=("house", "mesh"),
        default="house",
        help="house: the house world; mesh: a scene mesh (--scene FILE)",
    )
    from himemvln.bench import render_mesh  # light: it imports nothing heavy at module level

    render_mesh.add_arguments(parser)
    parser.set_defaults(func=run)


def _median_ms(fn: Any, repeats: int, warmup: int = 2) -> dict[str, float]:
    """Median and p90 wall milliseconds, and median CPU milliseconds (all threads) per call."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall.append((time.perf_counter() - t0) * 1000.0)
        cpu.append((time.process_time() - c0) * 1000.0)
    wall.sort()
    return {
        "median_ms": statistics.median(wall),
        "p90_ms": wall[int(0.9 * (len(wall) - 1))],
        "cpu_ms": statistics.median(cpu),
    }


def measure(repeats: int = 15, seed: int = 7, threads: int = 0) -> dict[str, Any]:
    from himemvln.core import Episode, Goal, Instruction, MoveTo, quaternion_from_heading
    from himemvln.envs.house.env import HouseEnv, HouseEnvConfig
    from himemvln.envs.house.generate import generate_house
    from himemvln.envs.house.mesh import build_mesh
    from himemvln.envs.house.navgrid import NavGrid
    from himemvln.envs.house.surfaces import house_renderer
    from himemvln.envs.raycast import CameraConfig

    spec = generate_house(seed, num_rooms=9, footprint=(20.0, 20.0))
    grid = NavGrid(spec)
    mesh = build_mesh(spec)
    rng = random.Random(seed)
    points = [_sample(grid, rng) for _ in range(repeats + 2)]
    x0, z0, x1, z1 = spec.bounds()
    out: dict[str, Any] = {
        "house": {
            "house_id": spec.house_id,
            "size_m": [round(x1 - x0, 2), round(z1 - z0, 2)],
            "rooms": len(spec.rooms),
            "objects": len(spec.objects),
            "faces": mesh.num_faces,
            "grid_cells": list(grid.frame.shape),
        },
        "cpu_count": os.cpu_count(),
        "load_average": [round(v, 2) for v in os.getloadavg()]
        if hasattr(os, "getloadavg")
        else None,
    }
    results: list[dict[str, Any]] = []

    with house_renderer(mesh, CameraConfig(threads=threads)) as renderer:
        out["render_threads"] = renderer.threads
        k = iter(range(10**9))

        def pano() -> None:
            i = next(k)
            renderer.render(points[i % len(points)], 0.7 * i)

        results.append({"figure": "panorama", **_median_ms(pano, repeats)})

    goal = points[0]
    start = max(points[1:], key=lambda p: grid.geodesic_distance(p, goal))
    episode = Episode(
        "bench",
        0,
        spec.scene_id,
        (start[0], 0.0, start[1]),
        quaternion_from_heading(0.0),
        (Goal((goal[0], 0.0, goal[1]), 3.0),),
        Instruction("bench"),
        grid.geodesic_distance(start, goal),
    )
    env = HouseEnv(
        {spec.house_id: spec}, HouseEnvConfig(max_decision_steps=10**6, render_threads=threads)
    )
    env.reset(episode)
    moves = random.Random(seed + 1)

    def step() -> None:
        env.step(MoveTo(moves.random() * 2 * math.pi, 0.25 * (4 + int(moves.random() * 5))))

    results.append({"figure": "step", **_median_ms(step, repeats)})
    env.close()

    goals = iter(points * 3)

    def field() -> None:
        grid.clear_cache()
        grid.geodesic_field(next(goals))

    results.append({"figure": "geodesic_field", **_median_ms(field, repeats)})
    results.append({"figure": "fmm_floor", **_median_ms(_bare_fmm(grid, points * 3), repeats)})
    for r in results:
        target = TARGETS_MS[r["figure"]]
        r["target_ms"] = target
        r["meets_target"] = None if target is None else r["median_ms"] <= target
    out["results"] = results
    return out


def _sample(grid: NavGrid, rng: random.Random) -> tuple[float, float]:
    """A navigable point of the bench house (a generated house always has one)."""
    point = grid.sample_point(rng)
    if point is None:
        raise RuntimeError("bench render: the bench house has no navigable cell")
    return point


def _bare_fmm(grid: Any, goals: list[tuple[float, float]]) -> Any:
    """scikit-fmm alone on the inputs the geodesic field gives it for ``goals`` in turn
    (``NavigableGrid.march_input``, built beforehand): the solver's own time, none of the setup
    or post-processing around it."""
    import itertools

    import skfmm

    cycle = itertools.cycle([grid.march_input(goal)[2] for goal in goals])

    def run() -> None:
        skfmm.distance(next(cycle), dx=grid.cell, order=2)

    return run


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from himemvln.bench.output import print_json
    from himemvln.errors import ConfigError

    if args.repeats < 1:
        raise ConfigError("bench render: --repeats must be >= 1")
    if getattr(args, "env", "house") == "mesh":
        from himemvln.bench import render_mesh

        return render_mesh.run(args)
    with Console(stderr=True).status("timing the house world"):
        data = measure(args.repeats, args.seed, args.threads)
    if args.json:
        print_json({"bench": "render", **data})
        return 0
    h = data["house"]
    table = Table(
        title=f"house world: {h['house_id']} {h['size_m'][0]} x {h['size_m'][1]} m, "
        f"{h['rooms']} rooms, {h['objects']} objects, {h['faces']} faces, "
        f"{data['render_threads']} render threads, load average {data['load_average']}"
    )
    for col in ("figure", "median ms", "p90 ms", "cpu ms", "target ms", "ok"):
        table.add_column(col, justify="right")
    for r in data["results"]:
        ok = {None: "-", True: "yes", False: "NO"}[r["meets_target"]]
        target = "-" if r["target_ms"] is None else f"{r['target_ms']:.0f}"
        table.add_row(
            r["figure"],
            f"{r['median_ms']:.1f}",
            f"{r['p90_ms']:.1f}",
            f"{r['cpu_ms']:.1f}",
            target,
            ok,
        )
    Console().print(table)
    return 0
