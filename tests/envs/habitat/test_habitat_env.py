"""HabitatEnv in-process over the strict habitat-sim double, for every API version."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
from habitat_double import VERSIONS, X1, Z0, habitat_sim_double, make_episode

from himemvln.core import MoveTo, Stop
from himemvln.envs.base import NavEnv, NavigabilityQuery
from himemvln.envs.checker import check_env
from himemvln.envs.habitat import HabitatEnv, LocalBackend, make_habitat_env, resolve_scene
from himemvln.envs.habitat.sensors import RigConfig
from himemvln.errors import EnvError, MissingExtraError

HAS_HABITAT = importlib.util.find_spec("habitat_sim") is not None


def _env(rig, scenes_dir, version="0.3.4", **kw) -> tuple[HabitatEnv, object]:
    hs = habitat_sim_double(version)
    return HabitatEnv(scenes_dir, backend=LocalBackend(hs), rig=rig, **kw), hs


@pytest.mark.parametrize("version", VERSIONS)
def test_check_env_passes_for_every_version(small_rig, scenes_dir, version):
    env, _ = _env(small_rig, scenes_dir, version)
    assert isinstance(env, NavEnv)
    check_env(env, make_episode())
    env.close()


def test_reset_places_the_agent_and_renders_the_panorama(small_rig, scenes_dir):
    env, hs = _env(small_rig, scenes_dir)
    obs = env.reset(make_episode(start=(1.0, 0.0, 0.5), heading=0.4), seed=3)
    assert env.backend.session.sim.seeds == [3]
    assert obs.pose.position == (1.0, 0.0, 0.5)
    assert obs.pose.heading == pytest.approx(0.4) and obs.step == 0
    assert obs.instruction == "walk to the kitchen"
    pano = obs.panorama
    assert pano.rgb.shape == (12, 8, 8, 3) and pano.depth.shape == (12, 6, 6)
    assert pano.semantic is not None and pano.semantic.dtype == np.int32
    # the sensors follow the body: set_state always got sensor_states = {}
    assert all(cleared for what, cleared in hs.log if what == "set_state")
    traj = env.trajectory()
    assert traj.positions == ((1.0, 0.0, 0.5),)
    assert traj.geodesic_distances == pytest.approx((math.hypot(2.0, 0.5),))


def test_view_k_looks_k_times_thirty_degrees_to_the_left(scenes_dir):
    """In a room the depth of view k at heading h equals view 0's at heading h + k*30deg."""
    rig = RigConfig(rgb_size=8, depth_size=16)
    env, _ = _env(rig, scenes_dir)
    start = (0.5, 0.0, 0.3)
    pano = env.reset(make_episode(start=start, heading=0.2)).panorama
    for k in (1, 3, 9):
        turned = env.reset(make_episode(start=start, heading=0.2 + k * math.pi / 6)).panorama
        np.testing.assert_allclose(turned.depth[0], pano.depth[k], rtol=1e-5)
    # view 3 (left of a -z heading) sees the -x wall (x = -2.1) at about 2.6 m
    pano0 = env.reset(make_episode(start=start, heading=0.0)).panorama
    assert float(pano0.depth[3][8, 8]) == pytest.approx(2.6, abs=0.05)


def test_moves_record_every_sub_step_and_stop_ends_the_episode(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir)
    env.reset(make_episode(heading=-math.pi / 2), seed=0)  # facing +x, the goal at x = 3
    r1 = env.step(MoveTo(0.0, 1.0))
    assert not r1.done and r1.forward_steps_taken == 4 and not r1.collided
    assert r1.observation.step == 1
    r2 = env.step(MoveTo(math.pi / 2, 0.74))  # turn left: now facing -z; floor(0.74/0.25) = 2
    assert r2.observation.pose.heading == pytest.approx(0.0) and r2.forward_steps_taken == 2
    r3 = env.step(Stop())
    assert r3.stopped and not r3.truncated
    traj = env.trajectory()
    assert len(traj.positions) == 1 + 4 + 2
    assert traj.decision_indices == (0, 4, 6, 6)
    assert traj.steps == 3 and traj.stopped
    np.testing.assert_allclose(traj.positions[-1], (1.0, 0.0, -0.5), atol=1e-6)
    np.testing.assert_allclose(traj.geodesic_distances[1:5], [2.75, 2.5, 2.25, 2.0], atol=1e-6)
    with pytest.raises(EnvError, match="reset"):
        env.step(Stop())


