"""Scene meshes without habitat-sim: Matterport3D, HM3D and Replica ``.glb``/``.ply``/``.obj``.

``make_mesh_env(path)`` gives a ``NavEnv`` over a mesh file or a folder of scenes: rendered by
the shared Embree renderer (textures included), navigable space found from the mesh (floor
heights by downward rays, stairs by connected steps), labels from the scene's annotation files.
"""

from __future__ import annotations

from himemvln.envs.mesh.env import MeshEnv, MeshEnvConfig, make_mesh_env, resolve_scene_file
from himemvln.envs.mesh.floors import FloorSettings, floor_layers, level_grid
from himemvln.envs.mesh.loader import load_surface_mesh

__all__ = [
    "FloorSettings",
    "MeshEnv",
    "MeshEnvConfig",
    "floor_layers",
    "level_grid",
    "load_surface_mesh",
    "make_mesh_env",
    "resolve_scene_file",
]
