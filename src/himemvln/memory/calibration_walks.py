"""The poses of the Localer's calibration walks (``himemvln calibrate-localer``).

For each episode: its gt path, sampled every ``spacing`` metres facing the way it goes, and a
wandering path (a random walk on the navigable area from the start that sometimes heads back,
which is how agents revisit). Which moves are free is the caller's ``free(a, b)`` (the house
grid's), so this module needs no simulator; rendering the poses is ``eval.localer_walks``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from himemvln.core import Episode

Pose2 = tuple[float, float, float]  # x, z, heading
FreeMove = Callable[[tuple[float, float], tuple[float, float]], bool]


def gt_poses(locations: Sequence[Sequence[float]], spacing: float) -> list[Pose2]:
    """Poses every ``spacing`` metres of path length, each facing the next one."""
    pts = [(float(p[0]), float(p[2])) for p in locations]
    if not pts:
        return []
    kept = [pts[0]]
    run = 0.0
    for a, b in zip(pts, pts[1:], strict=False):
        run += math.dist(a, b)
        if run >= spacing - 1e-6:
            kept.append(b)
            run = 0.0
    if kept[-1] != pts[-1] and math.dist(kept[-1], pts[-1]) > 0.25:
        kept.append(pts[-1])
    poses: list[Pose2] = []
    heading = 0.0
    for i, (x, z) in enumerate(kept):
        if i + 1 < len(kept):
            nx, nz = kept[i + 1]
            heading = math.atan2(-(nx - x), -(nz - z))  # heading_towards(dx, dz)
        poses.append((x, z, heading))
    return poses


def _moves(
    free: FreeMove,
    x: float,
    z: float,
    h: float,
    sectors: Sequence[int],
) -> list[tuple[float, float, float]]:
    out = []
    for k in sectors:
        nh = h + k * math.pi / 6
        for d in (1.0, 1.5, 2.0):
            nx, nz = x - d * math.sin(nh), z - d * math.cos(nh)
            if free((x, z), (nx, nz)):
                out.append((nx, nz, nh))
    return out


FORWARD_SECTORS = (0, 1, 2, 3, 9, 10, 11)  # -90..+90 deg: where waypoint candidates mostly are


def wander_poses(
    free: FreeMove,
    start: Pose2,
    steps: int,
    rng: np.random.Generator,
    back_prob: float,
    mode: str = "agent",
) -> list[Pose2]:
    """A random walk of ``steps`` moves of 1.0 / 1.5 / 2.0 m where ``free`` says a straight
    move is possible.

    ``agent`` (default), shaped like a VLN agent that forgets: with ``back_prob`` it walks back
    to the previous position (and faces the other way: the A-B-A-B oscillation the Localer must
    catch), otherwise a move within +-90 deg of its heading (all around when boxed in).
    ``uniform``: any of the 12 directions, and with ``back_prob`` the one nearest straight back.
    """
    x, z, h = start
    poses = [start]
    prev: tuple[float, float] | None = None
    for _ in range(steps):
        back = rng.random() < back_prob
        if mode == "agent" and back and prev is not None and free((x, z), prev):
            nh = math.atan2(-(prev[0] - x), -(prev[1] - z))
            prev, (x, z, h) = (x, z), (prev[0], prev[1], nh)
        else:
            sectors = FORWARD_SECTORS if mode == "agent" else range(12)
            options = _moves(free, x, z, h, sectors) or _moves(free, x, z, h, range(12))
            if not options:
                h += math.pi  # boxed in: turn around where it stands
            else:
                if mode != "agent" and back:
                    pick = min(
                        options,
                        key=lambda o: (-abs(math.remainder(o[2] - h, 2 * math.pi)), rng.random()),
                    )
                else:
                    pick = options[int(rng.integers(len(options)))]
                prev, (x, z, h) = (x, z), pick
        poses.append((x, z, math.remainder(h, 2 * math.pi)))
    return poses


def round_robin(episodes: Sequence[Episode], limit: int) -> list[Episode]:
    """Episodes interleaved over scenes (first of each house, then second, ...)."""
    by_scene: dict[str, list[Episode]] = {}
    for ep in episodes:
        by_scene.setdefault(ep.scene_id, []).append(ep)
    out: list[Episode] = []
    queues = list(by_scene.values())
    while len(out) < limit and any(queues):
        for q in queues:
            if q and len(out) < limit:
                out.append(q.pop(0))
    return out
