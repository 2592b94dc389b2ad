"""``himemvln bench serve --concurrent N``: the navigator server under N concurrent episodes.

See :mod:`himemvln.bench.serve` for what is printed. The server is a ``himemvln serve``
subprocess (so its peak RSS is the server's alone: ``VmHWM`` from ``/proc``); the episodes are
demo-scene panoramas (a pool rendered once, at ``--rgb-size``/``--depth-size``) with distinct
instructions, sent as ``drive`` sends them (NPZ, float32 depth, semantic ids and labels, the
step index and pose in ``meta``). Each episode is served alone first, then all at once; a
concurrent reply must equal its solo reply in everything but timings.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import os
import secrets
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

SERVER_TARGET_MS = 30.0
RSS_TARGET_MB = 1536.0
REFUSAL_TARGET_MS = 50.0  # the 401 to a 32 MiB wrong-token body; /health meanwhile
RSS_GROWTH_MB = 8.0  # "no RSS growth": well under the 32 MiB body each attacker sends
CLOSE_TARGET_S = 15.0  # idle and half-sent connections
START_TIMEOUT_S = 300.0  # loading the models on a busy machine
REQUEST_TIMEOUT_S = 600.0
POSES = (
    (0.0, 0.0, 0.0),
    (0.0, -1.0, 0.3),
    (0.5, -2.0, 6.0),
    (0.0, -3.0, 0.0),
    (-1.0, -4.0, 0.8),
    (0.0, -5.0, 5.5),
    (1.0, -4.5, 3.1),
    (1.0, -1.0, 1.6),
)
INSTRUCTIONS = (
    "Walk through the doorway into the living room and stop next to the sofa.",
    "Leave the kitchen, go past the plant and wait by the tv.",
    "Turn around, walk to the fridge and stop.",
    "Go forward through the door, turn left and stop at the sofa.",
    "Walk past the counter into the living room and stop in front of the tv.",
    "Exit the kitchen and stop next to the plant on your right.",
    "Go to the living room, then come back to the fridge.",
    "Walk straight ahead through the doorway and stop after two metres.",
)
# Reply fields that depend on timing, not on the decision.
VOLATILE = ("timings", "episode_id", "replayed")


@dataclass
class EpisodeRun:
    replies: list[dict[str, Any]] = field(default_factory=list)
    server_ms: list[float] = field(default_factory=list)  # timings.server_ms (in the reply)
    full_server_ms: list[float] = field(default_factory=list)  # Server-Timing "server"
    client_ms: list[float] = field(default_factory=list)  # round trip less queue and agent
    read_ms: list[float] = field(default_factory=list)
    agent_ms: list[float] = field(default_factory=list)
    decode_ms: list[float] = field(default_factory=list)
    queue_ms: list[float] = field(default_factory=list)
    server_cpu_ms: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


def run_load(args: argparse.Namespace) -> int:
    from himemvln.bench.output import print_json
    from himemvln.errors import ConfigError

    n, steps = args.concurrent, args.steps
    if n < 1 or not 1 <= steps <= 15:
        raise ConfigError("bench serve: --concurrent must be >= 1 and --steps in 1..15")
    pool = _panoramas(args.rgb_size, args.depth_size)
    token = secrets.token_hex(24)
    with tempfile.TemporaryDirectory() as tmp, _server(args, Path(tmp), n, token) as (url, pid):
        loaded_mb = _rss_mb(pid, "VmRSS")
        attack = _attack(url, pid)
        solo = [_episode(url, i, steps, pool, token) for i in range(n)]
        threads_out: list[EpisodeRun | None] = [None] * n
        start = threading.Barrier(n)

        def worker(i: int) -> None:
            start.wait(timeout=REQUEST_TIMEOUT_S)
            threads_out[i] = _episode(url, i, steps, pool, token)

        threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(n)]
        t0 = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join(REQUEST_TIMEOUT_S * steps)
        wall_s = time.perf_counter() - t0
        peak_mb = _rss_mb(pid, "VmHWM")
    together = [r if r is not None else EpisodeRun(errors=["did not finish"]) for r in threads_out]
    identical = sum(_same(a, b) for a, b in zip(solo, together, strict=True))
    figures = {
        "bench": "serve",
        "concurrent": n,
        "steps": steps,
        "rgb_size": args.rgb_size,
        "depth_size": args.depth_size,
        "wall_s": round(wall_s, 2),
        "server_work_ms": _percentiles([x for r in together for x in r.full_server_ms]),
        "server_ms": _percentiles([x for r in together for x in r.server_ms]),
        "client_overhead_ms": _percentiles([x for r in together for x in r.client_ms]),
        "read_ms": _percentiles([x for r in together for x in r.read_ms]),
        "agent_ms": _percentiles([x for r in together for x in r.agent_ms]),
        "decode_ms": _percentiles([x for r in together for x in r.decode_ms]),
        "queue_ms": _percentiles([x for r in together for x in r.queue_ms]),
        "server_cpu_ms": _percentiles([x for r in together for x in r.server_cpu_ms]),
        "solo_server_work_ms": _percentiles([x for r in solo for x in r.full_server_ms]),
        "solo_server_ms": _percentiles([x for r in solo for x in r.server_ms]),
        "solo_agent_ms": _percentiles([x for r in solo for x in r.agent_ms]),
        "errors": sum(len(r.errors) for r in together) + sum(len(r.errors) for r in solo),
        "error_messages": [e for r in [*solo, *together] for e in r.errors][:10],
        "identical_to_solo": identical,
        "episodes": n,
        "rss_after_load_mb": round(loaded_mb, 1),
        "peak_rss_mb": round(peak_mb, 1),
        "targets": {
            "server_p95_ms": SERVER_TARGET_MS,
            "peak_rss_mb": RSS_TARGET_MB,
            "errors": 0,
            "identical_to_solo": n,
        },
        "attack": attack,
        "server_src": str(args.server_src) if args.server_src else None,
        "load_average": list(os.getloadavg()),
    }
    # A server from before Server-Timing is held to its own in-reply figure (and says so).
    target = "server_work_ms" if figures["server_work_ms"]["n"] else "server_ms"
    figures["target_figure"] = target
    figures["meets_targets"] = bool(
        figures["errors"] == 0
        and identical == n
        and peak_mb <= RSS_TARGET_MB
        and figures[target]["p95"] <= SERVER_TARGET_MS
    )
    if args.json:
        print_json(figures)
    else:
        _print(figures)
    return 0


# -- the server subprocess ----------------------------------------------------------------------
@contextlib.contextmanager
def _server(args: argparse.Namespace, tmp: Path, n: int, token: str) -> Iterator[tuple[str, int]]:
    import httpx

    with socket.socket() as probe:  # a free port (the server binds it a moment later)
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    command = [
        sys.executable,
        "-c",
        "import sys; from himemvln.cli.main import main; sys.exit(main(sys.argv[1:]))",
        "serve",
        "--port",
        str(port),
        "--log-dir",
        str(tmp / "logs"),
        "--max-episodes",
        str(n),
        "--max-connections",
        str(max(64, 4 * n)),
    ]
    if getattr(args, "max_concurrent_steps", None):
        command += ["--max-concurrent-steps", str(args.max_concurrent_steps)]
    if args.config is not None:
        command += ["--config", str(args.config)]
    for item in args.overrides:
        command += ["--set", item]
    env = {**os.environ, "HIMEMVLN_SERVE_TOKEN": token}
    if args.server_src is not None:  # another checkout's server (a baseline), this client
        env["PYTHONPATH"] = os.pathsep.join([str(args.server_src), env.get("PYTHONPATH", "")])
    log_path = tmp / "server.log"
    with log_path.open("wb") as log:
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if process.poll() is not None:
                raise RuntimeError(
                    f"the server exited ({process.returncode}):\n"
                    f"{log_path.read_text(errors='replace')[-3000:]}"
                )
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{url}/health", timeout=2.0).status_code == 200:
                    break
            if time.monotonic() > deadline:
                raise RuntimeError(f"the server did not answer within {START_TIMEOUT_S:g} s")
            time.sleep(0.5)
        yield url, process.pid
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=30)


def _rss_mb(pid: int, key: str) -> float:
    """``VmRSS`` or ``VmHWM`` (peak) of a process, MiB, from /proc (Linux)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"/proc/{pid}/status has no {key}")


