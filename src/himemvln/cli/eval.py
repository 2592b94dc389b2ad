"""``himemvln eval``: run HiMemVLN on a split and print the paper's table."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from himemvln.eval.config import Setting


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "eval",
        help="evaluate HiMemVLN on a split (the main job)",
        description="Run HiMemVLN on R2R-CE-style episodes and write episodes.jsonl, "
        "summary.json, report.md, stats_*.json and plots/ to --out. Rerunning with the same "
        "--out resumes: finished episodes are skipped, errored ones run again. Exit status: 0 "
        "every selected episode finished; 3 some errored (not scored) or the circuit breaker "
        "stopped the run; 2 a usage or configuration error. With no arguments: the embedded "
        "house simulator, depth waypoints, EfficientNet-Lite encoder and heuristic navigator "
        "on house-val.",
    )
    data = p.add_argument_group("episodes")
    data.add_argument(
        "--split", help="built-in split: house-val (default), house-train, house-test"
    )
    data.add_argument("--episodes", type=Path, help="an R2R-CE episodes file instead of a split")
    data.add_argument("--gt", type=Path, help="its ground truth (*_gt.json.gz)")
    data.add_argument("--scenes-dir", help="scene folder (house specs, habitat or mesh scenes)")
    data.add_argument("--limit", type=int, help="run only the first N episodes")
    data.add_argument("--env", choices=("house", "habitat", "mesh"), help="environment")
    agent = p.add_argument_group("agent")
    agent.add_argument("--navigator", choices=("heuristic", "llm"))
    agent.add_argument(
        "--llm-url",
        action="append",
        help="OpenAI-compatible endpoint, e.g. "
        "http://127.0.0.1:8000/v1 (vLLM); give it again for more endpoints "
        "(--executor ray pins each worker to one)",
    )
    agent.add_argument("--model", help="model name the server serves")
    agent.add_argument("--api-key-env", help="environment variable holding the API key")
    agent.add_argument(
        "--vision",
        action="store_true",
        default=None,
        help="send the candidates' view images (a vision model)",
    )
    agent.add_argument("--no-localer", action="store_true", help="ablation: no Localer")
    agent.add_argument("--no-globaler", action="store_true", help="ablation: no Globaler")
    run = p.add_argument_group("run")
    run.add_argument(
        "--protocol",
        choices=("vlnce", "opennav"),
        help="success protocol of the printed table (both are in summary.json)",
    )
    run.add_argument(
        "--workers",
        type=int,
        help="episodes in parallel processes (default 1); "
        "with --executor ray: actors (default: what the cluster offers)",
    )
    run.add_argument(
        "--executor",
        choices=("local", "ray"),
        help="local processes (default) or Ray actors (docs/cluster.md)",
    )
    run.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="Ray cluster to join: 'auto' (the running one) or host:port; "
        "default: start a local Ray instance",
    )
    run.add_argument("--seed", type=int, help="run seed (per-episode seeds derive from it)")
    run.add_argument("--config", type=Path, help="YAML configuration file")
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. env.rgb_size=64",
    )
    run.add_argument("--out", type=Path, help="output folder (default runs/<split>-<navigator>)")
    run.add_argument("--no-plots", action="store_true", help="skip the per-episode maps")
    run.add_argument(
        "--video",
        action="store_true",
        help="one MP4 per episode in videos/ (needs the 'video' extra)",
    )
    run.add_argument(
        "--max-consecutive-errors",
        type=int,
        metavar="N",
        help="circuit breaker: stop after N errored episodes in a row, the rest "
        "left pending (default 3; 0 never stops)",
    )
    run.add_argument(
        "--no-retry-errors",
        action="store_true",
        help="on a rerun, keep the errored episodes as they are instead of running them again",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_eval)


def flag_settings(args: argparse.Namespace) -> list[Setting]:
    """The flags as typed settings, applied after --config and before --set (an error
    names the flag)."""
    from himemvln.eval.config import Setting

    pairs: list[tuple[str, Any]] = [
        ("run.split", args.split),
        ("run.episodes", str(args.episodes) if args.episodes else None),
        ("run.gt", str(args.gt) if args.gt else None),
        ("run.limit", args.limit),
        ("run.workers", args.workers if args.executor != "ray" else None),
        ("executor.workers", args.workers if args.executor == "ray" else None),
        ("executor.kind", args.executor),
        ("executor.ray_address", args.ray_address),
        ("run.seed", args.seed),
        ("run.protocol", args.protocol),
        ("run.max_consecutive_errors", args.max_consecutive_errors),
        ("run.retry_errors", False if args.no_retry_errors else None),
        ("env.kind", args.env),
        ("env.scenes_dir", args.scenes_dir),
        ("navigator.kind", args.navigator),
        ("navigator.url", _urls(args.llm_url)),
        ("navigator.model", args.model),
        ("navigator.api_key_env", args.api_key_env),
        ("navigator.vision", args.vision),
        ("localer.enabled", False if args.no_localer else None),
        ("globaler.enabled", False if args.no_globaler else None),
    ]
    return [
        Setting(k, v, _FLAGS.get(k, "--" + k.split(".")[-1].replace("_", "-")))
        for k, v in pairs
        if v is not None
    ]


# Keys whose flag is not --<key> (the rest are named after their key).
_FLAGS = {
    "run.retry_errors": "--no-retry-errors",
    "env.kind": "--env",
    "navigator.kind": "--navigator",
    "localer.enabled": "--no-localer",
    "globaler.enabled": "--no-globaler",
    "executor.kind": "--executor",
    "executor.workers": "--workers",
    "navigator.url": "--llm-url",
}


def _urls(urls: list[str] | None) -> str | list[str] | None:
    """One --llm-url as itself, several as a list (the config's form)."""
    if not urls:
        return None
    return urls[0] if len(urls) == 1 else list(urls)


def run_eval(args: argparse.Namespace) -> int:
    from himemvln.cli.eval_progress import EvalProgress
    from himemvln.eval.config import load_config
    from himemvln.eval.pipeline import evaluate

    config = load_config(args.config, args.overrides, flags=flag_settings(args))
    out = args.out or default_out_dir(config)
    progress = EvalProgress(enabled=not args.quiet)
    with progress:
        outcome = evaluate(
            config,
            out,
            on_start=progress.start,
            on_result=progress.update,
            plots=not args.no_plots,
            video=args.video,
        )
    progress.print_result(outcome)
    return EXIT_OK if outcome.complete else EXIT_INCOMPLETE


# Exit codes (README "Exit codes"): 2 is a usage or configuration error (cli.main).
EXIT_OK = 0  # every selected episode finished
EXIT_INCOMPLETE = 3  # some episodes errored, or the circuit breaker stopped the run


def default_out_dir(config: Any) -> Path:
    name = config.run.split if config.run.episodes is None else Path(config.run.episodes).name
    name = name.split(".")[0]
    suffix = config.navigator.kind
    if not config.localer.enabled:
        suffix += "-nolocaler"
    if not config.globaler.enabled:
        suffix += "-noglobaler"
    return Path("runs") / f"{name}-{suffix}"
