"""``himemvln bench eval``: episodes per second of the runner with 1 and with W workers.

Target on the 2-core reference machine: W = 2 gives at least 1.6x the episodes per second of
W = 1. Each worker runs torch with one thread, so W processes use W cores.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

TARGET_SPEEDUP = 1.6


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "eval",
        help="runner throughput: episodes/s with 1 and W workers",
        description="Run the same episodes with --workers 1 and --workers W (fresh output "
        "folders, same configuration) and print episodes per second and the speedup. "
        f"Target: W=2 >= {TARGET_SPEEDUP}x W=1 on 2 cores.",
    )
    p.add_argument("--split", default="house-val")
    p.add_argument("--limit", type=int, default=6, help="episodes per measurement")
    p.add_argument("--workers", type=int, default=2, help="W to compare with 1")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def _measure(overrides: list[str], workers: int, out: Path) -> dict[str, float]:
    from himemvln.eval.config import load_config
    from himemvln.eval.pipeline import evaluate

    config = load_config(None, [*overrides, f"run.workers={workers}"])
    start = time.perf_counter()
    outcome = evaluate(config, out, plots=False)
    wall = time.perf_counter() - start
    steps = outcome.summary["llm"]["decision_steps"]
    return {
        "workers": workers,
        "episodes": outcome.summary["episodes"],
        "decision_steps": steps,
        "wall_s": wall,
        "episodes_per_s": outcome.summary["episodes"] / wall,
        "steps_per_s": steps / wall,
    }


def run(args: argparse.Namespace) -> int:
    from himemvln.eval.config import load_config
    from himemvln.eval.factory import resolve_dataset

    overrides = [f"run.split={args.split}", f"run.limit={args.limit}", *args.overrides]
    resolve_dataset(load_config(None, overrides).run)  # generate the split outside the timing
    with tempfile.TemporaryDirectory(prefix="himemvln-bench-eval-") as tmp:
        one = _measure(overrides, 1, Path(tmp) / "w1")
        many = _measure(overrides, args.workers, Path(tmp) / f"w{args.workers}")
    speedup = many["episodes_per_s"] / one["episodes_per_s"]
    result = {
        "split": args.split,
        "runs": [one, many],
        "speedup": speedup,
        "target_speedup": TARGET_SPEEDUP if args.workers == 2 else None,
        "meets_target": speedup >= TARGET_SPEEDUP if args.workers == 2 else None,
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"eval throughput on {args.split} ({args.limit} episodes)")
    for col in ("workers", "episodes", "steps", "wall (s)", "episodes/s", "steps/s"):
        table.add_column(col, justify="right")
    for r in (one, many):
        table.add_row(str(r["workers"]), str(r["episodes"]), f"{r['decision_steps']:.0f}",
                      f"{r['wall_s']:.1f}", f"{r['episodes_per_s']:.3f}", f"{r['steps_per_s']:.2f}")  # fmt: skip
    console = Console()
    console.print(table)
    verdict = ""
    if args.workers == 2:
        verdict = " (target >= 1.6x: " + ("met)" if speedup >= TARGET_SPEEDUP else "NOT met)")
    console.print(f"speedup W={args.workers} vs W=1: {speedup:.2f}x{verdict}")
    return 0
