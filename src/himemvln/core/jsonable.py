"""JSON for the values the layers write: ``json.dumps(obj, default=json_default)`` turns numpy
scalars and arrays, sets, read-only mappings and paths into JSON, and names what it cannot."""

from __future__ import annotations

from collections.abc import Mapping, Set
from typing import Any


def json_default(obj: Any) -> Any:
    """The JSON-ready form of ``obj``; ``TypeError`` naming the type when there is none."""
    if hasattr(obj, "tolist"):  # numpy scalars and arrays (similarities, generated episodes)
        return obj.tolist()
    if isinstance(obj, Set):
        return list(obj)
    if isinstance(obj, Mapping):  # a MappingProxyType, a frozen label table
        return dict(obj)
    if hasattr(obj, "__fspath__"):
        return obj.__fspath__()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")
