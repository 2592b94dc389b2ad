"""``himemvln habitat-sidecar``: the sidecar file to run in habitat-sim's own Python.

The sidecar (``himemvln/envs/habitat/sidecar.py``) needs only Python >= 3.6, numpy and
habitat_sim, so it is copied into the environment habitat-sim lives in (VLN-CE's conda env)
and started there; see docs/habitat.md.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "habitat-sidecar",
        help="print or copy the habitat sidecar (runs in habitat-sim's own Python >= 3.6)",
        description="The habitat sidecar serves habitat-sim to 'himemvln eval --env habitat' "
        "over a Unix socket or loopback TCP. It is one file for Python >= 3.6 with numpy and "
        "habitat_sim only: copy it into the habitat-sim environment, e.g. "
        'cp "$(himemvln habitat-sidecar --print-path)" ~/vlnce/, and start it there with '
        "'python sidecar.py --listen unix:///tmp/habitat.sock' (or let eval start one per "
        "worker with --set env.habitat_python=/path/to/env/bin/python).",
    )
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--print-path", action="store_true", help="print the file's path")
    action.add_argument(
        "--copy-to", metavar="DIR", type=Path, help="copy the file into DIR (as sidecar.py)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from himemvln.envs.habitat.client import SIDECAR_PATH

    if args.print_path:
        print(SIDECAR_PATH)
        return 0
    from himemvln.errors import ConfigError

    target: Path = args.copy_to
    if not target.is_dir():
        raise ConfigError(f"--copy-to {target}: not a folder; create it first")
    dest = target / SIDECAR_PATH.name
    shutil.copyfile(SIDECAR_PATH, dest)
    print(dest)
    return 0
