"""``himemvln bench serve``: the navigator server's own cost per step, beyond the agent's.

Per wire form of a 12-view panorama (RGB 224 px, depth 256 px by default):

- ``decode``: reading the payload into the agent's validated :class:`Panorama` (NPZ members
  or JPEG/PNG decoding, every shape/dtype/range check) — in process, no HTTP;
- ``reply``: building the JSON reply from a decision record (5 candidates) and serialising it;
- ``http``: a real uvicorn server on loopback with a stub agent that decides instantly; the
  figure is the server's own ``timings.server_ms`` (multipart parsing, decode, validation,
  session bookkeeping, the fsynced log line — everything but receiving the body and the
  agent), with receiving the body (``read_ms``, transfer) and the client's round trip beside.

The target (<= 30 ms) is held against ``http`` + ``reply``: all the server adds to a step.
The images are smooth gradients with camera-like noise, which compress about as real frames
do (flat synthetic colours would flatter the compressed forms). Medians of ``--repeats``
after warm-up, wall-clock; the load average is printed, since a shared machine reads slower.

``--concurrent N`` measures the server under load instead: ``himemvln serve`` (the real agent
of ``--config``/``--set``, its models shared by all sessions) runs in a subprocess; N episodes
(demo-scene panoramas, NPZ with float32 depth and semantics as ``drive`` sends) are first
served one at a time, then all N at once over loopback. It prints p50/p95 of the server's own
work per step (``timings.server_ms``: everything but receiving the body and the agent) and
of the agent's time, the errors, whether every concurrent reply equals the same episode's
reply served alone, and the server process's peak RSS (``VmHWM``). Targets: 0 errors, all
replies identical, peak RSS <= 1.5 GB, server p95 <= 30 ms.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from himemvln.agent.records import AgentStep, EpisodeLog

TARGET_MS = 30.0
FORMS = ("npz-uint16", "npz-uint16-zip", "npz-float32-semantic", "images")


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "serve",
        help="navigator server overhead per step: decode, validate, reply (target <= 30 ms)",
        description="Median milliseconds the server adds to a step beyond the agent's own "
        "compute, per payload form (NPZ uint16 depth, compressed NPZ, NPZ float32 + "
        "semantics as 'drive' sends, JPEG+PNG multipart); target <= 30 ms.",
    )
    parser.add_argument("--rgb-size", type=int, default=224)
    parser.add_argument("--depth-size", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=20, help="timed runs per figure")
    parser.add_argument("--no-http", action="store_true", help="skip the uvicorn round trips")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument(
        "--concurrent",
        type=int,
        default=0,
        metavar="N",
        help="drive N episodes at once through a 'himemvln serve' subprocess "
        "(the real agent) and print server/agent p50/p95, errors, peak RSS",
    )
    parser.add_argument("--steps", type=int, default=6, help="--concurrent: steps per episode")
    parser.add_argument(
        "--max-concurrent-steps",
        type=int,
        metavar="K",
        help="--concurrent: the server's decision slots (default: its CPU cores)",
    )
    parser.add_argument(
        "--server-src",
        type=Path,
        metavar="DIR",
        help="--concurrent: run the server from another checkout's src folder "
        "(e.g. a git worktree of the baseline), driven by this client",
    )
    parser.add_argument("--config", type=Path, help="--concurrent: the served agent's YAML")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="--concurrent: override an agent config key",
    )
    parser.set_defaults(func=run)


# -- inputs -------------------------------------------------------------------------------------
def bench_panorama(rgb_size: int = 224, depth_size: int = 256, seed: int = 0) -> Any:
    """A panorama with smooth structure and sensor-like noise (and semantic blocks)."""
    from himemvln.core import ObjectLabel, Panorama

    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:rgb_size, 0:rgb_size] / rgb_size
    rgb = np.empty((12, rgb_size, rgb_size, 3), np.uint8)
    for k in range(12):
        base = np.stack(
            [120 + 80 * np.sin(3 * xs + k), 100 + 60 * ys, 90 + 50 * np.cos(2 * xs * ys + k)], -1
        )
        rgb[k] = np.clip(base + rng.normal(0, 6, base.shape), 0, 255).astype(np.uint8)
    dy, dx = np.mgrid[0:depth_size, 0:depth_size] / depth_size
    depth = np.stack([1.0 + 5.0 * (1 - dy) + 0.5 * np.sin(4 * dx + k) for k in range(12)])
    depth = (depth + rng.normal(0, 0.01, depth.shape)).astype(np.float32)
    block = (np.floor(dx * 6) + 6 * np.floor(dy * 4)).astype(np.int32) + 3
    semantic = np.stack([block + 24 * k for k in range(12)]).astype(np.int32)
    labels = {i: ObjectLabel(f"object {i}", "room") for i in range(3, 3 + 24 * 12)}
    return Panorama(rgb=rgb, depth=depth, semantic=semantic, labels=labels)


def payload(panorama: Any, form: str) -> tuple[bytes, str]:
    """(body, content type) of a step in one wire form."""
    from himemvln.serve.client import panorama_files, panorama_npz

    if form == "images":
        import httpx

        request = httpx.Request("POST", "http://bench/", files=panorama_files(panorama))
        return request.read(), request.headers["content-type"]
    body = panorama_npz(
        panorama,
        depth_format="float32" if form == "npz-float32-semantic" else "uint16",
        send_semantics=form == "npz-float32-semantic",
        compress=form == "npz-uint16-zip",
    )
    return body, "application/x-npz"


class StubAgent:
    """Decides instantly (the first of 5 fixed candidates), with a realistic record."""

    def __init__(self) -> None:
        self._steps: list[AgentStep] = []

    def start(self, episode_id: str, instruction: str, *, seed: int = 0) -> None:
        self._steps = []

    def act(self, observation: Any) -> Any:
        from himemvln.agent.records import AgentStep, CandidateRecord
        from himemvln.core import MoveTo, Pose
        from himemvln.memory.localer import Localization
        from himemvln.navigator.base import Decision, Reasoning, StepRecord

        cands = tuple(
            CandidateRecord(
                i,
                round(i * 1.2, 4),
                1.5 + 0.25 * i,
                f"[{i}] front-left {30 * i}°, {1.5 + 0.25 * i:.2f} m: kitchen; fridge 2.1 m "
                "ahead, counter 2.4 m left, stove 3.0 m right",
                0.8,
                0.7,
                False,
            )
            for i in range(5)
        )
        step = len(self._steps)
        action = MoveTo(cands[0].angle, cands[0].distance)
        self._steps.append(
            AgentStep(
                step=step,
                pose=Pose((0.0, 0.0, 0.0), 0.0),
                candidates=cands,
                localization=Localization(step, 0, False, 0.4, None, 0.85, 1, 1),
                localer_text="Visual memory: 1 places explored. " * 8,
                globaler_text="Review of the route so far: " * 8,
                decision=Decision(
                    0,
                    Reasoning(("go to the kitchen",) * 3, 0, 0.2, "the fridge " * 20),
                    StepRecord(parse_status="ok", llm_calls=1),
                ),
                action=action,
                timings={"waypoints_s": 0.0, "navigator_s": 0.0},
            )
        )
        return action

    def report_executed(self, turned: float, travelled: float) -> None:
        pass

    def episode_log(self) -> EpisodeLog:
        from himemvln.agent.records import (
            EpisodeCounters,
            EpisodeLog,
            GlobalerState,
            LocalerState,
            Origin,
        )

        return EpisodeLog(
            "",
            "",
            tuple(self._steps),
            EpisodeCounters(),
            None,
            LocalerState(True, 0, {"nodes": []}, ()),
            GlobalerState(True, {"final_target": "fridge"}, None, Origin("back", 1.0, 0.0), (), 1),
        )


# -- measurements ---------------------------------------------------------------------------------
def _stats(times: list[float]) -> dict[str, float]:
    times = sorted(times)
    return {"median_ms": statistics.median(times), "p90_ms": times[int(0.9 * (len(times) - 1))]}


def _timed(fn: Any, repeats: int, warmup: int = 2) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1000.0)
    return _stats(out)


def measure_decode(panorama: Any, form: str, repeats: int) -> dict[str, float]:
    from himemvln.serve.payload import StepLimits, decode_step_body

    body, content_type = payload(panorama, form)
    limits = StepLimits()
    return _timed(lambda: decode_step_body(body, content_type, limits), repeats)


def measure_reply(repeats: int) -> dict[str, float]:
    from himemvln.core import MoveTo
    from himemvln.serve.sessions import build_step_response

    agent = StubAgent()
    agent.act(None)
    log = agent.episode_log()

    def reply() -> None:
        r = build_step_response(
            "0" * 32, 0, MoveTo(0.5, 1.5), log.steps[-1], log, semantics=False, end_reason=None
        )
        r.model_dump_json()

    return _timed(reply, repeats)


def measure_http(
    panorama: Any, forms: tuple[str, ...], repeats: int
) -> dict[str, dict[str, float]]:
    """The server's own time over real HTTP (uvicorn on loopback), per form."""
    from himemvln.serve.app import create_app
    from himemvln.serve.settings import ServeSettings
    from himemvln.serve.testing import running_server

    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        app = create_app(ServeSettings(log_dir=Path(tmp)), agent_factory=StubAgent)
        with running_server(app) as url:
            import httpx

            with httpx.Client(base_url=url, timeout=60.0) as http:
                for form in forms:
                    body, content_type = payload(panorama, form)
                    headers = {"Content-Type": content_type}
                    server, read, trip = [], [], []
                    for i in range(repeats + 2):
                        if i % 12 == 0:  # a fresh episode before the step limit (15)
                            eid = http.post("/v1/episodes", json={"instruction": "go"}).json()
                            eid = eid["episode_id"]
                        t0 = time.perf_counter()
                        r = http.post(f"/v1/episodes/{eid}/step", content=body, headers=headers)
                        elapsed = (time.perf_counter() - t0) * 1000.0
                        r.raise_for_status()
                        if i >= 2:
                            server.append(float(r.json()["timings"]["server_ms"]))
                            read.append(float(r.json()["timings"]["read_ms"]))
                            trip.append(elapsed)
                    results[form] = {
                        "server_ms": statistics.median(server),
                        "server_p90_ms": sorted(server)[int(0.9 * (len(server) - 1))],
                        "read_ms": statistics.median(read),
                        "round_trip_ms": statistics.median(trip),
                    }
    return results


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from himemvln.bench.output import print_json
    from himemvln.errors import ConfigError

    if args.repeats < 1:
        raise ConfigError("bench serve: --repeats must be >= 1")
    if args.concurrent:
        from himemvln.bench.serve_load import run_load

        return run_load(args)
    console = Console(stderr=True)
    pano = bench_panorama(args.rgb_size, args.depth_size)
    rows: list[dict[str, Any]] = []
    with console.status("decode + validate"):
        reply = measure_reply(args.repeats)
        for form in FORMS:
            body, _ = payload(pano, form)
            rows.append(
                {
                    "form": form,
                    "bytes": len(body),
                    "decode": measure_decode(pano, form, args.repeats),
                }
            )
    if not args.no_http:
        with console.status("HTTP round trips (uvicorn on loopback)"):
            http = measure_http(pano, FORMS, args.repeats)
        for row in rows:
            row["http"] = http[row["form"]]
    for row in rows:
        own = row["http"]["server_ms"] if "http" in row else row["decode"]["median_ms"]
        row["overhead_ms"] = own + reply["median_ms"]
        row["meets_target"] = row["overhead_ms"] <= TARGET_MS
    figures: dict[str, Any] = {
        "bench": "serve",
        "rgb_size": args.rgb_size,
        "depth_size": args.depth_size,
        "target_ms": TARGET_MS,
        "reply": reply,
        "forms": rows,
        "load_average": list(os.getloadavg()),
    }
    if args.json:
        print_json(figures)
        return 0
    table = Table(
        title=f"server overhead per step ({args.rgb_size}/{args.depth_size} px; "
        f"target <= {TARGET_MS:g} ms)"
    )
    for col in (
        "form",
        "bytes",
        "decode ms",
        "server ms",
        "+ reply ms",
        "overhead ms",
        "ok",
        "read ms",
        "round trip ms",
    ):
        table.add_column(col, justify="left" if col == "form" else "right")
    for row in rows:
        h = row.get("http", {})
        table.add_row(
            row["form"],
            f"{row['bytes']:,}",
            f"{row['decode']['median_ms']:.1f}",
            f"{h['server_ms']:.1f}" if h else "-",
            f"{reply['median_ms']:.2f}",
            f"{row['overhead_ms']:.1f}",
            "yes" if row["meets_target"] else "NO",
            f"{h['read_ms']:.1f}" if h else "-",
            f"{h['round_trip_ms']:.1f}" if h else "-",
        )
    Console().print(table)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    Console().print(f"load average {load} (a busy machine reads slower)")
    return 0