def test_the_decision_step_limit_truncates(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir, max_decision_steps=2)
    env.reset(make_episode(), seed=0)
    assert not env.step(MoveTo(0.0, 0.25)).done
    last = env.step(MoveTo(0.0, 0.25))
    assert last.truncated and not last.stopped
    assert env.trajectory().truncated


def test_collisions_are_counted_and_sliding_follows_the_wall(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir)
    env.reset(make_episode(start=(X1 - 0.3, 0.0, 0.0), heading=-math.pi / 4), seed=0)
    r = env.step(MoveTo(0.0, 1.0))  # 45 degrees into the +x wall
    traj = env.trajectory()
    assert r.collided and traj.collisions >= 2
    assert all(p[0] <= X1 + 1e-6 for p in traj.positions)
    assert traj.positions[-1][2] < -0.5  # kept sliding along the wall towards -z


def test_without_sliding_a_blocked_step_stays_put(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir, allow_sliding=False)
    start = (0.0, 0.0, Z0 + 0.05)
    env.reset(make_episode(start=start), seed=0)  # facing -z, the wall 5 cm ahead
    env.step(MoveTo(0.0, 0.5))
    traj = env.trajectory()
    assert traj.collisions == 2
    np.testing.assert_allclose(traj.positions[1:], [start, start], atol=1e-6)


def test_a_goal_no_path_reaches_is_an_infinite_distance(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir)
    env.reset(make_episode(goal=(9.0, 0.0, 0.0)), seed=0)  # the other island
    assert env.trajectory().geodesic_distances == (math.inf,)


@pytest.mark.parametrize("version", VERSIONS)
def test_is_navigable_is_the_pathfinders_test(small_rig, scenes_dir, version):
    env, _ = _env(small_rig, scenes_dir, version)
    assert isinstance(env, NavigabilityQuery)
    with pytest.raises(EnvError, match="is_navigable.*before reset"):
        env.is_navigable((0.0, 0.0, 0.0))
    env.reset(make_episode(), seed=0)
    assert env.is_navigable((1.0, 0.0, 1.0)) and env.is_navigable((X1, 0.0, Z0))
    assert not env.is_navigable((X1 + 0.05, 0.0, 0.0))  # inside the wall's margin: off the mesh
    assert not env.is_navigable((6.0, 0.0, 0.0))  # between the islands: no floor
    assert env.is_navigable((9.0, 0.0, 0.0))  # the other island is floor, reachable or not
    assert env.is_navigable((1.0, 0.4, 1.0)) and not env.is_navigable((1.0, 0.6, 1.0))
    assert env.is_navigable((1.0, 1.0))  # (x, z): at the agent's height
    with pytest.raises(EnvError, match=r"takes \(x, y, z\) or \(x, z\)"):
        env.is_navigable((1.0,))
    strict, _ = _env(small_rig, scenes_dir, version, navigable_y_delta=0.05)
    strict.reset(make_episode(), seed=0)
    assert strict.is_navigable((1.0, 0.0, 1.0)) and not strict.is_navigable((1.0, 0.1, 1.0))
    for e in (env, strict):
        e.close()
    with pytest.raises(EnvError, match="before reset"):
        env.is_navigable((1.0, 0.0, 1.0))


def test_scenes_switch_with_reconfigure_and_the_simulator_is_made_once(small_rig, scenes_dir):
    env, hs = _env(small_rig, scenes_dir)
    env.reset(make_episode(episode_id="1"), seed=0)
    env.reset(make_episode(episode_id="2"), seed=1)  # same scene: nothing reloads
    env.reset(make_episode(episode_id="3", scene_id="mp3d/otherScan/otherScan.glb"), seed=2)
    assert [what for what, _ in hs.log if what in ("init", "reconfigure", "close")] == [
        "init",
        "reconfigure",
    ]
    assert env.reconfigurations == 1
    env.close()
    assert hs.log[-1][0] == "close"
    with pytest.raises(EnvError, match="after close"):
        env.reset(make_episode())


def test_a_start_off_the_navmesh_is_an_error_naming_the_episode(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir)
    with pytest.raises(EnvError, match=r"episode 42: the start .* off the navmesh .* 0\.50 m"):
        env.reset(make_episode(start=(0.0, 0.0, Z0 - 0.5), episode_id="42"))
    with pytest.raises(EnvError, match="episode 43: .*no navmesh near it"):
        env.reset(make_episode(start=(20.0, 0.0, 0.0), episode_id="43"))
    with pytest.raises(EnvError, match="before reset"):  # no episode runs after a failed reset
        env.step(Stop())
    # within the tolerance (5 cm off) the start is kept as given
    obs = env.reset(make_episode(start=(0.0, 0.0, Z0 - 0.05)))
    assert obs.pose.position == pytest.approx((0.0, 0.0, Z0 - 0.05))


