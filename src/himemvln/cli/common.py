"""Helpers shared by command modules: JSON/table output, a group command's bare call."""

from __future__ import annotations

import argparse

from himemvln.bench.output import print_json

__all__ = ["print_help", "print_json"]


def print_help(parser: argparse.ArgumentParser) -> int:
    """A command group called without its subcommand: its help, and success."""
    parser.print_help()
    return 0
