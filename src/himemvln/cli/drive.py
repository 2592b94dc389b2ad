"""``himemvln drive``: run a house-simulator episode THROUGH the navigator server.

The simulator plays the robot: reset the episode locally, send each panorama to the server,
execute the move it answers in the simulator, report what was executed, until STOP or the
step limit; then score the trajectory. With the server running the same configuration, the
trajectory equals the in-process agent's on that episode and seed (``himemvln eval``): the
end-to-end check of codec, sessions and client. It sends the simulator's semantic ids and
labels with each panorama (``--no-semantics`` leaves them out, as a robot would), and NPZ
with float32 depth so nothing is lost on the way.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from himemvln.eval.config import Setting


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "drive",
        help="run a house-simulator episode through a navigator server, as a robot would",
        description="Drive one episode of the house simulator through 'himemvln serve': the "
        "server decides, the local simulator moves. Prints the episode's metrics.",
    )
    p.add_argument("--server", required=True, help="server URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--house-episode", required=True, metavar="ID", help="episode id")
    p.add_argument("--split", help="built-in split (default house-val)")
    p.add_argument("--episodes", type=Path, help="an R2R-CE episodes file instead of a split")
    p.add_argument("--gt", type=Path, help="its ground truth (*_gt.json.gz)")
    p.add_argument("--scenes-dir", help="house spec folder (default: next to the episodes)")
    p.add_argument("--seed", type=int, help="run seed (the episode's seed derives from it)")
    p.add_argument("--config", type=Path, help="YAML configuration (the env settings are used)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. env.rgb_size=64",
    )
    p.add_argument(
        "--token-env",
        default="HIMEMVLN_SERVE_TOKEN",
        help="environment variable holding the bearer token",
    )
    p.add_argument("--timeout", type=float, default=120.0, help="seconds per request")
    p.add_argument(
        "--form",
        choices=("npz", "images"),
        default="npz",
        help="npz (lossless, default) or images (JPEG + 16-bit PNG, no semantics)",
    )
    p.add_argument(
        "--no-semantics",
        action="store_true",
        help="do not send semantic ids (as a real robot: geometry-only descriptions)",
    )
    p.add_argument("--json", action="store_true", help="print metrics and trajectory as JSON")
    p.set_defaults(func=run)


@dataclass
class DriveResult:
    record: Any  # TrajectoryRecord
    server_episode_id: str
    actions: list[dict[str, Any]] = field(default_factory=list)


def drive_episode(
    client: Any,
    env: Any,
    episode: Any,
    *,
    seed: int,
    form: str = "npz",
    send_semantics: bool = True,
) -> DriveResult:
    """Run ``episode`` in ``env`` with the server deciding; mirrors ``run_episode``."""
    from himemvln.core import FORWARD_STEP, MoveTo

    observation = env.reset(episode, seed=seed)
    episode_id = client.create_episode(
        episode.instruction.text, seed=seed, label=f"drive {episode.episode_id}"
    )
    result = DriveResult(record=None, server_episode_id=episode_id)
    server_done = False
    try:
        while True:
            reply = client.step(
                episode_id,
                observation.panorama,
                pose=observation.pose,
                form=form,
                send_semantics=send_semantics,
            )
            result.actions.append(dict(reply.raw["action"]))
            server_done = reply.done
            step = env.step(reply.action)
            if isinstance(reply.action, MoveTo) and not reply.done:
                client.executed(
                    episode_id, reply.action.angle, step.forward_steps_taken * FORWARD_STEP
                )
            if step.done or reply.done:
                break
            observation = step.observation
    finally:
        if not server_done:
            client.delete(episode_id)
    result.record = env.trajectory()
    return result


def _flag_settings(args: argparse.Namespace) -> list[Setting]:
    """The flags as typed settings (an error names the flag), before --set."""
    from himemvln.eval.config import Setting

    triples = [
        ("run.split", args.split, "--split"),
        ("run.episodes", str(args.episodes) if args.episodes else None, "--episodes"),
        ("run.gt", str(args.gt) if args.gt else None, "--gt"),
        ("env.scenes_dir", args.scenes_dir, "--scenes-dir"),
        ("run.seed", args.seed, "--seed"),
    ]
    return [Setting(k, v, flag) for k, v, flag in triples if v is not None]


def run(args: argparse.Namespace) -> int:
    from himemvln.cli.common import print_json
    from himemvln.errors import ConfigError
    from himemvln.eval.config import load_config
    from himemvln.eval.factory import build_env, resolve_dataset
    from himemvln.eval.metrics import episode_metrics
    from himemvln.eval.runner import episode_seed
    from himemvln.serve.client import NavigatorClient

    config = load_config(args.config, args.overrides, flags=_flag_settings(args))
    if config.env.kind != "house":
        raise ConfigError("himemvln drive runs the house simulator: leave env.kind=house")
    dataset = resolve_dataset(config.run, config.env.scenes_dir)
    by_id = {e.episode_id: e for e in dataset.episodes}
    episode = by_id.get(str(args.house_episode))
    if episode is None:
        some = ", ".join(list(by_id)[:10])
        raise ConfigError(
            f"--house-episode {args.house_episode}: not in {dataset.name} "
            f"({len(by_id)} episodes: {some}, ...)"
        )
    seed = episode_seed(config.run.seed, episode.episode_id)
    env = build_env(config, dataset)
    try:
        with NavigatorClient(args.server, token_env=args.token_env, timeout_s=args.timeout) as c:
            result = drive_episode(
                c, env, episode, seed=seed, form=args.form, send_semantics=not args.no_semantics
            )
    finally:
        env.close()
    gt = dataset.gt[episode.episode_id].locations
    metrics = episode_metrics(result.record, episode, gt, config.run.protocol).as_dict()
    if args.json:
        print_json(
            {
                "episode_id": episode.episode_id,
                "server_episode_id": result.server_episode_id,
                "seed": seed,
                "protocol": config.run.protocol,
                "metrics": metrics,
                "actions": result.actions,
                "trajectory": result.record.to_json(),
            }
        )
        return 0
    _print_table(episode.episode_id, result, metrics, config.run.protocol)
    return 0


def _print_table(
    episode_id: str, result: DriveResult, metrics: dict[str, Any], protocol: str
) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"episode {episode_id} through the server ({protocol})")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, value in metrics.items():
        table.add_row(key, f"{value:.3f}" if isinstance(value, float) else str(value))
    table.add_row("server episode", result.server_episode_id)
    Console().print(table)