# -- attacks ----------------------------------------------------------------------------------
ATTACK_BODY = 32 * 1024 * 1024
ATTACKERS = 4


def _attack(url: str, pid: int) -> dict[str, Any]:
    """32 MiB bodies with a wrong token (one, then 4 at once): time to the 401, the server's
    RSS growth and /health meanwhile; then how long an idle and a half-sent connection stay
    open."""
    host, port = url.removeprefix("http://").split(":")
    head = (
        f"POST /v1/episodes HTTP/1.1\r\nHost: {host}:{port}\r\nContent-Type: "
        f"application/json\r\nContent-Length: {ATTACK_BODY}\r\nAuthorization: Bearer "
        "wrong\r\n\r\n"
    ).encode()
    request = head + b"[" * ATTACK_BODY
    rss_before = _rss_mb(pid, "VmRSS")
    alone = _wrong_token_requests(url, host, int(port), request, 1)
    together = _wrong_token_requests(url, host, int(port), request, ATTACKERS)
    rss_after = _rss_mb(pid, "VmRSS")
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        idle = pool.submit(_closed_after, host, int(port), b"")
        half = pool.submit(_closed_after, host, int(port), b"POST /v1/epi")
        idle_s, half_s = idle.result(), half.result()
    return {
        "wrong_token_401_ms": alone["slowest_ms"],
        "statuses": alone["statuses"],
        f"wrong_token_401_ms_{ATTACKERS}_at_once": together["slowest_ms"],
        "statuses_at_once": together["statuses"],
        "health_ms_max": max(alone["health_ms_max"], together["health_ms_max"]),
        "rss_growth_mb": round(rss_after - rss_before, 1),
        "idle_closed_after_s": idle_s,
        "half_line_closed_after_s": half_s,
    }


