"""``himemvln bench executor``: what the executor itself costs per episode, with episodes
that cost nothing.

A benchmark double, not a product path: a stand-in worker replaces the environment and the
navigator (no simulator, no model: an episode is a line of ``--line-kb`` kilobytes, the size
of a real house episode's line with its step log, ~60 KB at 15 decision steps). The driver
writes every line to episodes.jsonl as a run does. What is left is the scheduler: the driver
hands out N episodes to W workers and collects their lines, so the time per episode after the
first line is its overhead (the driver is one process; W workers with zero-cost episodes wait
on it). Start-up (Ray's start, the workers' start) is reported apart.

Target: <= 20 ms per episode at N = 2,000 on the 2-core reference machine.
"""

from __future__ import annotations

import argparse
import contextlib
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

from himemvln.bench.output import print_json

TARGET_MS = 20.0
_PAYLOAD: dict[str, Any] = {}


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "executor",
        help="scheduler overhead per episode of the local and Ray executors (zero-cost episodes)",
        description="Run N zero-cost stand-in episodes (no simulator, no model: a line of "
        "--line-kb KB each) through the local and/or the Ray executor with W workers, the "
        "driver writing episodes.jsonl, and print the overhead per episode and the "
        f"throughput. Target: <= {TARGET_MS:.0f} ms per episode at N = 2,000.",
    )
    p.add_argument("--episodes", type=int, default=2000, help="N stand-in episodes")
    p.add_argument("--executor", choices=("local", "ray", "both"), default="both")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--line-kb",
        type=float,
        default=60.0,
        help="size of a stand-in line (a house line with 15 steps: ~60)",
    )
    p.add_argument("--ray-address", default=None, help="join this Ray cluster ('auto')")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def stand_in_line(episode_id: str, line_kb: float) -> dict[str, Any]:
    """A finished line's shape with a step log of ``line_kb`` kilobytes."""
    if _PAYLOAD.get("kb") != line_kb:
        _PAYLOAD.update(kb=line_kb, log={"steps": ["x" * 1000] * max(0, int(line_kb))})
    return {
        "episode_id": episode_id,
        "status": "finished",
        "error": None,
        "seed": 0,
        "wall_s": 0.0,
        "log": _PAYLOAD["log"],
    }


class StandInWorker:
    """The Ray actor body of the benchmark: no environment, no agent."""

    def __init__(
        self, config_data: dict[str, Any], dataset: Any, required: list[str], threads: int
    ) -> None:
        self.node = socket.gethostname()
        self.line_kb = _line_kb(dataset)

    def run(self, episode_id: str) -> tuple[str, dict[str, Any]]:
        return self.node, stand_in_line(episode_id, self.line_kb)


# the local executor's stand-in worker functions (module-level: spawned processes import them)
def _stand_in_init(config_data: dict[str, Any], dataset: Any, *args: Any) -> None:
    _PAYLOAD["line_kb"] = _line_kb(dataset)


def _line_kb(dataset: Any) -> float:
    return float(dataset.name.split(":", 1)[1])  # the stand-in dataset's name carries it


def _stand_in_run(episode_id: str) -> dict[str, Any]:
    return stand_in_line(episode_id, _PAYLOAD["line_kb"])


def _dataset(n: int, line_kb: float) -> Any:
    from himemvln.core import Episode, Instruction
    from himemvln.eval.dataset import EvalDataset

    episodes = tuple(
        Episode(
            str(i),
            i,
            "stand-in",
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0, 1.0),
            (),
            Instruction("stand in"),
            0.0,
        )
        for i in range(n)
    )
    return EvalDataset(
        f"stand-in:{line_kb}", episodes, {}, Path("stand-in"), Path("stand-in"), None
    )


def measure(
    kind: str, n: int, workers: int, line_kb: float, address: str | None, out: Path
) -> dict[str, Any]:
    from himemvln.eval.config import load_config
    from himemvln.eval.results import ResultWriter

    overrides = [f"run.workers={workers}", f"executor.kind={kind}", f"executor.workers={workers}"]
    if address:
        overrides.append(f"executor.ray_address={address}")
    config = load_config(None, overrides)
    dataset = _dataset(n, line_kb)
    todo = list(dataset.episodes)
    start = time.perf_counter()
    arrivals: list[float] = []
    with contextlib.ExitStack() as stack:
        if kind == "ray":
            from himemvln.eval.executors.ray_actors import RayExecutor

            stream = RayExecutor(config, dataset, worker_body=StandInWorker).run(todo)
        else:
            from himemvln.eval.executors.local import LocalExecutor

            local = LocalExecutor(config, dataset, out, workers, _stand_in_init, _stand_in_run)
            stream = local.run(todo)
        stack.callback(stream.close)
        writer = stack.enter_context(ResultWriter(out / "episodes.jsonl"))
        for line in stream:
            writer.write(line)
            arrivals.append(time.perf_counter())
    total = time.perf_counter() - start
    steady = arrivals[-1] - arrivals[0]
    per_episode_ms = 1000.0 * steady / max(1, len(arrivals) - 1)
    return {
        "executor": kind,
        "episodes": len(arrivals),
        "workers": workers,
        "line_kb": line_kb,
        "startup_s": arrivals[0] - start,
        "wall_s": total,
        "overhead_ms_per_episode": per_episode_ms,
        "episodes_per_s": (len(arrivals) - 1) / steady if steady > 0 else float("inf"),
        "target_ms": TARGET_MS,
        "meets_target": per_episode_ms <= TARGET_MS,
    }


def run(args: argparse.Namespace) -> int:
    kinds = ("local", "ray") if args.executor == "both" else (args.executor,)
    rows = []
    with tempfile.TemporaryDirectory(prefix="himemvln-bench-executor-") as tmp:
        for kind in kinds:
            out = Path(tmp) / kind
            out.mkdir()
            rows.append(
                measure(kind, args.episodes, args.workers, args.line_kb, args.ray_address, out)
            )
    if args.json:
        print_json({"runs": rows})
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"executor overhead: {args.episodes} zero-cost episodes, "
        f"{args.workers} workers, {args.line_kb:.0f} KB lines"
    )
    for col in ("executor", "start-up (s)", "ms / episode", "episodes/s", "target"):
        table.add_column(col, justify="right")
    for r in rows:
        verdict = "met" if r["meets_target"] else "NOT met"
        table.add_row(
            r["executor"],
            f"{r['startup_s']:.1f}",
            f"{r['overhead_ms_per_episode']:.2f}",
            f"{r['episodes_per_s']:.0f}",
            f"<= {TARGET_MS:.0f} ms: {verdict}",
        )
    Console().print(table)
    return 0
