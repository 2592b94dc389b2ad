"""Helpers shared by command modules: JSON/table output."""

from __future__ import annotations

from himemvln.bench.output import print_json

__all__ = ["print_json"]
