"""Small synthetic scenes for the mesh tests, built from axis-aligned boxes (y up)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh


def box(lo: Sequence[float], hi: Sequence[float],
        colour: Sequence[int] = (180, 180, 180)) -> trimesh.Trimesh:  # fmt: skip
    lo_, hi_ = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi_ - lo_)
    m.apply_translation((lo_ + hi_) / 2)
    m.visual.face_colors = np.tile([*colour, 255], (len(m.faces), 1)).astype(np.uint8)
    return m


def walls_around(x0: float, z0: float, x1: float, z1: float, height: float = 2.6,
                 t: float = 0.1) -> list[trimesh.Trimesh]:  # fmt: skip
    return [
        box((x0 - t, 0, z0 - t), (x1 + t, height, z0)),
        box((x0 - t, 0, z1), (x1 + t, height, z1 + t)),
        box((x0 - t, 0, z0), (x0, height, z1)),
        box((x1, 0, z0), (x1 + t, height, z1)),
    ]  # fmt: skip


def write_glb(meshes: Sequence[trimesh.Trimesh], path: Path) -> Path:
    scene = trimesh.Scene()
    for i, m in enumerate(meshes):
        scene.add_geometry(m, geom_name=f"part{i}", node_name=f"part{i}")
    path.write_bytes(scene.export(file_type="glb"))
    return path


def stairs_scene(rise: float = 0.17, steps: int = 10, run: float = 0.3) -> list[trimesh.Trimesh]:
    """A ground floor (x in [-3, 2]), a straight flight along +x (z in [0, 1.2]) and an upper
    floor (x in [2 + steps * run, 9]) at ``steps * rise``; open space above everything."""
    top = steps * rise
    x_top = 2.0 + steps * run
    parts = [box((-3, -0.1, -1), (2, 0, 2.2))]
    for k in range(1, steps + 1):
        parts.append(box((2 + run * (k - 1), 0, 0), (2 + run * k, rise * k, 1.2)))
    parts.append(box((x_top, top - 0.1, -1), (9, top, 2.2)))
    return parts
