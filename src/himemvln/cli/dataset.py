"""``himemvln dataset inspect PATH [--gt GT] [--json]``: what an R2R-CE episode file holds."""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "dataset",
        help="inspect R2R-CE episode files",
        description="Work with R2R-CE episode files ({split}.json.gz and {split}_gt.json.gz).",
    )
    sub = parser.add_subparsers(dest="dataset_command", metavar="SUBCOMMAND")
    inspect = sub.add_parser(
        "inspect",
        help="validate an episode file and print its figures",
        description="Validate an R2R-CE episode file (and its ground truth) and print episodes, "
        "scenes, trajectories, geodesic distance, instruction length and gt coverage.",
    )
    inspect.add_argument("path", metavar="PATH", help="episode file, {split}.json.gz or .json")
    inspect.add_argument("--gt", metavar="GT", help="ground-truth file {split}_gt.json.gz")
    inspect.add_argument("--json", action="store_true", help="print the figures as JSON")
    inspect.set_defaults(func=_inspect)
    parser.set_defaults(func=lambda args: _print_help(parser))


def _print_help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 0


def _range(s: Any, unit: str = "", digits: int = 2, whole: bool = False) -> str:
    """``mean 8.99 m (min 3.85, max 17.01)``; ``whole`` for counts (min and max are integers)."""
    if s is None:
        return "-"
    lo, hi = (
        (f"{s.min:.0f}", f"{s.max:.0f}")
        if whole
        else (f"{s.min:.{digits}f}", f"{s.max:.{digits}f}")
    )
    return f"mean {s.mean:.{digits}f}{unit} (min {lo}, max {hi})"


def _coverage(stats: Any) -> str:
    """'1838/1839 episodes (99.9%)': one decimal, so one missing episode of 1,839 shows."""
    coverage = 100 * (stats.gt_coverage or 0.0)
    if stats.gt_missing and coverage > 99.9:
        coverage = 99.9  # never rounds up to 100 % while an episode lacks its gt
    return f"{stats.gt_episodes}/{stats.episodes} episodes ({coverage:.1f}%)"


def _listed(ids: Any, limit: int = 20) -> str:
    shown = ", ".join(ids[:limit])
    return f"{len(ids)}: {shown}" + (f" ... (+{len(ids) - limit}; --json lists all)"
                                     if len(ids) > limit else "")  # fmt: skip


def _inspect(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from himemvln.cli.common import print_json
    from himemvln.datasets.r2r import dataset_statistics, load_episode_file, load_ground_truth

    episode_file = load_episode_file(args.path)
    gt = load_ground_truth(args.gt) if args.gt else None
    stats = dataset_statistics(episode_file.episodes, gt)
    if args.json:
        print_json({"path": str(args.path), "gt": args.gt, **stats.to_json()})
        return 0

    geo = stats.geodesic_distance
    headline = f"{args.path}: {stats.episodes} episodes in {stats.scenes} scenes"
    if geo is not None:
        headline += f", mean geodesic distance {geo.mean:.2f} m"
    table = Table(show_header=False)
    table.add_column("", style="bold")
    table.add_column("")
    table.add_row("episodes", str(stats.episodes))
    table.add_row("scenes", str(stats.scenes))
    table.add_row("trajectories", str(stats.trajectories))
    if not stats.scored:
        table.add_row("split", "unscored (no info, goals, reference_path: a leaderboard split)")
    table.add_row("geodesic distance", _range(geo, " m"))
    table.add_row("instruction length", _range(stats.instruction_words, " words", 1, whole=True))
    table.add_row("instruction tokens", stats.token_form())
    table.add_row("reference path nodes", _range(stats.reference_path_nodes, "", 1, whole=True))
    if stats.gt_episodes is not None:
        table.add_row("gt coverage", _coverage(stats))
        if stats.gt_missing:
            table.add_row("without gt", _listed(stats.gt_missing))
        table.add_row("gt locations", _range(stats.gt_locations, "", 1, whole=True))
    console = Console(highlight=False)
    console.print(headline, soft_wrap=True)
    console.print(table)
    return 0
