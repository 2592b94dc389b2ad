"""Small synthetic scenes for the mesh tests, built from axis-aligned boxes (y up)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh


def box(
    lo: Sequence[float], hi: Sequence[float], colour: Sequence[int] = (180, 180, 180)
) -> trimesh.Trimesh:
    lo_, hi_ = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi_ - lo_)
    m.apply_translation((lo_ + hi_) / 2)
    m.visual.face_colors = np.tile([*colour, 255], (len(m.faces), 1)).astype(np.uint8)
    return m


def walls_around(
    x0: float, z0: float, x1: float, z1: float, height: float = 2.6, t: float = 0.1
) -> list[trimesh.Trimesh]:
    return [
        box((x0 - t, 0, z0 - t), (x1 + t, height, z0)),
        box((x0 - t, 0, z1), (x1 + t, height, z1 + t)),
        box((x0 - t, 0, z0), (x0, height, z1)),
        box((x1, 0, z0), (x1 + t, height, z1)),
    ]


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


def open_sided_room(backdrop: bool = True) -> list[trimesh.Trimesh]:
    """A 6 x 4 m floor (x in [0, 6], z in [0, 4]) with walls on three sides and a table; the
    z = 4 side is open: the floor ends there over nothing. ``backdrop``: a low wall 12 m past
    the edge (beyond the 10 m depth range), as the far side of a scan shows through an opening."""
    parts = [
        box((0, -0.1, 0), (6, 0, 4)),
        box((-0.1, 0, -0.1), (6.1, 2.6, 0)),
        box((-0.1, 0, 0), (0, 2.6, 4)),
        box((6, 0, 0), (6.1, 2.6, 4)),
        box((2.5, 0, 1.5), (3.5, 0.75, 2.2)),
    ]
    if backdrop:
        parts.append(box((-3, 0, 16), (9, 1.0, 16.2)))
    return parts


def platform_room(drop: float = 0.3) -> list[trimesh.Trimesh]:
    """A walled 8 x 6 m room (x in [0, 8], z in [0, 6]) whose half x < 4 is a platform
    ``drop`` above the other half, with no steps: from the platform the lower floor is seen
    (depth returns) but is not the start's level, a step down the agent cannot take."""
    parts = [box((0, -0.1, 0), (4, 0, 6)), box((4, -drop - 0.1, 0), (8, -drop, 6))]
    t, top = 0.1, 2.6
    parts += [
        box((-t, -drop, -t), (8 + t, top, 0)),
        box((-t, -drop, 6), (8 + t, top, 6 + t)),
        box((-t, -drop, 0), (0, top, 6)),
        box((8, -drop, 0), (8 + t, top, 6)),
    ]
    return parts


def two_storey_house(
    rise: float = 0.17, steps: int = 18, run: float = 0.28
) -> list[trimesh.Trimesh]:
    """Two storeys joined by a straight flight. Ground storey: x in [0, X], z in [0, 4], walled,
    with X = steps * run; the flight climbs along +x in z in [3, 4] from x = 0 to X. Upper
    storey at ``steps * rise``: a wing x in [X, X + 5] (over nothing) and a balcony x in [0, X],
    z in [0, 1.5] right above the ground floor."""
    top = steps * rise
    x_end = steps * run
    slab = top - 0.1
    parts = [box((0, -0.1, 0), (x_end, 0, 4))]
    for k in range(1, steps + 1):
        parts.append(box((run * (k - 1), 0, 3), (run * k, rise * k, 4)))
    parts += walls_around(0, 0, x_end, 4, height=slab)
    parts.append(box((x_end, slab, 0), (x_end + 5, top, 4)))  # the wing
    parts.append(box((0, slab, 0), (x_end, top, 1.5)))  # the balcony over the ground floor
    return parts


def uv_room(image: np.ndarray | None = None) -> trimesh.Trimesh:
    """A closed room (4 x 4 x 2.6 m, a table) as one mesh with per-vertex UVs and, with
    ``image``, that texture (without one, written as PLY, trimesh makes up a 2 x 2 grey)."""
    parts = [
        box((-2, -0.1, -2), (2, 0, 2)),
        *walls_around(-2, -2, 2, 2),
        box((-2, 2.6, -2), (2, 2.7, 2)),
        box((-0.5, 0, -0.5), (0.5, 0.75, 0.5)),
    ]
    mesh = trimesh.util.concatenate(parts)
    v = np.asarray(mesh.vertices)
    uv = np.stack([(v[:, 0] + v[:, 1]) / 2.0, (v[:, 2] + v[:, 1]) / 2.0], axis=1)
    if image is None:
        mesh.visual = trimesh.visual.TextureVisuals(uv=uv)
    else:
        from PIL import Image

        mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(image))
    return mesh
