"""Maps that tell the truth: rotated footprints, rugs on the floor, wall items on walls,
visible walls, and the markers the legend promises."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402

from himemvln.core import Episode  # noqa: E402
from himemvln.datasets.r2r import load_episodes  # noqa: E402
from himemvln.envs.house.catalogue import CATALOGUE  # noqa: E402
from himemvln.envs.house.env import house_id_of, house_spec_provider  # noqa: E402
from himemvln.envs.house.spec import ObjectSpec  # noqa: E402
from himemvln.eval.plots import (  # noqa: E402
    WALL_COLOUR,
    draw_episode_map,
    house_outline,
    object_corners,
)


def _object(yaw: float, size: tuple[float, float, float] = (2.0, 0.8, 0.5)) -> ObjectSpec:
    return ObjectSpec(1, "sofa", 0, (3.0, 0.0, 4.0), size, yaw, (0.5, 0.5, 0.5))


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, math.pi / 6, -2.0])
def test_corners_span_the_rotated_footprint(yaw: float) -> None:
    obj = _object(yaw)
    xs = [c[0] for c in object_corners(obj)]
    zs = [c[1] for c in object_corners(obj)]
    assert (min(xs), min(zs), max(xs), max(zs)) == pytest.approx(obj.footprint())


def test_a_turned_sofa_is_drawn_turned() -> None:
    # 2.0 m wide, 0.5 m deep, turned 90°: 0.5 m along x, 2.0 m along z (the old map drew 2 x 0.5)
    corners = object_corners(_object(math.pi / 2))
    xs = [c[0] for c in corners]
    zs = [c[1] for c in corners]
    assert max(xs) - min(xs) == pytest.approx(0.5)
    assert max(zs) - min(zs) == pytest.approx(2.0)


def test_front_of_the_corners_is_the_objects_front() -> None:
    obj = _object(0.7)
    (x0, z0), (x1, z1) = object_corners(obj)[:2]  # the side at local -z: the front
    mid = ((x0 + x1) / 2 - obj.position[0], (z0 + z1) / 2 - obj.position[2])
    fx, fz = obj.front()
    assert mid[0] * fx + mid[1] * fz == pytest.approx(obj.size[2] / 2)


@pytest.fixture(scope="module")
def house(mini_split: dict[str, Path]) -> tuple[Episode, object]:
    episode = load_episodes(mini_split["episodes"])[0]
    spec = house_spec_provider(mini_split["houses"])(house_id_of(episode.scene_id))
    return episode, spec


def test_outline_draws_rugs_as_floor_wall_items_on_walls_and_solid_walls(house) -> None:
    _, spec = house
    fig, ax = plt.subplots()
    house_outline(spec)(ax)
    polygons = [p for p in ax.patches if isinstance(p, Polygon)]
    by_kind: dict[str, int] = {}
    for obj in spec.objects:
        kind = CATALOGUE[obj.category].placement
        by_kind[kind] = by_kind.get(kind, 0) + 1
    floor = [p for p in polygons if p.get_zorder() < 1]
    obstacles = [p for p in polygons if p.get_zorder() > 1]
    assert len(floor) == by_kind.get("floor", 0)
    assert all(p.get_edgecolor()[3] == 0 for p in floor)  # a rug has no obstacle outline
    assert len(obstacles) == sum(
        v for k, v in by_kind.items() if k not in ("floor", "wall_mounted")
    )
    wall_items = [line for line in ax.lines if line.get_color() == "tab:orange"]
    assert len(wall_items) == by_kind.get("wall_mounted", 0)
    walls = [r for r in ax.patches if isinstance(r, Rectangle) and r.get_zorder() == 2]
    assert walls and all(r.get_alpha() in (None, 1.0) for r in walls)
    assert matplotlib.colors.to_hex(walls[0].get_facecolor()) == matplotlib.colors.to_hex(
        WALL_COLOUR
    )
    plt.close(fig)


def test_map_legend_names_start_end_goal_success_circle_and_walls(house, tmp_path: Path) -> None:
    episode, spec = house
    line = {
        "positions": [
            list(episode.start_position),
            [episode.start_position[0] + 1.0, 0.0, episode.start_position[2]],
        ],
        "decision_indices": [0, 1],
    }
    captured = {}
    original = plt.Axes.legend

    def spy(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        legend = original(self, *args, **kwargs)
        captured["labels"] = [t.get_text() for t in legend.get_texts()]
        return legend

    plt.Axes.legend = spy
    try:
        frame = draw_episode_map(tmp_path / "map.png", line, episode, None, house_outline(spec))
    finally:
        plt.Axes.legend = original
    labels = captured["labels"]
    for label in ("start", "end", "goal", f"success ({episode.goals[0].radius:g} m)", "wall"):
        assert label in labels
    # the frame puts the start where matplotlib drew it: inside the image
    px = frame.x0_px + frame.sx * episode.start_position[0]
    py = frame.z0_px + frame.sz * episode.start_position[2]
    assert 0 < px < frame.width and 0 < py < frame.height
    assert frame.sz > 0  # z grows down the page (the map is seen from above, -z up)
