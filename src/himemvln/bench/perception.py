"""``himemvln bench perception``: per-panorama cost of the three perception stages, with every
installed encoder backend side by side.

Encoder: each backend (torch, onnxruntime, openvino, whichever are installed) encodes the 12
views of real rendered house panoramas (12 x 224 RGB from the embedded simulator, a
generated house), in one process and interleaved: every repeat runs each backend once on the
same panorama, so a load change on a shared machine hits them all alike. Printed per backend:
median and p90 wall ms, median CPU ms (all of the process's threads), and the agreement with
torch, the lowest cosine of a view's embedding to torch's. Target: the default backend
encodes a panorama in <= 150 ms median with every cosine >= 0.999.

Waypoints and descriptions: median ms on a synthetic two-room panorama
(:func:`himemvln.perception.synthetic.demo_scene`, 12 x 256 depth), whose cost depends only
on the image sizes.
"""

from __future__ import annotations

import argparse
import functools
import random
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

TARGET_ENCODE_MS = 150.0
TARGET_COSINE = 0.999
BENCH_HOUSE_SEED = 3  # any generated house; its rooms have flat walls and textured floors


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "perception",
        help="ms per panorama: encode 12 views (every backend), waypoints, descriptions",
        description="Median and p90 milliseconds per panorama of the encoder (12 views) on "
        "each installed backend side by side, with CPU ms and agreement with torch, then of "
        "the waypoint predictor and the candidate descriptions.",
    )
    parser.add_argument("--encoder", default="efficientnet-lite0", help="encoder name")
    parser.add_argument(
        "--backends",
        default=None,
        metavar="A,B",
        help="encoder backends to time (default: every installed one)",
    )
    parser.add_argument(
        "--batch", type=int, default=None, help="views per runtime call (default: the encoder's)"
    )
    parser.add_argument("--panoramas", type=int, default=4, help="house panoramas cycled")
    parser.add_argument("--waypoints", default="depth", help="waypoint predictor name")
    parser.add_argument("--tagger", default="sim", help="tagger name (default: sim)")
    parser.add_argument("--repeats", type=int, default=10, help="timed runs per stage")
    parser.add_argument("--threads", type=int, default=None, help="intra-op threads")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


def _timed(fn: Callable[[], object]) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return (time.perf_counter() - wall) * 1000.0, (time.process_time() - cpu) * 1000.0


def _median_p90(times: list[float]) -> tuple[float, float]:
    ordered = sorted(times)
    return statistics.median(ordered), ordered[int(0.9 * (len(ordered) - 1))]


def _median_ms(fn: Callable[[], object], repeats: int, warmup: int = 2) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    return _median_p90([_timed(fn)[0] for _ in range(repeats)])


def house_panoramas(count: int, seed: int = BENCH_HOUSE_SEED) -> list[np.ndarray]:
    """The RGB views of ``count`` panoramas at random navigable poses of a generated house."""
    from himemvln.envs.house.env import HouseEnvConfig, HouseScene
    from himemvln.envs.house.generate import generate_house

    scene = HouseScene(generate_house(seed), HouseEnvConfig())
    rng = random.Random(seed)
    views = []
    try:
        for _ in range(count):
            point = scene.grid.sample_point(rng)
            if point is None:
                raise RuntimeError(f"generated house {seed} has no navigable floor")
            views.append(scene.renderer.render(point, rng.uniform(0.0, 2 * np.pi)).rgb)
    finally:
        scene.close()
    return views


def _cosines(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))


def measure_encoders(
    backends: list[str],
    panoramas: list[np.ndarray],
    repeats: int,
    threads: int | None = None,
    batch: int | None = None,
) -> dict[str, dict[str, Any]]:
    """Time the EfficientNet-Lite0 backends interleaved on the same panoramas."""
    from himemvln.perception.encoders.efficientnet import EfficientNetLiteEncoder

    encoders = {
        b: EfficientNetLiteEncoder(backend=b, threads=threads, batch=batch) for b in backends
    }
    reference = None
    if "torch" in encoders:
        reference = [encoders["torch"].encode(p) for p in panoramas]
    wall: dict[str, list[float]] = {b: [] for b in backends}
    cpu: dict[str, list[float]] = {b: [] for b in backends}
    for enc in encoders.values():  # warm up: first calls allocate and pick kernels
        enc.encode(panoramas[0])
    for i in range(repeats):
        views = panoramas[i % len(panoramas)]
        for name, enc in encoders.items():
            w, c = _timed(functools.partial(enc.encode, views))
            wall[name].append(w)
            cpu[name].append(c)
    torch_median = statistics.median(wall["torch"]) if "torch" in wall else None
    out: dict[str, dict[str, Any]] = {}
    for name, enc in encoders.items():
        median, p90 = _median_p90(wall[name])
        row: dict[str, Any] = {
            "median_ms": median,
            "p90_ms": p90,
            "cpu_ms": statistics.median(cpu[name]),
            "threads": enc.threads,
        }
        if reference is not None:
            cos = np.concatenate(
                [_cosines(enc.encode(p), r) for p, r in zip(panoramas, reference, strict=True)]
            )
            row["min_cosine"] = float(cos.min())
            row["speedup_vs_torch"] = torch_median / median if torch_median else None
        out[name] = row
    return out


