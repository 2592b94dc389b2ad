"""``himemvln episodes generate``: R2R-CE episodes in procedural houses.

Writes ``DIR/{name}.json.gz``, ``DIR/{name}_gt.json.gz`` and ``DIR/houses/<house_id>.json``
(readable by ``himemvln dataset inspect`` and ``score``), then prints a summary.
"""

from __future__ import annotations

import argparse
import logging
from typing import Any

from himemvln.cli.common import print_help

log = logging.getLogger(__name__)


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "episodes",
        help="generate R2R-CE episodes in procedural houses",
        description="Episodes in the embedded house world, in the R2R-CE file format.",
    )
    sub = parser.add_subparsers(dest="episodes_command", metavar="ACTION")
    gen = sub.add_parser(
        "generate",
        help="generate episodes, their ground truth and the house specs",
        description="Houses from seeds S, S+1, ... (a house that cannot give --per-house "
        "episodes is skipped); start and goal in different rooms, 5-20 m apart.",
    )
    gen.add_argument("--houses", type=int, required=True, metavar="N", help="number of houses")
    gen.add_argument(
        "--per-house", type=int, default=5, metavar="M", help="episodes per house (default 5)"
    )
    gen.add_argument("--seed", type=int, default=0, metavar="S", help="first house seed")
    gen.add_argument("--out", required=True, metavar="DIR", help="output folder")
    gen.add_argument(
        "--name",
        default="episodes",
        help="file name stem: NAME.json.gz, NAME_gt.json.gz (default episodes)",
    )
    gen.add_argument("--json", action="store_true", help="print the summary as JSON")
    gen.set_defaults(func=run_generate)
    parser.set_defaults(func=lambda args: print_help(parser))


def _summary(split: Any, paths: Any) -> dict[str, Any]:
    from himemvln.datasets.house_episodes import gt_length

    geo = [e.geodesic_distance for e in split.episodes]
    words = [len(e.instruction.text.split()) for e in split.episodes]
    gt = [gt_length(split.ground_truth[e.episode_id], e.goal_position) for e in split.episodes]

    def stats(values: list[float]) -> dict[str, float]:
        return {"mean": sum(values) / len(values), "min": min(values), "max": max(values)}

    return {
        "episodes": len(split.episodes),
        "houses": len(split.houses),
        "geodesic_distance_m": stats(geo),
        "gt_path_length_m": stats(gt),
        "instruction_words": stats([float(w) for w in words]),
        "distinct_instructions": len({e.instruction.text for e in split.episodes}),
        "episodes_path": str(paths.episodes_path),
        "gt_path": str(paths.gt_path),
        "houses_dir": str(paths.houses_dir),
    }


def _print_summary(summary: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="generated episodes", show_header=False)
    table.add_row("episodes", str(summary["episodes"]))
    table.add_row("houses", str(summary["houses"]))
    for key, label, unit in (
        ("geodesic_distance_m", "geodesic distance", " m"),
        ("gt_path_length_m", "gt path length", " m"),
        ("instruction_words", "instruction words", ""),
    ):
        s = summary[key]
        table.add_row(label, f"mean {s['mean']:.1f}{unit}, min {s['min']:.1f}, max {s['max']:.1f}")
    table.add_row("distinct instructions", str(summary["distinct_instructions"]))
    table.add_row("episodes file", summary["episodes_path"])
    table.add_row("gt file", summary["gt_path"])
    table.add_row("house specs", summary["houses_dir"])
    Console().print(table)


def run_generate(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from himemvln.cli.common import print_json
    from himemvln.datasets.house_episodes import generate_split, write_split
    from himemvln.errors import ConfigError

    if args.houses < 1:
        raise ConfigError(f"--houses must be at least 1, got {args.houses}")
    if args.per_house < 1:
        raise ConfigError(f"--per-house must be at least 1, got {args.per_house}")
    columns = (
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    seeds = range(args.seed, args.seed + max(10 * args.houses, args.houses + 100))
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("generating houses", total=args.houses)
        split = generate_split(
            seeds, args.houses, args.per_house, progress=lambda n: bar.update(task, completed=n)
        )
    paths = write_split(split, args.out, args.name)
    summary = _summary(split, paths)
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary)
    return 0