def _wrong_token_requests(
    url: str, host: str, port: int, request: bytes, count: int
) -> dict[str, Any]:
    import httpx

    answers: list[tuple[int, float]] = []

    def attacker() -> None:
        with socket.create_connection((host, port), timeout=60) as sock:
            t0 = time.perf_counter()
            sender = threading.Thread(target=_send_quietly, args=(sock, request))
            sender.start()
            first = sock.recv(64)
            answers.append((int(first.split()[1]) if first else 0, time.perf_counter() - t0))
            sender.join(60)

    threads = [threading.Thread(target=attacker) for _ in range(count)]
    health_ms = [0.0]
    with httpx.Client(base_url=url, timeout=60) as http:
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads):
            t0 = time.perf_counter()
            http.get("/health").raise_for_status()
            health_ms.append((time.perf_counter() - t0) * 1000.0)
        for t in threads:
            t.join(60)
    slowest = max((dt for _, dt in answers), default=float("nan"))
    return {
        "slowest_ms": round(slowest * 1000.0, 1),
        "statuses": sorted(c for c, _ in answers),
        "health_ms_max": round(max(health_ms), 1),
    }


def _send_quietly(sock: socket.socket, data: bytes) -> None:
    with contextlib.suppress(OSError):
        sock.sendall(data)


def _closed_after(host: str, port: int, sent: bytes) -> float | None:
    """Seconds until the server closes a connection that sent ``sent`` (None: not in 60 s)."""
    with socket.create_connection((host, port), timeout=60) as sock:
        t0 = time.perf_counter()
        sock.sendall(sent)
        try:
            while sock.recv(4096):
                pass
        except TimeoutError:
            return None
        except OSError:
            pass
        return round(time.perf_counter() - t0, 2)


# -- episodes ---------------------------------------------------------------------------------
def _panoramas(rgb_size: int, depth_size: int) -> list[Any]:
    from himemvln.perception.synthetic import demo_scene, render_panorama

    scene = demo_scene()
    return [
        render_panorama(scene, (x, z), h, rgb_size=rgb_size, depth_size=depth_size)
        for x, z, h in POSES
    ]


