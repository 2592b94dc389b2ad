"""``himemvln compare DIR1 DIR2 ...``: several runs side by side (ablations, models)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "compare",
        help="compare eval runs side by side (table and chart)",
        description="Read the summary.json of each eval run folder and print the paper's "
        "table with one row per run (e.g. full / no Localer / no Globaler / no memory, or "
        "several navigator models), plus the navigation-amnesia table. With --out, also "
        "write a Markdown report and a bar chart next to it.",
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="DIR", help="eval output folders")
    p.add_argument("--protocol", choices=("vlnce", "opennav"),
                   help="protocol of the table (default: each run's own)")  # fmt: skip
    p.add_argument("--out", type=Path, help="write a Markdown report here (chart beside it)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from himemvln.eval.compare import compare_runs, load_run

    runs = [load_run(d) for d in args.runs]
    comparison = compare_runs(runs, protocol=args.protocol)
    table = Table(title=f"{len(runs)} runs")
    for col in ("run", "episodes", "protocol", "TL (m)", "NE (m)", "nDTW (%)", "OSR (%)",
                "SR (%)", "SPL (%)", "revisit (%)", "loops", "reversal (%)"):  # fmt: skip
        table.add_column(col, justify="left" if col == "run" else "right")
    for row in comparison.rows:
        table.add_row(*row)
    Console().print(table)
    if args.out is not None:
        chart = comparison.write(args.out)
        Console().print(f"wrote {args.out} and {chart}")
    return 0
