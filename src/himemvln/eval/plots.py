"""Plots people would rather look at than read: a top-down map per episode, metric charts.

Maps are drawn in the floor plane with x to the right and z downwards (as seen from above
with -z, the heading-0 direction, pointing up the page).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from himemvln.agent.records import LocalerState, line_log
from himemvln.core import Episode, GroundTruthPath

log = logging.getLogger(__name__)

OutlineDrawer = Callable[[Any], None]  # draws a scene's outline onto a matplotlib Axes


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")  # no display here, and none needed
    import matplotlib.pyplot as plt

    return plt


def house_outline(spec: Any) -> OutlineDrawer:
    """Rooms (with their kind), doorways and furniture footprints of a house spec."""
    from matplotlib.patches import Rectangle

    def draw(ax: Any) -> None:
        for room in spec.rooms:
            x0, z0, x1, z1 = room.bounds
            ax.add_patch(Rectangle((x0, z0), x1 - x0, z1 - z0, fill=True, alpha=0.08,
                                   edgecolor="0.35", facecolor="0.6", lw=1.2))  # fmt: skip
            ax.text((x0 + x1) / 2, (z0 + z1) / 2, room.kind, ha="center", va="center",
                    fontsize=7, color="0.35")  # fmt: skip
        for obj in spec.objects:
            w, _, d = obj.size
            ax.add_patch(Rectangle((obj.position[0] - w / 2, obj.position[2] - d / 2), w, d,
                                   facecolor="0.8", edgecolor="0.6", lw=0.5))  # fmt: skip
        for door in spec.doors:
            a, b = door.span
            c = door.wall_coordinate
            xs, zs = ((a, b), (c, c)) if door.axis == "x" else ((c, c), (a, b))
            ax.plot(xs, zs, color="white", lw=3, solid_capstyle="butt")

    return draw


def plot_episode(
    path: Path,
    line: Mapping[str, Any],
    episode: Episode,
    gt: GroundTruthPath | None,
    outline: OutlineDrawer | None = None,
    metrics: Mapping[str, float] | None = None,
) -> Path:
    """The agent's path, the gt path, start, goal (3 m success circle), the Localer's nodes
    (size = visits) and revisits."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
    if outline is not None:
        outline(ax)
    if gt is not None and gt.locations:
        ax.plot([p[0] for p in gt.locations], [p[2] for p in gt.locations], color="tab:green",
                lw=2, alpha=0.7, label="ground truth")  # fmt: skip
    positions = line.get("positions") or []
    if positions:
        ax.plot([p[0] for p in positions], [p[2] for p in positions], color="tab:blue", lw=1.6,
                label="agent")  # fmt: skip
        ends = [positions[i] for i in line.get("decision_indices") or [] if i < len(positions)]
        ax.scatter([p[0] for p in ends], [p[2] for p in ends], s=12, color="tab:blue", zorder=3)
    log = line_log(line)
    _plot_localer(ax, log.localer if log is not None else None)
    sx, _, sz = episode.start_position
    gx, _, gz = episode.goal_position
    ax.scatter([sx], [sz], marker="o", s=80, color="black", zorder=4, label="start")
    ax.scatter([gx], [gz], marker="*", s=160, color="tab:red", zorder=4, label="goal")
    ax.add_patch(plt.Circle((gx, gz), episode.goals[0].radius, color="tab:red", fill=False,
                            ls="--", lw=0.8))  # fmt: skip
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
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _plot_localer(ax: Any, localer: LocalerState | None) -> None:
    if localer is None:
        return
    nodes = [n for n in localer.graph_nodes() if n["position"] is not None]
    if not nodes:
        return
    xs = [n["position"][0] for n in nodes]
    zs = [n["position"][2] for n in nodes]
    visits = [n["visit_count"] for n in nodes]
    ax.scatter(xs, zs, s=[30 + 40 * (v - 1) for v in visits], facecolors="none",
               edgecolors="tab:purple", lw=1.0, zorder=3, label="Localer nodes")  # fmt: skip
    revisited = [(x, z) for x, z, v in zip(xs, zs, visits, strict=True) if v > 1]
    if revisited:
        ax.scatter([p[0] for p in revisited], [p[1] for p in revisited], marker="x", s=40,
                   color="tab:purple", zorder=4, label="revisited")  # fmt: skip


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
