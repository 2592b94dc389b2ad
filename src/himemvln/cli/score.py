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
        "navigation-amnesia metrics (revisit rate, loop count, reversal rate). NE, SR and SPL "
        "come from the geodesic distances stored in each record (measured by the simulator "
        "that ran it), nDTW from the gt file; so every record is checked first: its episode "
        "must exist, it must start at the episode's start_position (within 0.05 m), and its "
        "first geodesic distance must match info.geodesic_distance (within 5 %). The "
        "runner's error lines (episodes ended by an exception) are skipped and counted.",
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
    from himemvln.datasets.r2r import is_scored, load_episodes, load_ground_truth
    from himemvln.errors import DatasetError
    from himemvln.eval.trajectories import (
        check_records,
        read_trajectories,
        score_run,
        score_tables,
    )

    episodes = load_episodes(args.episodes)
    if episodes and not is_scored(episodes[0]):
        raise DatasetError(
            f"{args.episodes}: an unscored split (no info, goals, reference_path: a leaderboard "
            "split); nothing here can score it. Write its predictions with 'himemvln "
            "predictions RUN_DIR --out FILE' and submit them to the leaderboard"
        )
    by_id = {e.episode_id: e for e in episodes}
    errored: list[str] = []
    records = read_trajectories(args.trajectories, by_id, errored=errored)
    check_records(records, by_id, args.trajectories)
    scored = {r.episode_id for r in records}
    gt = load_ground_truth(args.gt, episodes=[e for e in episodes if e.episode_id in scored])
    report = score_run(records, episodes, gt, args.protocol)

    notes = []
    if report.unscored:
        notes.append(
            f"note: {len(report.unscored)} of the {len(episodes)} episodes have no record "
            "and are not counted"
        )
    still_errored = sorted(set(errored) - scored)
    if still_errored:
        notes.append(
            f"note: {len(still_errored)} errored episode(s) skipped (not results): "
            + ", ".join(still_errored[:10])
        )
    note = "\n".join(notes)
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