def _episode(url: str, index: int, steps: int, pool: list[Any], token: str) -> EpisodeRun:
    """Episode ``index``: its instruction, then panoramas from the pool (offset by index)."""
    import httpx

    from himemvln.core import Pose
    from himemvln.serve.client import panorama_npz

    run = EpisodeRun()
    instruction = INSTRUCTIONS[index % len(INSTRUCTIONS)]
    try:
        auth = {"Authorization": f"Bearer {token}"}
        with httpx.Client(base_url=url, timeout=REQUEST_TIMEOUT_S, headers=auth) as http:
            created = http.post(
                "/v1/episodes", json={"instruction": instruction, "settings": {"seed": index}}
            )
            if created.status_code != 201:
                run.errors.append(f"create: {created.status_code} {created.text[:200]}")
                return run
            eid = created.json()["episode_id"]
            for k in range(steps):
                x, z, heading = POSES[(index + k) % len(POSES)]
                body = panorama_npz(
                    pool[(index + k) % len(pool)], step=k, pose=Pose((x, 0.0, z), heading)
                )
                t0 = time.perf_counter()
                r = http.post(
                    f"/v1/episodes/{eid}/step",
                    content=body,
                    headers={"Content-Type": "application/x-npz"},
                )
                round_trip_ms = (time.perf_counter() - t0) * 1000.0
                if r.status_code != 200:
                    run.errors.append(f"step {k}: {r.status_code} {r.text[:200]}")
                    break
                reply = r.json()
                t = reply["timings"]
                full = server_timing(r.headers.get("server-timing", "")).get("server")
                if full is not None:
                    run.full_server_ms.append(full)
                run.client_ms.append(round_trip_ms - t["agent_ms"] - t.get("queue_ms", 0.0))
                run.read_ms.append(float(t.get("read_ms", 0.0)))
                run.server_ms.append(float(reply["timings"]["server_ms"]))
                run.agent_ms.append(float(reply["timings"]["agent_ms"]))
                run.decode_ms.append(float(reply["timings"]["decode_ms"]))
                run.queue_ms.append(float(reply["timings"].get("queue_ms", 0.0)))
                run.server_cpu_ms.append(float(reply["timings"].get("server_cpu_ms", 0.0)))
                run.replies.append(_decision(reply))
                if reply["done"]:
                    break
            if not run.replies or not run.replies[-1]["done"]:
                http.delete(f"/v1/episodes/{eid}")
    except httpx.HTTPError as exc:
        run.errors.append(f"{type(exc).__name__}: {exc}")
    return run


def _decision(reply: dict[str, Any]) -> dict[str, Any]:
    """The reply without what depends on timing (the LLM's latency among it)."""
    out = {k: v for k, v in reply.items() if k not in VOLATILE}
    out["decision"] = {k: v for k, v in reply["decision"].items() if k != "llm_latency_s"}
    return out


def server_timing(header: str) -> dict[str, float]:
    """``Server-Timing: read;dur=1.2, server;dur=3.4`` -> {"read": 1.2, "server": 3.4}."""
    out = {}
    for item in header.split(","):
        name, _, params = item.strip().partition(";")
        for param in params.split(";"):
            key, _, value = param.strip().partition("=")
            if key == "dur" and name:
                out[name] = float(value)
    return out


def _same(solo: EpisodeRun, together: EpisodeRun) -> bool:
    return not solo.errors and not together.errors and solo.replies == together.replies


def _percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"p50": float("nan"), "p95": float("nan"), "n": 0}
    ordered = sorted(values)
    p95 = ordered[min(len(ordered) - 1, round(0.95 * (len(ordered) - 1)))]
    return {"p50": round(statistics.median(ordered), 2), "p95": round(p95, 2), "n": len(ordered)}