def test_background_id_zero_is_unknown_not_matterport_object_zero(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir, version="0.1.7")
    pano = env.reset(make_episode()).panorama
    assert (pano.semantic == 0).any()  # the double clears floor and ceiling to 0
    assert pano.labels[0].category == "unknown"
    assert pano.labels[7].category == "chair" and pano.labels[7].room == "kitchen"
    assert pano.labels[5].room == "family room"
    kept, _ = _env(small_rig, scenes_dir, semantic_background_id=None)
    assert kept.reset(make_episode()).panorama.labels[0].category == "floor"


def test_no_semantic_cameras_unless_the_rig_asks(scenes_dir):
    env, _ = _env(RigConfig(rgb_size=8, depth_size=6), scenes_dir)
    pano = env.reset(make_episode()).panorama
    assert pano.semantic is None
    assert len(env.backend.session.sim.config.agents[0].sensor_specifications) == 24


def test_resolve_scene_follows_the_vlnce_layout(scenes_dir):
    assert resolve_scene(scenes_dir, "mp3d/fakeScan/fakeScan.glb").is_file()
    assert resolve_scene(scenes_dir, "fakeScan/fakeScan.glb").is_file()
    with pytest.raises(EnvError, match="mp3d/noScan/noScan.glb"):
        resolve_scene(scenes_dir, "mp3d/noScan/noScan.glb")


def test_a_scene_dataset_config_is_refused_by_0_1_7(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir, version="0.1.7", scene_dataset_config="/x.json")
    with pytest.raises(EnvError, match="0.1.7 has no scene dataset configs"):
        env.reset(make_episode())


@pytest.mark.skipif(HAS_HABITAT, reason="habitat-sim is installed")
def test_missing_habitat_sim_names_the_conda_command_and_the_sidecar(tmp_path):
    with pytest.raises(MissingExtraError, match="conda install .*habitat-sim.*habitat_python"):
        make_habitat_env(tmp_path)


# -- the real simulator --------------------------------------------------------------------------


def _real_scene():
    """A scene for the real test: $HIMEMVLN_HABITAT_SCENE, else habitat's test scene."""
    import os
    from pathlib import Path

    env = os.environ.get("HIMEMVLN_HABITAT_SCENE")
    candidates = [Path(env)] if env else []
    candidates.append(Path("data/scene_datasets/habitat-test-scenes/van-gogh-room.glb"))
    return next((p for p in candidates if p.is_file()), None)


@pytest.mark.skipif(
    not HAS_HABITAT,
    reason="habitat-sim is not installed (in-process needs >= 0.3.4: see docs/habitat.md)",
)
def test_check_env_on_real_habitat_sim(tmp_path):
    scene = _real_scene()
    if scene is None:
        pytest.skip("no habitat scene: set HIMEMVLN_HABITAT_SCENE to a .glb with its .navmesh")
    link = tmp_path / "mp3d" / "scan" / "scan.glb"
    link.parent.mkdir(parents=True)
    for f in scene.parent.glob(scene.stem + "*"):
        (link.parent / f.name.replace(scene.stem, "scan", 1)).symlink_to(f.resolve())
    env = make_habitat_env(tmp_path, rgb_size=32, depth_size=32)
    env._open_scene(link)
    pathfinder = env.backend.session.sim.pathfinder
    start = tuple(float(v) for v in pathfinder.get_random_navigable_point())
    goal = tuple(float(v) for v in pathfinder.get_random_navigable_point())
    rng = np.random.default_rng(0)
    episode = make_episode(
        start=start, goal=goal, heading=float(rng.uniform(-3, 3)), scene_id="mp3d/scan/scan.glb"
    )
    check_env(env, episode)
    env.reset(episode)
    assert env.is_navigable(start)  # habitat-sim's own pathfinder.is_navigable
    env.close()


def test_the_env_says_what_simulates(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir, version="0.2.5")
    info = env.simulator_info
    assert info["habitat_sim"] == "0.2.5" and info["api"] == "0.2+" and info["protocol"] == 1
    assert info["python"].count(".") == 2 and info["numpy"]
