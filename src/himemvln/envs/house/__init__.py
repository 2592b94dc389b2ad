"""The embedded house world: procedural houses, Embree rendering, navigable space.

- ``generate_house(seed)`` -> :class:`HouseSpec` (``spec.py``; JSON round-trips exactly);
- ``NavGrid(spec)``: occupancy grid, geodesic fields, shortest paths (``navgrid.py``);
- ``build_mesh(spec)`` / ``export_glb(spec, path)`` (``mesh.py``);
- ``house_renderer(mesh, CameraConfig())``: the shared renderer (``envs/raycast.py``) with the
  house's patterns and lighting (``surfaces.py``);
- ``HouseEnv(spec_provider, HouseEnvConfig())``, the ``NavEnv`` adapter, with
  ``house_spec_provider(dir)`` reading ``<dir>/<house_id>.json`` (``env.py``).

The renderer and env load on first use, so importing the package stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

from himemvln.envs.house.generate import generate_house
from himemvln.envs.house.navgrid import GeodesicField, NavGrid, path_length
from himemvln.envs.house.spec import (
    DoorSpec,
    HouseSpec,
    Material,
    ObjectSpec,
    RoomSpec,
    load_spec,
    save_spec,
)

_LAZY = {
    "HouseEnv": "env",
    "HouseEnvConfig": "env",
    "house_spec_provider": "env",
    "HouseMesh": "mesh",
    "build_mesh": "mesh",
    "export_glb": "mesh",
    "load_glb": "mesh",
    "CameraConfig": "surfaces",
    "house_renderer": "surfaces",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "CameraConfig",
    "DoorSpec",
    "GeodesicField",
    "HouseEnv",
    "HouseEnvConfig",
    "HouseMesh",
    "HouseSpec",
    "Material",
    "NavGrid",
    "ObjectSpec",
    "RoomSpec",
    "build_mesh",
    "export_glb",
    "generate_house",
    "house_renderer",
    "house_spec_provider",
    "load_glb",
    "load_spec",
    "path_length",
    "save_spec",
]
