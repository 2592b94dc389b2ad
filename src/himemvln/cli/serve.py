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
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. navigator.kind=llm")  # fmt: skip
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument("--token-env", default="HIMEMVLN_SERVE_TOKEN",
                   help="environment variable holding the bearer token")  # fmt: skip
    p.add_argument("--log-dir", type=Path, default=Path("runs/serve"),
                   help="per-episode JSONL logs (default runs/serve)")  # fmt: skip
    p.add_argument("--idle-timeout", type=float, default=900.0, metavar="S",
                   help="end episodes idle for S seconds (default 900)")  # fmt: skip
    p.add_argument("--max-request-mb", type=float, default=32.0,
                   help="largest request body, MiB (default 32)")  # fmt: skip
    p.add_argument("--max-episodes", type=int, default=8,
                   help="live episodes at once, one agent each (default 8)")  # fmt: skip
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
            max_episodes=args.max_episodes,
            agent=config,
        )
    except ValueError as exc:  # pydantic's ValidationError is a ValueError
        raise ConfigError(f"himemvln serve: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from himemvln.errors import MissingExtraError

    try:
        import uvicorn

        from himemvln.serve.app import create_app
    except ImportError as exc:
        raise MissingExtraError("himemvln serve", "pip install 'himemvln[serve]'") from exc
    settings = settings_from_args(args)
    app = create_app(settings)  # refuses to start without a token off loopback
    log.warning("serving on http://%s:%d (docs at /docs), logs in %s", settings.host,
                settings.port, settings.log_dir)  # fmt: skip
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="warning")
    return 0
