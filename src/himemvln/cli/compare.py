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
        "several navigator models), plus the navigation-amnesia table, and each run's paired "
        "differences against the first (SR, SPL, nDTW, OSR, NE over the same episodes, with "
        "95 % bootstrap intervals; runs over different episodes are refused unless "
        "--unpaired). With --out, also write a Markdown report and a bar chart next to it.",
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="DIR", help="eval output folders")
    p.add_argument(
        "--protocol",
        choices=("vlnce", "opennav"),
        help="protocol of the table (default: each run's own)",
    )
    p.add_argument("--out", type=Path, help="write a Markdown report here (chart beside it)")
    p.add_argument(
        "--unpaired",
        action="store_true",
        help="side by side only: no paired differences against the first run "
        "(needed for runs over different episodes)",
    )
    p.set_defaults(func=run)


def _paired_table(comparison: Any) -> Any:
    from rich import box
    from rich.table import Table

    from himemvln.eval.paired import PAIRED_HEADERS, paired_cells

    table = Table(
        title=f"paired differences against {comparison.paired[0].base} "
        "(95 % bootstrap interval; * excludes 0)",
        box=box.SIMPLE_HEAD,
    )
    for col in PAIRED_HEADERS:  # at 80 columns the cells wrap; nothing is cut to '…'
        table.add_column(col, justify="left" if col == "run" else "right", overflow="fold")
    for row in comparison.paired:
        table.add_row(*paired_cells(row))
    return table


# Columns of Comparison.rows, split into three narrow tables keyed by run number so that
# the figures fit an 80-column terminal (one table of 12 columns needed ~130).
RUN_COLUMNS = ("run", "episodes", "protocol")
METRIC_COLUMNS = ("TL (m)", "NE (m)", "nDTW %", "OSR %", "SR %", "SPL %")
AMNESIA_COLUMNS = ("revisit %", "loops", "reversal %")


def _run_tables(rows: list[tuple[str, ...]]) -> list[Any]:
    from rich import box
    from rich.table import Table

    def table(title: str, columns: tuple[str, ...]) -> Any:
        t = Table(title=title, box=box.SIMPLE_HEAD, title_justify="left")
        t.add_column("#", justify="right")
        for col in columns:
            t.add_column(
                col,
                justify="left" if col == "run" else "right",
                overflow="fold" if col == "run" else "ellipsis",
            )
        return t

    runs = table(f"{len(rows)} runs", RUN_COLUMNS)
    metrics = table("metrics", METRIC_COLUMNS)
    amnesia = table("navigation amnesia", AMNESIA_COLUMNS)
    for i, row in enumerate(rows, start=1):
        runs.add_row(str(i), *row[:3])
        metrics.add_row(str(i), *row[3:9])
        amnesia.add_row(str(i), *row[9:12])
    return [runs, metrics, amnesia]


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from himemvln.eval.compare import compare_runs, load_run

    runs = [load_run(d) for d in args.runs]
    comparison = compare_runs(runs, protocol=args.protocol, paired=not args.unpaired)
    for table in _run_tables(comparison.rows):
        Console().print(table)
    if comparison.paired:
        Console().print(_paired_table(comparison))
    if args.out is not None:
        chart = comparison.write(args.out)
        Console().print(f"wrote {args.out} and {chart}")
    return 0
