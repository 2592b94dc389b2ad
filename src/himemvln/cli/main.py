"""Entry point of the ``himemvln`` command.

Each subcommand lives in its own module exposing ``register(subparsers)``; that function only
declares arguments and imports nothing heavy (torch, trimesh), so ``himemvln --help`` is fast.
The work runs in the function the module binds with ``parser.set_defaults(func=...)``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from himemvln import __version__
from himemvln.errors import HiMemVLNError

# Order is the order shown by --help.
COMMAND_MODULES: tuple[str, ...] = (
    "himemvln.cli.eval",
    "himemvln.cli.compare",
    "himemvln.cli.analyze",
    "himemvln.cli.view",
    "himemvln.cli.dataset",
    "himemvln.cli.score",
    "himemvln.cli.predictions",
    "himemvln.cli.episodes",
    "himemvln.cli.render",
    "himemvln.cli.calibrate",
    "himemvln.cli.serve",
    "himemvln.cli.drive",
    "himemvln.cli.habitat_sidecar",
    "himemvln.cli.bench",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="himemvln",
        description="HiMemVLN: zero-shot vision-and-language navigation with a hierarchical "
        "memory. Run 'himemvln COMMAND --help' for a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"himemvln {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    # Handler-level filter: file handlers added later (run.log) may lower the logger's level,
    # and the terminal must still show only what -v asked for.
    for handler in logging.getLogger().handlers:
        handler.setLevel(level)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0
    try:
        return int(func(args) or 0)
    except HiMemVLNError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