def measure(
    encoder: str = "efficientnet-lite0",
    waypoints: str = "depth",
    tagger: str = "sim",
    repeats: int = 10,
    threads: int | None = None,
    backends: list[str] | None = None,
    batch: int | None = None,
    panoramas: int = 4,
) -> dict[str, Any]:
    """Time every encoder backend on house panoramas, then the other stages."""
    from himemvln.core import DEPTH_SIZE, RGB_SIZE
    from himemvln.errors import ConfigError
    from himemvln.perception import describe_candidates, make_tagger, make_waypoint_predictor
    from himemvln.perception.encoders.efficientnet import DEFAULT_BACKEND
    from himemvln.perception.encoders.runtime import BACKENDS, backend_installed, check_backend
    from himemvln.perception.synthetic import demo_scene, render_panorama

    if encoder != "efficientnet-lite0":
        raise ConfigError(
            f"bench perception times efficientnet-lite0's backends, not {encoder!r}"
            " (open_clip encoders run on torch only)"
        )
    chosen = backends or [b for b in BACKENDS if backend_installed(b)]
    for b in chosen:
        check_backend(b)
    views = house_panoramas(panoramas)
    encoders = measure_encoders(chosen, views, repeats, threads, batch)
    timed = DEFAULT_BACKEND if DEFAULT_BACKEND in encoders else chosen[0]  # the stage row

    pano = render_panorama(demo_scene(), (0.0, 0.0), 0.3, depth_size=DEPTH_SIZE, rgb_size=RGB_SIZE)
    predictor = make_waypoint_predictor(waypoints)
    tag = make_tagger(tagger)
    wps = predictor.predict(pano)
    stages: dict[str, dict[str, float]] = {
        "encode_12_views": {k: encoders[timed][k] for k in ("median_ms", "p90_ms")}
    }
    for stage, fn in {
        "waypoints": lambda: predictor.predict(pano),
        "descriptions": lambda: describe_candidates(pano, wps, tag),
    }.items():
        median, p90 = _median_ms(fn, repeats)
        stages[stage] = {"median_ms": median, "p90_ms": p90}
    best = encoders[timed]
    return {
        "bench": "perception",
        "panorama": f"12 x {RGB_SIZE}px RGB of {panoramas} house panoramas (encoder); "
        f"synthetic, 12 x {DEPTH_SIZE}px depth (waypoints, descriptions)",
        "encoder": encoder,
        "default_backend": DEFAULT_BACKEND,
        "stage_backend": timed,
        "encoders": encoders,
        "embedding_dim": 1280,
        "waypoint_predictor": waypoints,
        "tagger": tagger,
        "candidates": len(wps),
        "repeats": repeats,
        "batch": batch,
        "stages": stages,
        "total_median_ms": sum(r["median_ms"] for r in stages.values()),
        "target_encode_ms": TARGET_ENCODE_MS,
        "target_cosine": TARGET_COSINE,
        "meets_target": best["median_ms"] <= TARGET_ENCODE_MS
        and best.get("min_cosine", 1.0) >= TARGET_COSINE,
    }


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from himemvln.bench.output import print_json
    from himemvln.errors import ConfigError

    if args.repeats < 1 or args.panoramas < 1:
        raise ConfigError("bench perception: --repeats and --panoramas must be >= 1")
    if args.batch is not None and args.batch < 1:
        raise ConfigError("bench perception: --batch must be >= 1")
    backends = [b.strip() for b in args.backends.split(",") if b.strip()] if args.backends else None
    with Console(stderr=True).status("timing perception stages"):
        report = measure(
            args.encoder,
            args.waypoints,
            args.tagger,
            args.repeats,
            args.threads,
            backends,
            args.batch,
            args.panoramas,
        )
    if args.json:
        print_json(report)
        return 0
    console = Console()
    enc = Table(
        title=f"encode 12 views, {report['encoder']} ({report['repeats']} interleaved "
        f"runs over {args.panoramas} house panoramas)",
        caption="* the default backend; speedup and min cos (lowest cosine of a view's "
        "embedding) against torch",
    )
    # short headers: the table fits 80 columns (a log file, a CI page)
    for col in ("backend", "threads", "median ms", "p90 ms", "CPU ms", "speedup", "min cos"):
        enc.add_column(col, justify="right", no_wrap=True)
    for name, r in report["encoders"].items():
        label = f"{name} *" if name == report["default_backend"] else name
        speed = f"{r['speedup_vs_torch']:.2f}x" if r.get("speedup_vs_torch") else "-"
        cos = f"{r['min_cosine']:.6f}" if "min_cosine" in r else "-"
        enc.add_row(
            label,
            str(r["threads"]),
            f"{r['median_ms']:.1f}",
            f"{r['p90_ms']:.1f}",
            f"{r['cpu_ms']:.1f}",
            speed,
            cos,
        )
    console.print(enc)
    verdict = "met" if report["meets_target"] else "NOT met"
    console.print(
        f"target: {report['stage_backend']} <= {TARGET_ENCODE_MS:.0f} ms median, "
        f"cosine >= {TARGET_COSINE}: {verdict}"
    )
    table = Table(
        title=f"Perception per panorama (waypoints {report['waypoint_predictor']}, "
        f"encoder on {report['stage_backend']})"
    )
    for col in ("stage", "median ms", "p90 ms"):
        table.add_column(col, justify="right")
    for stage, r in report["stages"].items():
        table.add_row(stage, f"{r['median_ms']:.1f}", f"{r['p90_ms']:.1f}")
    table.add_row("total", f"{report['total_median_ms']:.1f}", "")
    console.print(table)
    return 0
