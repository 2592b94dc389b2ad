"""``himemvln bench habitat``: what the sidecar adds to a decision step beyond the render.

The same walk (one episode, scripted ``MoveTo`` actions, a 12-view RGB-D panorama per step)
runs through two ``HabitatEnv``s in lockstep: one calls the simulator in this process, the
other a sidecar subprocess over a Unix socket. Both drive the same habitat-sim double (the
strict test double ``tests/envs/habitat/double/habitat_sim.py``: a ray-cast room, cheap next
to a GPU render but with real image sizes). The overhead of a step is its wall time minus
the simulator's own time (the render, the moves: measured in the sidecar and in process)
in sidecar mode, less the same in process: the round trip (one ``batch`` request per step),
JSON headers, and the panorama's 5 MB (224/256 px) through shared memory
(``--socket-only``: through the socket), and the copy of the RGB views out of it. Target:
<= 5 ms per step. The transport is broken down too: the request's and the reply's way
(each waits for its process to get a core) and the copy-out.

Medians over ``--steps`` after warm-up, wall-clock; in-process and sidecar steps alternate,
so load from other processes hits both alike (the load average is printed: a shared machine
reads slower and noisier).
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
    parser.add_argument(
        "--double-version",
        default="0.3.4",
        help="habitat-sim API the double follows (0.1.7, 0.2.5, 0.3.3, 0.3.4)",
    )
    parser.add_argument(
        "--habitat-python", metavar="PYTHON", help="the sidecar's interpreter (default: this one)"
    )
    parser.add_argument(
        "--socket-only",
        action="store_true",
        help="send panoramas through the socket, not shared memory",
    )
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
    spec = importlib.util.spec_from_file_location("habitat_sim_double", folder / "habitat_sim.py")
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
    env_vars = dict(
        os.environ, PYTHONPATH=str(folder), HABITAT_SIM_DOUBLE_VERSION=args.double_version
    )
    limit = args.steps + WARMUP + 1
    episode = Episode(
        episode_id="bench",
        trajectory_id=0,
        scene_id="mp3d/bench/bench.glb",
        start_position=(0.0, 0.0, 0.0),
        start_rotation=quaternion_from_heading(0.0),
        goals=(Goal((3.0, 0.0, 1.0), 3.0),),
        instruction=Instruction("bench"),
        geodesic_distance=math.hypot(3.0, 1.0),
    )
    rng = random.Random(0)
    actions = [
        MoveTo(rng.random() * 2 * math.pi, 0.25 * rng.randint(1, 8))
        for _ in range(args.steps + WARMUP)
    ]
    keys = ("in_process", "sidecar", "render", "overhead", "transport", "request", "reply", "copy")
    times: dict[str, list[float]] = {k: [] for k in keys}
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / "mp3d" / "bench" / "bench.glb"
        scene.parent.mkdir(parents=True)
        scene.write_bytes(b"glTF")
        backend = LocalBackend(_load_double(folder, args.double_version))
        client = spawn_sidecar(
            args.habitat_python or sys.executable, env=env_vars, shared_memory=not args.socket_only
        )
        local = HabitatEnv(tmp, backend=backend, rig=rig, max_decision_steps=limit)
        remote = HabitatEnv(tmp, backend=client, rig=rig, max_decision_steps=limit)
        try:
            local.reset(episode, seed=0)
            remote.reset(episode, seed=0)
            for i, action in enumerate(actions):
                compute = backend.compute_ms
                t_local = _timed(lambda a=action: local.step(a))
                local_compute = backend.compute_ms - compute
                compute, transport = client.compute_ms, client.transport_ms
                waits = dict(client.waits_ms)
                t_remote = _timed(lambda a=action: remote.step(a))
                remote_compute = client.compute_ms - compute
                t_render = _timed(lambda: backend.call("render"))
                if i < WARMUP:
                    continue
                times["in_process"].append(t_local)
                times["sidecar"].append(t_remote)
                times["render"].append(t_render)
                # each side's step without its own simulator time: what is left differs only
                # by what the sidecar adds (transport, copies); the two renders may differ
                # under load, as two processes get the cores unequally
                times["overhead"].append((t_remote - remote_compute) - (t_local - local_compute))
                times["transport"].append(client.transport_ms - transport)
                for key, value in client.waits_ms.items():
                    times[key].append(value - waits[key])
            same = local.trajectory().to_json() == remote.trajectory().to_json()
            info = dict(client.info)
        finally:
            local.close()
            remote.close()
    med = {k: statistics.median(v) for k, v in times.items()}
    mean = {k: statistics.fmean(v) for k, v in times.items()}  # means add up; medians do not
    over = sorted(times["overhead"])
    bytes_per_step = 12 * (rig.rgb_size**2 * 3 + rig.depth_size**2 * 4)
    bytes_per_step += 12 * rig.depth_size**2 * 4 if rig.semantic else 0
    return {
        "bench": "habitat",
        "steps": args.steps,
        "rgb_size": rig.rgb_size,
        "depth_size": rig.depth_size,
        "semantic": rig.semantic,
        "panorama_bytes": bytes_per_step,
        "transport": "socket" if args.socket_only else "shared memory",
        "double": info.get("habitat_sim"),
        "sidecar_python": info.get("python"),
        "render_ms": med["render"],
        "in_process_step_ms": med["in_process"],
        "sidecar_step_ms": med["sidecar"],
        "overhead_ms": med["overhead"],
        "overhead_p90_ms": over[int(0.9 * (len(over) - 1))],
        "overhead_mean_ms": mean["overhead"],
        "transport_mean_ms": mean["transport"],
        "request_wait_mean_ms": mean["request"],
        "reply_wait_mean_ms": mean["reply"],
        "copy_out_mean_ms": mean["copy"],
        "target_ms": TARGET_MS,
        "meets_target": med["overhead"] <= TARGET_MS,
        "identical_trajectories": same,
        "load_average": list(os.getloadavg()),
    }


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
    table = Table(
        title=f"habitat sidecar overhead per decision step (12-view {kind}, "
        f"{figures['rgb_size']}/{figures['depth_size']} px, "
        f"{figures['panorama_bytes'] / 1e6:.1f} MB; target <= {TARGET_MS:g} ms)"
    )
    for col in (
        "render ms",
        "in-process step ms",
        "sidecar step ms",
        "overhead ms",
        "overhead p90 ms",
        "ok",
        "same trajectory",
    ):
        table.add_column(col, justify="right")
    table.add_row(
        f"{figures['render_ms']:.1f}",
        f"{figures['in_process_step_ms']:.1f}",
        f"{figures['sidecar_step_ms']:.1f}",
        f"{figures['overhead_ms']:.2f}",
        f"{figures['overhead_p90_ms']:.2f}",
        "yes" if figures["meets_target"] else "NO",
        "yes" if figures["identical_trajectories"] else "NO",
    )
    Console().print(table)
    load = ", ".join(f"{x:.1f}" for x in figures["load_average"])
    Console().print(
        f"means: overhead {figures['overhead_mean_ms']:.2f} ms, of it transport "
        f"{figures['transport_mean_ms']:.2f} ms = request "
        f"{figures['request_wait_mean_ms']:.2f} + reply "
        f"{figures['reply_wait_mean_ms']:.2f} + copy-out "
        f"{figures['copy_out_mean_ms']:.2f} ms (+ the sidecar's own bookkeeping)"
    )
    Console().print(
        f"panoramas by {figures['transport']}; double habitat-sim "
        f"{figures['double']}, sidecar Python "
        f"{figures['sidecar_python']}; {figures['steps']} steps; load average "
        f"{load} (a busy machine reads slower)"
    )
    return 0
