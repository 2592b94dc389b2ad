"""``himemvln serve``: the navigator server a robot streams RGB-D panoramas to."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "serve",
        help="run the navigator server (FastAPI; needs the [serve] extra)",
        description="Serve HiMemVLN over HTTP: POST a 12-view RGB-D panorama, get the waypoint "
        "to move to or STOP (OpenAPI at /docs). The agent is the one 'himemvln eval' runs with "
        "the same --config/--set. Beyond 127.0.0.1 a bearer token is required: set "
        "$HIMEMVLN_SERVE_TOKEN (or the variable --token-env names).",
    )
    p.add_argument("--config", type=Path, help="YAML configuration of the agent (as for eval)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. navigator.kind=llm",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument(
        "--token-env",
        default="HIMEMVLN_SERVE_TOKEN",
        help="environment variable holding the bearer token",
    )
    p.add_argument(
        "--log-dir",
        type=Path,
        default=Path("runs/serve"),
        help="per-episode JSONL logs (default runs/serve)",
    )
    p.add_argument(
        "--idle-timeout",
        type=float,
        default=900.0,
        metavar="S",
        help="end episodes idle for S seconds (default 900)",
    )
    p.add_argument(
        "--max-request-mb", type=float, default=32.0, help="largest request body, MiB (default 32)"
    )
    p.add_argument(
        "--max-json-kb",
        type=float,
        default=64.0,
        help="largest JSON body (create, executed), KiB (default 64)",
    )
    p.add_argument(
        "--max-part-mb",
        type=float,
        default=16.0,
        help="largest multipart part (an image or the NPZ), MiB (default 16)",
    )
    p.add_argument(
        "--max-meta-mb",
        type=float,
        default=2.0,
        help="largest step metadata (pose, step, labels), MiB (default 2)",
    )
    p.add_argument(
        "--max-episodes",
        type=int,
        default=8,
        help="live episodes at once; they share one set of models (default 8)",
    )
    p.add_argument(
        "--header-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="close a connection whose request line and headers take over S s (default 10)",
    )
    p.add_argument(
        "--body-timeout",
        type=float,
        default=15.0,
        metavar="S",
        help="answer 408 when a request body pauses over S s (default 15)",
    )
    p.add_argument(
        "--keep-alive-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="close an idle keep-alive connection after S s (default 5)",
    )
    p.add_argument(
        "--max-connections",
        type=int,
        default=64,
        help="open connections at once; more get 503 (default 64)",
    )
    p.add_argument(
        "--max-concurrent-steps",
        type=int,
        metavar="N",
        help="agents deciding at once, other steps queue (default: CPU cores)",
    )
    p.add_argument(
        "--allow-host",
        dest="allowed_hosts",
        action="append",
        metavar="NAME",
        help="a Host header value to accept (repeatable; default: loopback names "
        "without a token, any with one)",
    )
    p.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace) -> Any:
    from himemvln.errors import ConfigError
    from himemvln.eval.config import load_config
    from himemvln.serve.settings import MIB, ServeSettings

    config = load_config(args.config, list(args.overrides))
    try:
        return ServeSettings(
            host=args.host,
            port=args.port,
            token_env=args.token_env,
            log_dir=args.log_dir,
            idle_timeout_s=args.idle_timeout,
            max_request_bytes=int(args.max_request_mb * MIB),
            max_json_bytes=int(args.max_json_kb * 1024),
            max_part_bytes=int(args.max_part_mb * MIB),
            max_meta_bytes=int(args.max_meta_mb * MIB),
            max_episodes=args.max_episodes,
            header_timeout_s=args.header_timeout,
            body_timeout_s=args.body_timeout,
            keep_alive_timeout_s=args.keep_alive_timeout,
            max_connections=args.max_connections,
            max_concurrent_steps=args.max_concurrent_steps,
            allowed_hosts=tuple(args.allowed_hosts) if args.allowed_hosts else None,
            agent=config,
        )
    except ValueError as exc:  # pydantic's ValidationError is a ValueError
        raise ConfigError(f"himemvln serve: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from himemvln.errors import MissingExtraError

    try:
        import uvicorn

        from himemvln.serve.app import create_app
        from himemvln.serve.server import uvicorn_config
    except ImportError as exc:
        raise MissingExtraError("himemvln serve", "pip install 'himemvln[serve]'") from exc
    settings = settings_from_args(args)
    app = create_app(settings)  # refuses to start without a token off loopback
    log.warning(
        "serving on http://%s:%d (docs at /docs), logs in %s",
        settings.host,
        settings.port,
        settings.log_dir,
    )
    uvicorn.Server(uvicorn_config(app, settings)).run()
    return 0
