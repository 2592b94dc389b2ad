"""A top-down picture of a level's floor: what ``himemvln render --topdown`` writes and what the
eval plots draw under a mesh episode's paths.

Pixels are grid cells (row 0 at the smallest z, so with z downwards the image reads as seen from
above with -z up the page): navigable cells shaded by floor height (lighter is higher), floor the
agent's disc cannot stand on (the rim by walls and ledges) grey, no floor dark.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from himemvln.core import Episode
from himemvln.envs.grid import NavigableGrid

if TYPE_CHECKING:
    from himemvln.envs.mesh.env import MeshEnv

NAVIGABLE_LOW = np.array([150, 190, 150], np.float32)  # lowest navigable floor
NAVIGABLE_HIGH = np.array([225, 245, 215], np.float32)  # highest navigable floor
FLOOR_ONLY = np.array([175, 175, 175], np.uint8)  # floor the agent cannot stand on
NO_FLOOR = np.array([45, 45, 50], np.uint8)


def floor_map(grid: NavigableGrid) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """(uint8 RGB [rows, cols, 3], extent (x_min, x_max, z_max, z_min)) of a level; the extent
    is matplotlib ``imshow``'s for axes with z growing downwards."""
    rows, cols = grid.navigable.shape
    image = np.empty((rows, cols, 3), np.uint8)
    image[:] = NO_FLOOR
    heights = grid.heights
    floor = np.isfinite(heights) if heights is not None else grid.navigable
    image[floor] = FLOOR_ONLY
    nav = grid.navigable
    if nav.any():
        if heights is not None:
            h = heights[nav]
            span = float(h.max() - h.min())
            t = (h - h.min()) / span if span > 1e-6 else np.zeros_like(h)
        else:
            t = np.zeros(int(nav.sum()))
        shade = NAVIGABLE_LOW + t[:, None].astype(np.float32) * (NAVIGABLE_HIGH - NAVIGABLE_LOW)
        image[nav] = np.round(shade).astype(np.uint8)
    f = grid.frame
    x0, z0 = f.origin
    extent = (float(x0), float(x0 + cols * f.cell), float(z0 + rows * f.cell), float(z0))
    return image, extent


def episode_floor_map(
    env: MeshEnv, episode: Episode
) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """:func:`floor_map` of the level under an episode's start (its scene loaded by ``env``,
    the up axis told as in ``reset``)."""
    x, y, z = (float(v) for v in episode.start_position)
    scene = env.scene(episode.scene_id, (x, y, z))
    return floor_map(scene.level((x, y, z)))


__all__ = ["episode_floor_map", "floor_map"]
