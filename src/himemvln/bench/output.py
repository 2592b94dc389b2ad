"""Printing a benchmark's figures as JSON (the ``--json`` of every ``himemvln bench``); the CLI
reuses it, so bench never imports the CLI."""

from __future__ import annotations

import json
import sys
from typing import Any


def print_json(obj: Any) -> None:
    try:
        json.dump(obj, sys.stdout, indent=2, sort_keys=False, default=str)
        sys.stdout.write("\n")
        sys.stdout.flush()
    except BrokenPipeError:  # `himemvln ... --json | head` closed the pipe: not an error
        sys.stdout = None  # stop the interpreter's final flush
