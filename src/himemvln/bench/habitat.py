"""``himemvln bench habitat``: what the sidecar adds to a decision step beyond the render.

The same walk (one episode, scripted ``MoveTo`` actions, a 12-view RGB-D panorama per step)
runs through two ``HabitatEnv``s in lockstep: one calls the simulator in this process, the
other a sidecar subprocess over a Unix socket. Both drive the same habitat-sim double (the
strict test double of ``tests/envs/habitat/double``: a ray-cast room, cheap next to a GPU
render but with real image sizes), so the difference per step is the sidecar's own cost:
three round trips (turn, forward steps, render), JSON headers, and the panorama's raw bytes
(about 5 MB at 224/256 px) through shared memory (``--socket-only``: through the socket).
Target: <= 5 ms per step.

Medians over ``--steps`` after warm-up, wall-clock, and the median of the per-step
differences; in-process and sidecar steps alternate, so load from other processes hits both
alike (the load average is printed: a shared machine reads slower and noisier).
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import random
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

TARGET_MS = 5.0
WARMUP = 3
DOUBLE_HELP = "the folder holding the habitat_sim double (tests/envs/habitat/double)"


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "habitat",
        help="habitat sidecar overhead per decision step beyond the render (target <= 5 ms)",
        description="Median milliseconds a habitat sidecar over a Unix socket adds to a "
        "decision step (turn, forward steps, 12-view RGB-D panorama) beyond the same step "
        "in process, both against the habitat-sim test double; target <= 5 ms.",
    )
    parser.add_argument("--steps", type=int, default=40, help="timed decision steps")
    parser.add_argument("--rgb-size", type=int, default=224)
    parser.add_argument("--depth-size", type=int, default=256)
    parser.add_argument("--semantic", action="store_true", help="add 12 semantic cameras")
    parser.add_argument("--double", type=Path, metavar="DIR", help=DOUBLE_HELP)
    parser.add_argument("--double-version", default="0.3.4",
                        help="habitat-sim API the double follows (0.1.7, 0.2.5, 0.3.3, 0.3.4)")
    parser.add_argument("--habitat-python", metavar="PYTHON",
                        help="the sidecar's interpreter (default: this one)")  # fmt: skip
    parser.add_argument("--socket-only", action="store_true",
                        help="send panoramas through the socket, not shared memory")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


def _double_dir(option: Path | None) -> Path:
    from himemvln.errors import ConfigError

    folder = option or Path(__file__).resolve().parents[3] / "tests" / "envs" / "habitat" / "double"
    if not (folder / "habitat_sim.py").is_file():
        raise ConfigError(
            f"bench habitat: no habitat_sim double in {folder}; pass --double DIR, {DOUBLE_HELP} "
            "of a source checkout"
        )
    return folder


def _load_double(folder: Path, version: str) -> Any:
    spec = importlib.util.spec_from_file_location(
        "habitat_sim_double", folder / "habitat_sim.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.make(version)


def _timed(fn: Any) -> float:
    t0 = time.perf_counter()
    fn()
    return (time.perf_counter() - t0) * 1000.0


def measure(args: argparse.Namespace) -> dict[str, Any]:
    import sys

    from himemvln.core import Episode, Goal, Instruction, MoveTo, quaternion_from_heading
    from himemvln.envs.habitat import HabitatEnv, LocalBackend, spawn_sidecar
    from himemvln.envs.habitat.sensors import RigConfig

    folder = _double_dir(args.double)
    rig = RigConfig(rgb_size=args.rgb_size, depth_size=args.depth_size, semantic=args.semantic)
    env_vars = dict(os.environ, PYTHONPATH=str(folder), HABITAT_SIM_DOUBLE_VERSION=args.double_version)
    limit = args.steps + WARMUP + 1
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / "mp3d" / "bench" / "bench.glb"
        scene.parent.mkdir(parents=True)
        scene.write_bytes(b"glTF")
        local = HabitatEnv(
            tmp, backend=LocalBackend(_load_double(folder, args.double_version)), rig=rig,
            max_decision_steps=limit,
        )  # fmt: skip
        remote = HabitatEnv(
            tmp, backend=spawn_sidecar(args.habitat_python or sys.executable, env=env_vars),
            rig=rig, max_decision_steps=limit,
        )  # fmt: skip
        episode = Episode(
            episode_id="bench", trajectory_id=0, scene_id="mp3d/bench/bench.glb",
            start_position=(0.0, 0.0, 0.0), start_rotation=quaternion_from_heading(0.0),
            goals=(Goal((3.0, 0.0, 1.0), 3.0),), instruction=Instruction("bench"),
            geodesic_distance=math.hypot(3.0, 1.0),
        )  # fmt: skip
        rng = random.Random(0)
        actions = [MoveTo(rng.random() * 2 * math.pi, 0.25 * rng.randint(1, 8))
                   for _ in range(args.steps + WARMUP)]  # fmt: skip
        times: dict[str, list[float]] = {"local": [], "sidecar": [], "render": [], "wire": []}
        client = remote.backend
        if args.socket_only:
            client._use_shm = False  # type: ignore[attr-defined]
        try:
            local.reset(episode, seed=0)
            remote.reset(episode, seed=0)
            for i, action in enumerate(actions):
                t_local = _timed(lambda a=action: local.step(a))
                before = client.transport_ms  # type: ignore[attr-defined]
                t_remote = _timed(lambda a=action: remote.step(a))
                wire = client.transport_ms - before  # type: ignore[attr-defined]
                t_render = _timed(lambda: local.backend.call("render"))
                if i >= WARMUP:
                    times["local"].append(t_local)
                    times["sidecar"].append(t_remote)
                    times["render"].append(t_render)
                    times["wire"].append(wire)
            same = local.trajectory().to_json() == remote.trajectory().to_json()
            info = dict(remote.backend.info)  # type: ignore[attr-defined]
        finally:
            local.close()
            remote.close()
    diffs = sorted(b - a for a, b in zip(times["local"], times["sidecar"], strict=True))
    wire = sorted(times["wire"])
    bytes_per_step = 12 * (rig.rgb_size**2 * 3 + rig.depth_size**2 * 4)
    bytes_per_step += 12 * rig.depth_size**2 * 4 if rig.semantic else 0
    overhead = statistics.median(wire)
    return {
        "bench": "habitat", "steps": args.steps, "rgb_size": rig.rgb_size,
        "depth_size": rig.depth_size, "semantic": rig.semantic, "panorama_bytes": bytes_per_step,
        "transport": "socket" if args.socket_only else "shared memory",
        "double": info.get("habitat_sim"), "sidecar_python": info.get("python"),
        "render_ms": statistics.median(times["render"]),
        "in_process_step_ms": statistics.median(times["local"]),
        "sidecar_step_ms": statistics.median(times["sidecar"]),
        "overhead_ms": overhead, "overhead_p90_ms": wire[int(0.9 * (len(wire) - 1))],
        "step_difference_ms": statistics.median(diffs),
        "target_ms": TARGET_MS, "meets_target": overhead <= TARGET_MS,
        "identical_trajectories": same, "load_average": list(os.getloadavg()),
    }  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from himemvln.bench.output import print_json
    from himemvln.errors import ConfigError

    if args.steps < 1:
        raise ConfigError("bench habitat: --steps must be >= 1")
    with Console(stderr=True).status("in-process and sidecar steps, in lockstep"):
        figures = measure(args)
    if args.json:
        print_json(figures)
        return 0
    kind = "RGB-D + semantic" if figures["semantic"] else "RGB-D"
    table = Table(title=f"habitat sidecar overhead per decision step (12-view {kind}, "
                  f"{figures['rgb_size']}/{figures['depth_size']} px, "
                  f"{figures['panorama_bytes'] / 1e6:.1f} MB; target <= {TARGET_MS:g} ms)")  # fmt: skip
    for col in ("render ms", "in-process step ms", "sidecar step ms", "overhead ms",
                "overhead p90 ms", "ok", "same trajectory"):  # fmt: skip
        table.add_column(col, justify="right")
    table.add_row(
        f"{figures['render_ms']:.1f}", f"{figures['in_process_step_ms']:.1f}",
        f"{figures['sidecar_step_ms']:.1f}", f"{figures['overhead_ms']:.2f}",
        f"{figures['overhead_p90_ms']:.2f}", "yes" if figures["meets_target"] else "NO",
        "yes" if figures["identical_trajectories"] else "NO",
    )  # fmt: skip
    Console().print(table)
    load = ", ".join(f"{x:.1f}" for x in figures["load_average"])
    Console().print(f"panoramas by {figures['transport']}; double habitat-sim "
                    f"{figures['double']}, sidecar Python "
                    f"{figures['sidecar_python']}; {figures['steps']} steps; load average "
                    f"{load} (a busy machine reads slower)")  # fmt: skip
    return 0
