"""``himemvln score``: re-score a saved run (JSON lines of trajectory records)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

PROTOCOL_HELP = (
    "vlnce: success needs STOP and NE < 3 m (VLN-CE); opennav: NE <= 3 m, STOP not needed "
    "(the zero-shot papers' evaluation). Default: %(default)s"
)


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "score",
        help="score a saved run against R2R-CE episodes",
        description="Score trajectory records (one JSON object per line, as the runner writes "
        "them) with the VLN-CE metrics (TL, NE, nDTW, OSR, SR, SPL, SDTW) and the "
        "navigation-amnesia metrics (revisit rate, loop count, reversal rate).",
    )
    parser.add_argument(
        "--episodes", required=True, metavar="EPISODES", help="episode file, {split}.json.gz"
    )
    parser.add_argument(
        "--gt", required=True, metavar="GT", help="ground-truth file, {split}_gt.json.gz"
    )
    parser.add_argument(
        "--trajectories",
        required=True,
        metavar="RUN.jsonl",
        help="run file: one trajectory record per line",
    )
    parser.add_argument(
        "--protocol", choices=("vlnce", "opennav"), default="vlnce", help=PROTOCOL_HELP
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print the scores as JSON (rates as fractions in [0, 1])",
    )
    parser.set_defaults(func=_score)


def _score(args: argparse.Namespace) -> int:
    from rich.console import Console

    from himemvln.cli.common import print_json
    from himemvln.datasets.r2r import load_episodes, load_ground_truth
    from himemvln.eval.trajectories import read_trajectories, score_run, score_tables

    episodes = load_episodes(args.episodes)
    by_id = {e.episode_id: e for e in episodes}
    records = read_trajectories(args.trajectories, by_id)
    scored = {r.episode_id for r in records}
    gt = load_ground_truth(args.gt, episodes=[e for e in episodes if e.episode_id in scored])
    report = score_run(records, episodes, gt, args.protocol)

    note = ""
    if report.unscored:
        note = (
            f"note: {len(report.unscored)} of the {len(episodes)} episodes have no record "
            "and are not counted"
        )
    if args.json:
        print_json(report.to_json())
        if note:
            print(note, file=sys.stderr)
        return 0
    console = Console(highlight=False)
    for table in score_tables(
        report, title=f"{args.trajectories}: {report.episodes} episodes, protocol {report.protocol}"
    ):
        console.print(table)
    if note:
        console.print(note)
    return 0
