"""``himemvln bench eval``: episodes per minute of the runner, with 1 and with W workers, or
with W workers on each encoder backend.

Workers: the same episodes run with ``--workers 1`` and ``--workers W``. Target on the 2-core
reference machine: W = 2 gives at least 1.6x the episodes per second of W = 1 (each worker
runs its encoder with one intra-op thread, so W processes use W cores).

Backends (``--backends torch,onnxruntime``): the same episodes with W workers once per
encoder backend, one after the other in one command, with the speedup over the first and
every per-episode metric that differs between the runs (a compiled runtime agrees with torch
to float tolerance, which can still flip a Localer decision near a threshold).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

TARGET_SPEEDUP = 1.6
TARGET_RAY_SLOWDOWN = 0.10  # --executor ray: within 10 % of the local executor's wall time


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "eval",
        help="runner throughput: episodes/min with 1 and W workers, or per encoder backend",
        description="Run the same episodes with --workers 1 and --workers W (fresh output "
        "folders, same configuration) and print episodes per minute and the speedup. "
        f"Target: W=2 >= {TARGET_SPEEDUP}x W=1 on 2 cores. With --backends, run them with "
        "W workers on each encoder backend instead and list the metric differences.",
    )
    p.add_argument("--split", default="house-val")
    p.add_argument("--limit", type=int, default=6, help="episodes per measurement")
    p.add_argument("--workers", type=int, default=2, help="W to compare with 1")
    p.add_argument(
        "--backends",
        default=None,
        metavar="A,B",
        help="encoder backends to compare at W workers, e.g. torch,onnxruntime",
    )
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="ray: the same episodes at W workers on the local executor, then on Ray "
        "actors (a local Ray instance); target: Ray within 10 %% of local",
    )
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def _compare_executors(args: argparse.Namespace, overrides: list[str], tmp: Path) -> dict:
    local, scores_local = _measure(overrides, args.workers, tmp / "local")
    ray_overrides = [*overrides, "executor.kind=ray", f"executor.workers={args.workers}"]
    ray, scores_ray = _measure(ray_overrides, args.workers, tmp / "ray")
    slowdown = ray["wall_s"] / local["wall_s"] - 1.0
    return {
        "split": args.split,
        "mode": "executors",
        "workers": args.workers,
        "runs": [{"executor": "local", **local}, {"executor": "ray", **ray}],
        "ray_slowdown": slowdown,  # Ray's start (several seconds) included
        "target_slowdown": TARGET_RAY_SLOWDOWN,
        "meets_target": slowdown <= TARGET_RAY_SLOWDOWN,
        "metric_differences": metric_differences(scores_local, scores_ray),
    }


def _measure(overrides: list[str], workers: int, out: Path) -> tuple[dict[str, Any], dict]:
    from himemvln.eval.config import load_config
    from himemvln.eval.pipeline import evaluate

    config = load_config(None, [*overrides, f"run.workers={workers}"])
    start = time.perf_counter()
    outcome = evaluate(config, out, plots=False)
    wall = time.perf_counter() - start
    steps = outcome.summary["llm"]["decision_steps"]
    episodes = outcome.summary["episodes"]
    per_episode = outcome.report.to_json()["per_episode"] if outcome.report else {}
    return {
        "workers": workers,
        "episodes": episodes,
        "decision_steps": steps,
        "wall_s": wall,
        "episodes_per_s": episodes / wall,
        "episodes_per_min": 60.0 * episodes / wall,
        "steps_per_s": steps / wall,
    }, per_episode


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def metric_differences(base: dict[str, dict], other: dict[str, dict]) -> list[dict[str, Any]]:
    """Every (episode, metric) whose value differs between two runs' per-episode metrics,
    and every episode only one of them scored."""
    diffs: list[dict[str, Any]] = []
    for eid in sorted(set(base) | set(other)):
        if eid not in base or eid not in other:
            diffs.append({"episode": eid, "metric": "scored", "a": eid in base, "b": eid in other})
            continue
        for key in sorted(set(base[eid]) | set(other[eid])):
            a, b = base[eid].get(key), other[eid].get(key)
            if not _same(a, b):
                diffs.append({"episode": eid, "metric": key, "a": a, "b": b})
    return diffs


def _compare_backends(args: argparse.Namespace, overrides: list[str], tmp: Path) -> dict:
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    runs, scores = [], []
    for backend in backends:
        row, per_episode = _measure(
            [*overrides, f"encoder.backend={backend}"], args.workers, tmp / backend
        )
        runs.append({"backend": backend, **row})
        scores.append(per_episode)
    base = runs[0]["episodes_per_s"]
    return {
        "split": args.split,
        "mode": "backends",
        "workers": args.workers,
        "runs": runs,
        "speedups": {r["backend"]: r["episodes_per_s"] / base for r in runs},
        "metric_differences": {
            f"{backends[0]} vs {r['backend']}": metric_differences(scores[0], s)
            for r, s in zip(runs[1:], scores[1:], strict=True)
        },
    }


def _print_backends(result: dict[str, Any], limit: int) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"eval throughput on {result['split']} ({limit} episodes, "
        f"{result['workers']} workers) per encoder backend"
    )
    for col in ("backend", "episodes", "steps", "wall (s)", "episodes/min", "speedup"):
        table.add_column(col, justify="right")
    for r in result["runs"]:
        table.add_row(
            r["backend"],
            str(r["episodes"]),
            f"{r['decision_steps']:.0f}",
            f"{r['wall_s']:.1f}",
            f"{r['episodes_per_min']:.2f}",
            f"{result['speedups'][r['backend']]:.2f}x",
        )
    console = Console()
    console.print(table)
    for pair, diffs in result["metric_differences"].items():
        if not diffs:
            console.print(f"{pair}: every per-episode metric identical")
            continue
        episodes = sorted({d["episode"] for d in diffs})
        console.print(f"{pair}: {len(diffs)} metric values differ in {len(episodes)} episodes")
        for d in diffs:
            console.print(f"  episode {d['episode']} {d['metric']}: {d['a']} vs {d['b']}")


def run(args: argparse.Namespace) -> int:
    from himemvln.eval.config import load_config
    from himemvln.eval.factory import resolve_dataset

    overrides = [f"run.split={args.split}", f"run.limit={args.limit}", *args.overrides]
    backends = [b.strip() for b in (args.backends or "").split(",") if b.strip()]
    if backends:
        from himemvln.errors import ConfigError
        from himemvln.perception.encoders.efficientnet import EfficientNetLiteEncoder
        from himemvln.perception.encoders.runtime import check_backend

        if len(backends) < 2 or len(set(backends)) < len(backends):
            raise ConfigError(
                "bench eval: --backends needs two or more different ones, e.g. torch,onnxruntime"
            )
        for backend in backends:
            check_backend(backend)
        for backend in backends:  # export outside the timing
            if backend != "torch":
                EfficientNetLiteEncoder(backend=backend, threads=1)
    resolve_dataset(load_config(None, overrides).run)  # generate the split outside the timing
    if args.executor == "ray":
        with tempfile.TemporaryDirectory(prefix="himemvln-bench-eval-") as tmp:
            result = _compare_executors(args, overrides, Path(tmp))
        if args.json:
            print(json.dumps(result, indent=2))
            return 0
        for r in result["runs"]:
            print(
                f"{r['executor']:>5}: {r['episodes']} episodes, {args.workers} workers, "
                f"{r['wall_s']:.1f} s, {r['episodes_per_min']:.2f} episodes/min"
            )
        verdict = "met" if result["meets_target"] else "NOT met"
        print(
            f"ray vs local: {100 * result['ray_slowdown']:+.1f} % wall (Ray's start included; "
            f"target <= +{100 * TARGET_RAY_SLOWDOWN:.0f} %: {verdict}); "
            f"{len(result['metric_differences'])} per-episode metric differences"
        )
        return 0
    if backends:
        with tempfile.TemporaryDirectory(prefix="himemvln-bench-eval-") as tmp:
            result = _compare_backends(args, overrides, Path(tmp))
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            _print_backends(result, args.limit)
        return 0
    with tempfile.TemporaryDirectory(prefix="himemvln-bench-eval-") as tmp:
        one, _ = _measure(overrides, 1, Path(tmp) / "w1")
        many, _ = _measure(overrides, args.workers, Path(tmp) / f"w{args.workers}")
    speedup = many["episodes_per_s"] / one["episodes_per_s"]
    result = {
        "split": args.split,
        "mode": "workers",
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
    for col in ("workers", "episodes", "steps", "wall (s)", "episodes/min", "steps/s"):
        table.add_column(col, justify="right")
    for r in (one, many):
        table.add_row(
            str(r["workers"]),
            str(r["episodes"]),
            f"{r['decision_steps']:.0f}",
            f"{r['wall_s']:.1f}",
            f"{r['episodes_per_min']:.2f}",
            f"{r['steps_per_s']:.2f}",
        )
    console = Console()
    console.print(table)
    verdict = ""
    if args.workers == 2:
        verdict = " (target >= 1.6x: " + ("met)" if speedup >= TARGET_SPEEDUP else "NOT met)")
    console.print(f"speedup W={args.workers} vs W=1: {speedup:.2f}x{verdict}")
    return 0
