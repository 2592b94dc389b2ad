"""``himemvln dataset inspect PATH [--gt GT] [--json]``: what an R2R-CE episode file holds."""

from __future__ import annotations

import argparse
from typing import Any

from himemvln.cli.common import print_help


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
    parse = sub.add_parser(
        "parse",
        help="read every instruction as the agent does and print the parse",
        description="Parse each episode's instruction with himemvln.language: FinalTarget (head "
        "noun and phrase), PrimaryDir, NavPattern, sub-instructions and the heuristic "
        "navigator's stop target; totals (empty targets, 'not specified' share, landmarks "
        "that are verbs/distances/turns, parse time) and, with --labels, the scores on them.",
    )
    parse.add_argument("path", metavar="EPISODES", help="episode file, {split}.json.gz or .json")
    parse.add_argument(
        "--labels",
        metavar="LABELS",
        action="append",
        default=[],
        help="hand labels {episode_id: {target, accept, dir}} (repeatable)",
    )
    parse.add_argument("--limit", type=int, metavar="N", help="print only the first N rows")
    parse.add_argument(
        "--json", action="store_true", help="one JSON line per episode, then the totals"
    )
    parse.set_defaults(func=_parse)
    parser.set_defaults(func=lambda args: print_help(parser))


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
    return f"{len(ids)}: {shown}" + (
        f" ... (+{len(ids) - limit}; --json lists all)" if len(ids) > limit else ""
    )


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


def _parse(args: argparse.Namespace) -> int:
    import json

    from rich.console import Console
    from rich.table import Table

    from himemvln.datasets.instruction_report import load_labels, parse_episodes
    from himemvln.datasets.r2r import load_episode_file
    from himemvln.navigator.heuristic import stop_targets

    episodes = load_episode_file(args.path).episodes
    labels = {eid: lab for path in args.labels for eid, lab in load_labels(path).items()}
    report = parse_episodes(episodes, stop_targets, labels if args.labels else None)
    rows = report.rows[: args.limit] if args.limit is not None else report.rows
    if args.json:
        for row in rows:
            print(json.dumps(row.to_json(), ensure_ascii=False))
        print(json.dumps(report.to_json(), ensure_ascii=False))  # the last line: totals
        return 0
    table = Table()
    for name in ("episode", "final target (head)", "stop target", "primary dir", "subs"):
        table.add_column(name)
    for row in rows:
        p = row.parsed
        head = p.target.head if p.target else "-"
        table.add_row(
            row.episode_id,
            f"{p.final_target} ({head})",
            ", ".join(row.stop_target),
            p.primary_dir,
            str(len(p.subs)),
        )
    console = Console(highlight=False)
    console.print(table)
    totals = report.totals()
    n = max(report.episodes, 1)
    lines = [
        f"{report.episodes} episodes; empty FinalTarget {totals['empty_final_target']} "
        f"({100 * totals['empty_final_target'] / n:.1f}%), empty stop target "
        f"{totals['empty_stop_target']}; PrimaryDir 'not specified' "
        f"{100 * totals['primary_dir_not_specified']:.1f}%; mean sub-instructions "
        f"{totals['mean_sub_instructions']:.2f}",
        "landmarks that are a verb / distance / turn: "
        + " / ".join(str(v) for v in totals["landmark_problems"].values())
        + " (target 0)",
        f"parse time {totals['parse_s']:.2f} s wall, {totals['parse_cpu_s']:.2f} s CPU for "
        f"{report.episodes} instructions ({totals['parse_ms_per_instruction']:.2f} ms each; "
        "target <= 10 s for R2R-CE train's 10,819; wall time grows with the machine's load)",
    ]
    score = report.labels
    if score is not None:
        s = score.to_json()
        lines.append(
            f"labels: {score.labelled}; FinalTarget head noun {100 * s['final_target_head_noun']:.1f}% "
            f"(target >= 97%), stop target {100 * s['stop_target_head_noun']:.1f}% (target >= "
            f"97%), stop target = FinalTarget {100 * s['stop_target_is_final_target']:.1f}%; "
            f"first PrimaryDir word {100 * s['first_direction']:.1f}% of "
            f"{score.direction_labelled}, 'not specified' where a direction is named: "
            f"{score.false_not_specified}"
        )
        lines += [f"  wrong {w}" for w in score.wrong]
    for line in lines:
        console.print(line, soft_wrap=True)
    return 0