def _print(f: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    title = (
        f"navigator server, {f['concurrent']} concurrent episodes x {f['steps']} steps "
        f"({f['rgb_size']}/{f['depth_size']} px)"
    )
    if f["server_src"]:
        title += f", server from {f['server_src']}"
    table = Table(title=title, caption="times in ms, p50 / p95")
    for col in ("figure", "value", "target", "ok"):
        table.add_column(col, justify="left" if col == "figure" else "right")

    def row(name: str, value: str, target: str = "", ok: bool | None = None) -> None:
        table.add_row(name, value, target, "" if ok is None else ("yes" if ok else "NO"))

    def pair(p: dict[str, float], digits: int = 1) -> str:
        return "-" if not p["n"] else f"{p['p50']:.{digits}f} / {p['p95']:.{digits}f}"

    goal = f"p95 <= {SERVER_TARGET_MS:g}"
    w, s = f["server_work_ms"], f["server_ms"]
    main = f["target_figure"] == "server_work_ms"
    row(
        "server's own work (Server-Timing)",
        pair(w),
        goal if main else "",
        w["p95"] <= SERVER_TARGET_MS if main else None,
    )
    row(
        "  in the reply (timings.server_ms)",
        pair(s),
        "" if main else goal,
        None if main else s["p95"] <= SERVER_TARGET_MS,
    )
    row("  of which decode", pair(f["decode_ms"]))
    row("  CPU time, to the reply", pair(f["server_cpu_ms"]))
    row("round trip - queue - agent (client)", pair(f["client_overhead_ms"]))
    row("receiving the body (read)", pair(f["read_ms"]))
    row("agent", pair(f["agent_ms"], 0))
    row("queue for a decision slot", pair(f["queue_ms"], 0))
    row("alone: server's own work", pair(f["solo_server_work_ms"]))
    row("alone: in the reply", pair(f["solo_server_ms"]))
    row("alone: agent", pair(f["solo_agent_ms"], 0))
    row("errors", str(f["errors"]), "0", f["errors"] == 0)
    row(
        "replies identical to solo",
        f"{f['identical_to_solo']}/{f['episodes']}",
        f"{f['episodes']}/{f['episodes']}",
        f["identical_to_solo"] == f["episodes"],
    )
    row("RSS after loading MiB", f"{f['rss_after_load_mb']:.0f}")
    row(
        "peak RSS MiB",
        f"{f['peak_rss_mb']:.0f}",
        f"<= {RSS_TARGET_MB:g}",
        f["peak_rss_mb"] <= RSS_TARGET_MB,
    )
    console = Console()
    console.print(table)
    console.print(
        "server's own work: from the end of the body read to the reply handed to the "
        "connection, less the queue and the agent (log write included); the reply's "
        "timings.server_ms stops at the reply built"
    )
    k = f["attack"]
    attack = Table(title="under attack (default timeouts)")
    for col in ("figure", "value", "target", "ok"):
        attack.add_column(col, justify="left" if col == "figure" else "right")

    def check(name: str, value: Any, target: str, ok: bool) -> None:
        attack.add_row(name, str(value), target, "yes" if ok else "NO")

    many = f"wrong_token_401_ms_{ATTACKERS}_at_once"

    def answered(ms: float, statuses: list[int]) -> str:
        same = len(set(statuses)) == 1
        return f"{ms} ({len(statuses)} x {statuses[0]})" if same else f"{ms} {statuses}"

    all_401 = set(k["statuses"]) == set(k["statuses_at_once"]) == {401}
    check(
        "32 MiB, wrong token: 401 ms",
        answered(k["wrong_token_401_ms"], k["statuses"]),
        f"<= {REFUSAL_TARGET_MS:g}",
        all_401 and k["wrong_token_401_ms"] <= REFUSAL_TARGET_MS,
    )
    check(
        f"  {ATTACKERS} at once: slowest ms",
        answered(k[many], k["statuses_at_once"]),
        f"<= {REFUSAL_TARGET_MS:g}",
        all_401 and k[many] <= REFUSAL_TARGET_MS,
    )
    check(
        "  server RSS growth MiB",
        k["rss_growth_mb"],
        f"<= {RSS_GROWTH_MB:g}",
        k["rss_growth_mb"] <= RSS_GROWTH_MB,
    )
    check(
        "  slowest /health ms",
        k["health_ms_max"],
        f"<= {REFUSAL_TARGET_MS:g}",
        k["health_ms_max"] <= REFUSAL_TARGET_MS,
    )
    for name, key in (
        ("idle connection closed s", "idle_closed_after_s"),
        ("half request line closed s", "half_line_closed_after_s"),
    ):
        closed = k[key]
        check(
            name, closed, f"<= {CLOSE_TARGET_S:g}", closed is not None and closed <= CLOSE_TARGET_S
        )
    console.print(attack)
    for message in f["error_messages"]:
        console.print(f"error: {message}")
    load = ", ".join(f"{x:.1f}" for x in f["load_average"])
    console.print(
        f"wall {f['wall_s']:.1f} s for the concurrent phase; load average {load} "
        "(a busy machine reads slower)"
    )
