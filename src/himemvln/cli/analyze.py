"""``himemvln analyze RUN_DIR``: why a run's episodes failed (a failure class per episode)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "analyze",
        help="failure taxonomy of an eval run (why episodes fail)",
        description="Put every episode of an eval run folder in one failure class (success; "
        "passed within 3 m but did not stop; stopped in the goal's room at the wrong place; "
        "stopped early, before the goal's room; looped; never reached the goal's room; step "
        "limit; error), print the shares with example episode ids, and write analysis.md and "
        "analysis.json (totals and per episode). The goal's room comes from the house rooms "
        "for the house env, from distances elsewhere.",
    )
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="an eval --out folder")
    p.add_argument(
        "--protocol", choices=("vlnce", "opennav"), help="success protocol (default: the run's)"
    )
    p.add_argument(
        "--out", type=Path, help="folder for analysis.md and analysis.json (default: RUN_DIR)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from himemvln.eval.analysis import CLASS_LABELS, FAILURE_CLASSES, analyse_run_dir, analysis_md

    analysis = analyse_run_dir(args.run_dir, args.protocol)
    out = args.out or args.run_dir
    out.mkdir(parents=True, exist_ok=True)
    (out / "analysis.json").write_text(json.dumps(analysis.to_json(), indent=2), encoding="utf-8")
    (out / "analysis.md").write_text(
        analysis_md(analysis, f"Failure analysis of {args.run_dir.name}"), encoding="utf-8"
    )
    counts, shares = analysis.counts(), analysis.shares()
    table = Table(title=f"{args.run_dir.name}: {len(analysis.episodes)} episodes")
    for col in ("class", "episodes", "share (%)", "examples"):
        table.add_column(col, justify="right" if col in ("episodes", "share (%)") else "left")
    for k in FAILURE_CLASSES:
        table.add_row(
            CLASS_LABELS[k],
            str(counts[k]),
            f"{100 * shares[k]:.1f}",
            ", ".join(analysis.examples(k)),
        )
    Console().print(table)
    Console().print(f"wrote {out / 'analysis.md'} and {out / 'analysis.json'}")
    return 0
