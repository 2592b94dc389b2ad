"""``himemvln bench memory``: the Localer's cost per decision step, encoding excluded.

One step = localize (cosine against every node, revisit-or-new, momentum update, edge) plus
novelty and priority of 5 candidates, from the 12 views of the default encoder
(EfficientNet-Lite0: 1280-d) through its shipped feature space (centred, 256 directions:
what the agent stores). The memory is filled with random panoramas stored directly, not through
``localize`` (``Localer.remember``), so building 10,000 nodes takes seconds rather than the
O(n^2) of a real episode.

BLAS runs on one thread (through threadpoolctl when it is installed): a [n, 256] x [256, 6]
product is too small to gain from more, and on a busy machine waking a second BLAS thread
costs milliseconds of scheduler latency, which is what the agent would see between the encoder
and the navigator.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np

DEFAULT_SIZES = (100, 1_000, 10_000)
TARGETS_MS = {1_000: 2.0, 10_000: 10.0}
CANDIDATE_VIEWS = (0, 2, 5, 8, 10)


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "memory",
        help="Localer update + novelty of 5 candidates at 100 / 1,000 / 10,000 nodes",
        description="Median milliseconds of one Localer step (localize + score 5 candidates) "
        "on a memory of N random nodes; targets <= 2 ms at 1,000 and <= 10 ms at 10,000.",
    )
    parser.add_argument(
        "--sizes", type=int, nargs="+", default=list(DEFAULT_SIZES), help="node counts"
    )
    parser.add_argument("--dim", type=int, default=1280, help="embedding width (default 1280)")
    parser.add_argument("--repeats", type=int, default=200, help="timed steps per size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


def _unit(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    x = rng.standard_normal(shape).astype(np.float32)
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _panorama(rng: np.random.Generator, dim: int, space: Any) -> np.ndarray:
    """12 random views of one new place. In the feature space: the encoder's mean plus a random
    mix of its principal directions, so places differ there as real ones do (plain random
    vectors all share the mean's residue and would all look alike)."""
    if space is None or space.basis is None:
        return rng.standard_normal((12, dim)).astype(np.float32)
    z = rng.standard_normal((12, space.dim)).astype(np.float32)
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    return (space.scale * space.mean + z @ space.basis).astype(np.float32)


def measure_localer(
    num_nodes: int, dim: int = 1280, repeats: int = 200, seed: int = 0
) -> dict[str, Any]:
    """Time ``Localer.step`` on a memory of ``num_nodes`` nodes; milliseconds per step.

    The Localer works in the default encoder's shipped feature space when ``dim`` is that
    encoder's width (the step then includes centring and projecting the 12 views), and on the
    raw ``dim``-wide views otherwise.
    """
    from himemvln.memory import Localer, LocalerConfig
    from himemvln.memory.feature_space import shipped_feature_space

    rng = np.random.default_rng(seed)
    space = shipped_feature_space("efficientnet-lite0")
    if space is not None and space.input_dim != dim:
        space = None
    localer = Localer(LocalerConfig(feature_space=space))
    stored_dim = space.dim if space is not None else dim
    # Places the timed steps come back to: their location embeddings are stored first.
    places = [_panorama(rng, dim, space) for _ in range(min(20, num_nodes))]
    for i, views in enumerate(places):
        localer.remember(i, views)
    for i in range(len(places), num_nodes):
        localer.remember(i, _panorama(rng, dim, space))
    # Half the steps revisit a stored place (momentum update), half see a new one (new node).
    panoramas = []
    for k in range(repeats):
        if k % 2 == 0:
            base = places[int(rng.integers(len(places)))]
            views = base + 0.01 * rng.standard_normal((12, dim)).astype(np.float32)
        else:
            views = _panorama(rng, dim, space)
        panoramas.append(views)
    step = num_nodes
    for views in panoramas[:5]:  # warm-up: BLAS threads, caches
        localer.step(step, views, CANDIDATE_VIEWS)
        step += 1
    times = []
    for views in panoramas:
        t0 = time.perf_counter()
        localer.step(step, views, CANDIDATE_VIEWS)
        times.append((time.perf_counter() - t0) * 1000.0)
        step += 1
    times.sort()
    return {
        "nodes": num_nodes,
        "dim": dim,
        "stored_dim": stored_dim,
        "feature_space": space.describe() if space is not None else "raw",
        "repeats": repeats,
        "median_ms": statistics.median(times),
        "p90_ms": times[int(0.9 * (len(times) - 1))],
        "target_ms": TARGETS_MS.get(num_nodes),
        "revisits": localer.revisit_count,
    }


def run(args: argparse.Namespace) -> int:
    import contextlib

    from rich.console import Console
    from rich.table import Table

    from himemvln.bench.output import print_json
    from himemvln.errors import ConfigError

    if args.repeats < 1 or args.dim < 1 or any(n < 1 for n in args.sizes):
        raise ConfigError("bench memory: --sizes, --dim and --repeats must be >= 1")
    console = Console(stderr=True)
    rows = []
    limit: contextlib.AbstractContextManager[Any] = contextlib.nullcontext()
    blas_threads = "default"
    try:
        from threadpoolctl import threadpool_limits

        limit, blas_threads = threadpool_limits(limits=1, user_api="blas"), "1"
    except ImportError:
        pass
    with limit:
        for n in args.sizes:
            with console.status(f"Localer step at {n:,} nodes"):
                rows.append(measure_localer(n, args.dim, args.repeats, args.seed))
    for r in rows:
        r["meets_target"] = None if r["target_ms"] is None else r["median_ms"] <= r["target_ms"]
    if args.json:
        print_json({"bench": "memory", "blas_threads": blas_threads, "results": rows})
        return 0
    table = Table(
        title=f"Localer step (localize + 5 candidates), views {args.dim}-d, stored "
        f"{rows[0]['stored_dim'] if rows else '?'}-d, BLAS threads {blas_threads}"
    )
    for col in ("nodes", "median ms", "p90 ms", "target ms", "ok"):
        table.add_column(col, justify="right")
    for r in rows:
        ok = {None: "-", True: "yes", False: "NO"}[r["meets_target"]]
        target = "-" if r["target_ms"] is None else f"{r['target_ms']:.1f}"
        table.add_row(f"{r['nodes']:,}", f"{r['median_ms']:.3f}", f"{r['p90_ms']:.3f}", target, ok)
    Console().print(table)
    return 0
