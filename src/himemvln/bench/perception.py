"""``himemvln bench perception``: per-panorama cost of the three perception stages.

Median milliseconds, on one panorama at the default sizes (12 x 224 RGB, 12 x 256 depth), of:
encoding the 12 views in one batch, predicting the waypoints, and describing the candidates
(tagger + spatial describer). The panorama is rendered analytically from a two-room scene
(:func:`himemvln.perception.synthetic.demo_scene`), so the bench needs no simulator; every
stage's cost depends only on the image sizes, not on what they show.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "perception",
        help="ms per panorama: encode 12 views, predict waypoints, describe candidates",
        description="Median milliseconds per panorama of the encoder (12 views, one batch), "
        "the waypoint predictor and the candidate descriptions, on a synthetic panorama.",
    )
    parser.add_argument("--encoder", default="efficientnet-lite0", help="encoder name")
    parser.add_argument("--waypoints", default="depth", help="waypoint predictor name")
    parser.add_argument("--tagger", default="sim", help="tagger name (default: sim)")
    parser.add_argument("--repeats", type=int, default=10, help="timed runs per stage")
    parser.add_argument("--threads", type=int, default=None, help="torch threads")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


def _median_ms(fn: Callable[[], object], repeats: int, warmup: int = 2) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000.0)
    times.sort()
    return statistics.median(times), times[int(0.9 * (len(times) - 1))]


def measure(
    encoder: str = "efficientnet-lite0", waypoints: str = "depth", tagger: str = "sim",
    repeats: int = 10, threads: int | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Build the three components and time each stage on the synthetic panorama."""
    from himemvln.core import DEPTH_SIZE, RGB_SIZE
    from himemvln.perception import (
        describe_candidates,
        make_encoder,
        make_tagger,
        make_waypoint_predictor,
    )
    from himemvln.perception.synthetic import demo_scene, render_panorama

    pano = render_panorama(demo_scene(), (0.0, 0.0), 0.3, depth_size=DEPTH_SIZE,
                           rgb_size=RGB_SIZE)  # fmt: skip
    enc_cfg: dict[str, Any] = {"threads": threads} if threads is not None else {}
    enc = make_encoder(encoder, **enc_cfg)
    predictor = make_waypoint_predictor(waypoints)
    tag = make_tagger(tagger)
    wps = predictor.predict(pano)
    stages = {
        "encode_12_views": lambda: enc.encode(pano.rgb),
        "waypoints": lambda: predictor.predict(pano),
        "descriptions": lambda: describe_candidates(pano, wps, tag),
    }
    import torch

    results = {}
    for stage, fn in stages.items():
        median, p90 = _median_ms(fn, repeats)
        results[stage] = {"median_ms": median, "p90_ms": p90}
    return {
        "bench": "perception",
        "panorama": f"synthetic, 12 x {RGB_SIZE}px RGB, 12 x {DEPTH_SIZE}px depth",
        "encoder": encoder,
        "embedding_dim": enc.dim,
        "waypoint_predictor": waypoints,
        "tagger": tagger,
        "candidates": len(wps),
        "torch_threads": torch.get_num_threads(),
        "repeats": repeats,
        "stages": results,
        "total_median_ms": sum(r["median_ms"] for r in results.values()),
    }


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from himemvln.bench.output import print_json
    from himemvln.errors import ConfigError

    if args.repeats < 1:
        raise ConfigError("bench perception: --repeats must be >= 1")
    with Console(stderr=True).status("timing perception stages"):
        report = measure(args.encoder, args.waypoints, args.tagger, args.repeats, args.threads)
    if args.json:
        print_json(report)
        return 0
    table = Table(
        title=f"Perception per panorama ({report['panorama']}; encoder {report['encoder']}, "
        f"waypoints {report['waypoint_predictor']}, torch threads {report['torch_threads']})"
    )
    for col in ("stage", "median ms", "p90 ms"):
        table.add_column(col, justify="right")
    for stage, r in report["stages"].items():
        table.add_row(stage, f"{r['median_ms']:.1f}", f"{r['p90_ms']:.1f}")
    table.add_row("total", f"{report['total_median_ms']:.1f}", "")
    Console().print(table)
    return 0
