"""The test that holds the mesh env honest: a house exported to .glb and loaded as a mesh must
agree with the house world on navigable area, episode geodesics and rendered depth."""

from __future__ import annotations

import numpy as np
import pytest

from himemvln.core import MoveTo, Stop
from himemvln.datasets.house_episodes import house_episodes
from himemvln.envs.checker import check_env
from himemvln.envs.house.env import HouseEnv, HouseEnvConfig
from himemvln.envs.house.generate import generate_house
from himemvln.envs.house.mesh import export_glb
from himemvln.envs.house.navgrid import NavGrid
from himemvln.envs.mesh import MeshEnv, MeshEnvConfig

SIZE = {"rgb_size": 24, "depth_size": 32}
RADIUS = 0.18  # the house world's agent


@pytest.fixture(scope="module")
def house(tmp_path_factory):
    spec = generate_house(3)
    path = export_glb(spec, tmp_path_factory.mktemp("scene") / f"{spec.house_id}.glb")
    episodes = [g.episode for g in house_episodes(spec, 5)]
    assert episodes, "the house gave no episodes"
    return spec, path, episodes


@pytest.fixture(scope="module")
def envs(house):
    spec, path, _ = house
    he = HouseEnv({spec.house_id: spec}, HouseEnvConfig(**SIZE))
    me = MeshEnv(path, MeshEnvConfig(agent_radius=RADIUS, **SIZE))
    yield he, me
    he.close()
    me.close()


def test_navigable_area_matches_the_house_grid(house, envs):
    spec, _, episodes = house
    _, me = envs
    me.reset(episodes[0])
    grid = me.grid
    assert grid is not None
    ref = NavGrid(spec, agent_radius=RADIUS)
    ref_main = ref.labels == ref.main_component
    xs, zs = ref.frame.centres()
    mine = np.array([grid.is_navigable(p) for p in zip(xs.ravel(), zs.ravel(), strict=True)])
    mine = mine.reshape(xs.shape)
    iou = (mine & ref_main).sum() / (mine | ref_main).sum()
    assert iou > 0.9
    assert grid.navigable_area() == pytest.approx(ref.navigable_area(), rel=0.05)


def test_episode_geodesics_agree_within_five_percent(house, envs):
    _, _, episodes = house
    he, me = envs
    for ep in episodes:
        he.reset(ep)
        me.reset(ep)
        d_house = he.trajectory().geodesic_distances[0]
        d_mesh = me.trajectory().geodesic_distances[0]
        assert d_mesh == pytest.approx(d_house, rel=0.05), ep.episode_id


def test_rendered_depth_and_ids_agree(house, envs):
    _, _, episodes = house
    he, me = envs
    for ep in episodes[:3]:
        a = he.reset(ep).panorama
        b = me.reset(ep).panorama
        both = (a.depth > 0) & (b.depth > 0)
        assert both.mean() > 0.9
        assert float(np.median(np.abs(a.depth - b.depth)[both])) < 0.02
        assert a.semantic is not None and b.semantic is not None
        assert (a.semantic == b.semantic).mean() > 0.98
        # the ids mean the same things
        for i in np.unique(b.semantic[b.semantic > 0])[:20]:
            assert b.labels[int(i)] == a.labels[int(i)]


def test_walking_the_same_moves_ends_close(house, envs):
    _, _, episodes = house
    he, me = envs
    ep = episodes[1]
    he.reset(ep)
    me.reset(ep)
    for a in (MoveTo(0.3, 1.0), MoveTo(1.2, 1.5), MoveTo(5.5, 2.0), Stop()):
        he.step(a)
        me.step(a)
    p1, p2 = he.trajectory().positions[-1], me.trajectory().positions[-1]
    assert np.hypot(p1[0] - p2[0], p1[2] - p2[2]) < 0.3


def test_mesh_env_passes_check_env(house, envs):
    _, _, episodes = house
    _, me = envs
    check_env(me, episodes[2])
