"""Plots people would rather look at than read: a top-down map per episode, metric charts.

Maps are drawn in the floor plane with x to the right and z downwards (as seen from above
with -z, the heading-0 direction, pointing up the page).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from himemvln.agent.records import LocalerState, line_log
from himemvln.core import Episode, GroundTruthPath

log = logging.getLogger(__name__)

OutlineDrawer = Callable[[Any], None]  # draws a scene's outline onto a matplotlib Axes


def _pyplot() -> Any:  # matplotlib.pyplot, imported on first use
    import matplotlib

    matplotlib.use("Agg")  # no display here, and none needed
    import matplotlib.pyplot as plt

    return plt


# Catalogue placements that do not stand on the floor as obstacles (catalogue.py).
FLOOR_PLACEMENTS = frozenset({"floor"})  # rugs: walked over, drawn as part of the floor
WALL_PLACEMENTS = frozenset({"wall_mounted"})  # paintings, mirrors: drawn on their wall
WALL_COLOUR = "0.15"


def object_corners(obj: Any) -> list[tuple[float, float]]:
    """The four floor corners (x, z) of an object's footprint, its yaw applied.

    Local x (width) maps to (cos yaw, -sin yaw) and local z (depth) to (sin yaw, cos yaw),
    so that local -z, the front, is ``ObjectSpec.front()`` (heading convention).
    """
    w, _, d = obj.size
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    x, _, z = obj.position
    return [
        (x + c * u * w / 2 + s * v * d / 2, z - s * u * w / 2 + c * v * d / 2)
        for u, v in ((-1, -1), (1, -1), (1, 1), (-1, 1))
    ]


def house_outline(spec: Any) -> OutlineDrawer:
    """A house as seen from above: room floors (with their kind), solid walls with their door
    gaps, rugs as part of the floor, wall-mounted items on their wall, furniture footprints
    rotated by their yaw."""
    from matplotlib.patches import Polygon, Rectangle

    from himemvln.envs.house.catalogue import CATALOGUE
    from himemvln.envs.house.walls import wall_boxes

    def placement(obj: Any) -> str:
        cls = CATALOGUE.get(obj.category)
        return cls.placement if cls is not None else "wall"

    def draw(ax: Any) -> None:
        for room in spec.rooms:
            x0, z0, x1, z1 = room.bounds
            ax.add_patch(Rectangle((x0, z0), x1 - x0, z1 - z0, facecolor="0.96", lw=0, zorder=0))
            ax.text(
                (x0 + x1) / 2,
                (z0 + z1) / 2,
                room.kind,
                ha="center",
                va="center",
                fontsize=7,
                color="0.45",
                zorder=1,
            )
        for obj in spec.objects:
            kind = placement(obj)
            corners = object_corners(obj)
            if kind in FLOOR_PLACEMENTS:
                ax.add_patch(
                    Polygon(corners, closed=True, facecolor="#efe6d2", edgecolor="none", zorder=0.5)
                )
            elif kind in WALL_PLACEMENTS:
                # the long side of its footprint, a thick stroke on the wall it hangs on
                (ax0, az0), (ax1, az1) = corners[0], corners[1]
                ax.plot(
                    [ax0, ax1],
                    [az0, az1],
                    color="tab:orange",
                    lw=3,
                    zorder=2.5,
                    solid_capstyle="butt",
                )
            else:
                ax.add_patch(
                    Polygon(
                        corners, closed=True, facecolor="0.78", edgecolor="0.5", lw=0.5, zorder=1.5
                    )
                )
        for box in wall_boxes(spec):
            if box.lo[1] > 0.0:
                continue  # a lintel above a doorway: the way through stays open
            x0, z0, x1, z1 = box.footprint()
            ax.add_patch(
                Rectangle((x0, z0), x1 - x0, z1 - z0, facecolor=WALL_COLOUR, lw=0, zorder=2)
            )

    return draw


def image_outline(image: Any, extent: tuple[float, float, float, float]) -> OutlineDrawer:
    """A top-down image (e.g. a mesh scene's navigable floor, envs/mesh/topdown.py) as the
    map's background; ``extent`` is imshow's (x_min, x_max, z_max, z_min)."""

    def draw(ax: Any) -> None:
        ax.imshow(image, extent=extent, origin="upper", interpolation="nearest", zorder=0)

    return draw


@dataclass(frozen=True)
class MapFrame:
    """Where the floor plane lies in a saved map image: pixel = offset + scale * metres.

    ``px = x0_px + sx * x`` and ``py = z0_px + sz * z`` (pixels from the top left), so a
    viewer can put the agent of step k onto the PNG without redrawing it.
    """

    width: int
    height: int
    x0_px: float
    sx: float
    z0_px: float
    sz: float

    def to_json(self) -> dict[str, float]:
        return asdict(self)


def plot_episode(
    path: Path,
    line: Mapping[str, Any],
    episode: Episode,
    gt: GroundTruthPath | None,
    outline: OutlineDrawer | None = None,
    metrics: Mapping[str, float] | None = None,
) -> Path:
    """The agent's path, the gt path, start, end, goal (its success circle), the Localer's
    nodes (size = visits) and revisits."""
    draw_episode_map(path, line, episode, gt, outline, metrics)
    return path


def draw_episode_map(
    path: Path,
    line: Mapping[str, Any],
    episode: Episode,
    gt: GroundTruthPath | None,
    outline: OutlineDrawer | None = None,
    metrics: Mapping[str, float] | None = None,
) -> MapFrame:
    """``plot_episode``, returning where the floor plane lies in the PNG."""
    plt = _pyplot()
    from matplotlib.lines import Line2D

    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
    if outline is not None:
        outline(ax)
    if gt is not None and gt.locations:
        ax.plot(
            [p[0] for p in gt.locations],
            [p[2] for p in gt.locations],
            color="tab:green",
            lw=2,
            alpha=0.7,
            label="ground truth",
            zorder=3,
        )
    positions = line.get("positions") or (line.get("walked") or {}).get("positions") or []
    if positions:
        ax.plot(
            [p[0] for p in positions],
            [p[2] for p in positions],
            color="tab:blue",
            lw=1.6,
            label="agent",
            zorder=3,
        )
        ends = [positions[i] for i in line.get("decision_indices") or [] if i < len(positions)]
        ax.scatter([p[0] for p in ends], [p[2] for p in ends], s=12, color="tab:blue", zorder=3)
    log = line_log(line)
    _plot_localer(ax, log.localer if log is not None else None)
    sx, _, sz = episode.start_position
    ax.scatter([sx], [sz], marker="o", s=80, color="black", zorder=4, label="start")
    if positions:
        ex, _, ez = positions[-1]
        ax.scatter(
            [ex],
            [ez],
            marker="s",
            s=60,
            color="tab:blue",
            edgecolors="white",
            zorder=5,
            label="end",
        )
    if episode.goals:
        gx, _, gz = episode.goal_position
        radius = episode.goals[0].radius
        ax.scatter([gx], [gz], marker="*", s=160, color="tab:red", zorder=4, label="goal")
        ax.add_patch(
            plt.Circle((gx, gz), radius, color="tab:red", fill=False, ls="--", lw=0.8, zorder=4)
        )
    handles, labels = ax.get_legend_handles_labels()
    if episode.goals:
        handles.append(Line2D([], [], color="tab:red", ls="--", lw=0.8))
        labels.append(f"success ({episode.goals[0].radius:g} m)")
    if outline is not None:
        handles.append(Line2D([], [], color=WALL_COLOUR, lw=3))
        labels.append("wall")
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    title = f"episode {episode.episode_id}"
    if metrics is not None:
        title += f" — SR {metrics['SR']:.0f}, NE {metrics['NE']:.2f} m, nDTW {metrics['nDTW']:.2f}"
    if line.get("error"):
        title += " — ERROR"
    ax.set_title(title, fontsize=9)
    ax.legend(handles, labels, loc="best", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    frame = _map_frame(fig, ax)
    plt.close(fig)
    return frame


def _map_frame(fig: Any, ax: Any) -> MapFrame:
    fig.canvas.draw()
    width, height = (int(round(v)) for v in fig.canvas.get_width_height())
    (ax0, ay0), (ax1, ay1) = ax.transData.transform([(0.0, 0.0), (1.0, 1.0)])
    # matplotlib's display y grows upwards; image rows grow downwards
    return MapFrame(
        width, height, float(ax0), float(ax1 - ax0), float(height - ay0), float(ay0 - ay1)
    )


def _plot_localer(ax: Any, localer: LocalerState | None) -> None:
    if localer is None:
        return
    nodes = [n for n in localer.graph_nodes() if n["position"] is not None]
    if not nodes:
        return
    xs = [n["position"][0] for n in nodes]
    zs = [n["position"][2] for n in nodes]
    visits = [n["visit_count"] for n in nodes]
    ax.scatter(
        xs,
        zs,
        s=[30 + 40 * (v - 1) for v in visits],
        facecolors="none",
        edgecolors="tab:purple",
        lw=1.0,
        zorder=3,
        label="Localer nodes",
    )
    revisited = [(x, z) for x, z, v in zip(xs, zs, visits, strict=True) if v > 1]
    if revisited:
        ax.scatter(
            [p[0] for p in revisited],
            [p[1] for p in revisited],
            marker="x",
            s=40,
            color="tab:purple",
            zorder=4,
            label="revisited",
        )


def plot_metric_bars(
    path: Path, runs: Sequence[tuple[str, Mapping[str, float | None]]], keys: Sequence[str]
) -> Path:
    """Grouped bars of metrics (in %) across runs: the paper's ablation figure."""
    plt = _pyplot()
    import numpy as np

    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(keys), 3.6), dpi=110)
    width = 0.8 / max(len(runs), 1)
    x = np.arange(len(keys))
    for i, (name, metrics) in enumerate(runs):
        values = [100 * float(metrics.get(k) or 0.0) for k in keys]
        bars = ax.bar(x + (i - (len(runs) - 1) / 2) * width, values, width, label=name)
        ax.bar_label(bars, fmt="%.1f", fontsize=6)
    ax.set_xticks(x, list(keys))
    ax.set_ylabel("%")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
