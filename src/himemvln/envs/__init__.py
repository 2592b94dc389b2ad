"""Environments: the ``NavEnv`` protocol and its adapters (house, habitat, mesh), and the
shared pieces they are built from (``raycast``, ``grid``, ``recording``, ``checker``).

Adapters are named by ``"module:builder"`` strings and imported only when built (Gymnasium's
``make``), so a missing simulator never breaks import and choosing one imports no other.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from himemvln.envs.base import NavEnv
from himemvln.errors import UnknownNameError

# kind -> builder(scenes_dir, **options): options are the kind's config fields
ENVIRONMENTS: dict[str, str] = {
    "house": "himemvln.envs.house.env:make_house_env",
    "habitat": "himemvln.envs.habitat.adapter:make_habitat_env",
    "mesh": "himemvln.envs.mesh.env:make_mesh_env",
}


def make_env(kind: str, scenes_dir: str | Path, **options: Any) -> NavEnv:
    """Build a registered environment over ``scenes_dir`` (house specs, or scene meshes)."""
    if kind not in ENVIRONMENTS:
        raise UnknownNameError("environment", kind, sorted(ENVIRONMENTS))
    module_name, _, attr = ENVIRONMENTS[kind].partition(":")
    builder = getattr(importlib.import_module(module_name), attr)
    env: NavEnv = builder(scenes_dir, **options)
    return env


__all__ = ["ENVIRONMENTS", "NavEnv", "make_env"]
