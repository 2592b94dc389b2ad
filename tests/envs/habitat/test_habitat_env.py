"""HabitatEnv over the simulator double, its configuration builder, and the real simulator."""

from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from habitat_double import FakeShortestPath, FakeSim, make_episode

from himemvln.core import MoveTo, Stop
from himemvln.envs.base import NavEnv
from himemvln.envs.habitat import HabitatEnv, build_sim_config, make_habitat_env, resolve_scene
from himemvln.envs.habitat.sensors import RigConfig
from himemvln.errors import EnvError, MissingExtraError

HAS_HABITAT = importlib.util.find_spec("habitat_sim") is not None


def _env(rig: RigConfig, scenes_dir: Path, **kw) -> tuple[HabitatEnv, list[FakeSim]]:
    made: list[FakeSim] = []

    def factory(scene: Path):
        assert scene.name == "fakeScan.glb"
        made.append(FakeSim(rig))
        return made[-1], FakeShortestPath

    return HabitatEnv(scenes_dir, rig=rig, simulator_factory=factory, **kw), made


def test_reset_places_the_agent_and_renders_the_panorama(small_rig, scenes_dir):
    env, made = _env(small_rig, scenes_dir)
    assert isinstance(env, NavEnv)
    obs = env.reset(make_episode(start=(1.0, 0.0, 0.5), heading=0.4), seed=3)
    sim = made[0]
    assert sim.seeds == [3]
    np.testing.assert_allclose(sim.agent.position, (1.0, 0.0, 0.5))
    assert obs.pose.heading == pytest.approx(0.4) and obs.step == 0
    assert obs.instruction == "walk to the kitchen"
    pano = obs.panorama
    assert pano.rgb.shape == (12, 8, 8, 3) and pano.depth.shape == (12, 6, 6)
    # view k looks at heading + k*30deg (the double paints the camera yaw into red)
    assert [int(pano.rgb[k, 0, 0, 0]) for k in range(12)] == [
        int(round(math.degrees(0.4 + k * math.pi / 6))) % 256 for k in range(12)
    ]
    assert float(pano.depth.max()) == 10.0 and float(pano.depth.min()) == 0.0
    assert pano.labels[7].category == "chair" and pano.labels[9].room == "family room"
    traj = env.trajectory()
    assert traj.positions == ((1.0, 0.0, 0.5),)
    assert traj.geodesic_distances == pytest.approx((math.hypot(2.0, 0.5),))


def test_moves_record_every_sub_step_and_stop_ends_the_episode(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir)
    env.reset(make_episode(heading=-math.pi / 2), seed=0)  # facing +x, the goal at x = 3
    r1 = env.step(MoveTo(0.0, 1.0))
    assert not r1.done and r1.forward_steps_taken == 4 and not r1.collided
    assert r1.observation.step == 1
    r2 = env.step(MoveTo(math.pi / 2, 0.5))  # turn left: now facing -z
    assert r2.observation.pose.heading == pytest.approx(0.0)
    r3 = env.step(Stop())
    assert r3.stopped and not r3.truncated
    traj = env.trajectory()
    assert len(traj.positions) == 1 + 4 + 2
    assert traj.decision_indices == (0, 4, 6, 6)
    assert traj.steps == 3 and traj.stopped
    np.testing.assert_allclose(traj.positions[-1], (1.0, 0.0, -0.5), atol=1e-9)
    assert traj.geodesic_distances[4] == pytest.approx(2.0)
    with pytest.raises(EnvError, match="reset"):
        env.step(Stop())


def test_the_decision_step_limit_truncates(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir, max_decision_steps=2)
    env.reset(make_episode(), seed=0)
    assert not env.step(MoveTo(0.0, 0.25)).done
    last = env.step(MoveTo(0.0, 0.25))
    assert last.truncated and not last.stopped
    assert env.trajectory().truncated


def test_collisions_are_counted_per_blocked_sub_step(small_rig, scenes_dir):
    env, _ = _env(small_rig, scenes_dir)
    env.reset(make_episode(start=(0.0, 0.0, -1.7)), seed=0)  # 0.2 m from the -z wall
    r = env.step(MoveTo(0.0, 0.75))
    assert r.collided
    assert env.trajectory().collisions == 3


def test_a_scene_is_loaded_once_and_closed_with_the_env(small_rig, scenes_dir):
    env, made = _env(small_rig, scenes_dir)
    env.reset(make_episode(episode_id="1"), seed=0)
    env.reset(make_episode(episode_id="2"), seed=1)
    assert len(made) == 1
    env.close()
    assert made[0].closed


def test_a_start_the_simulator_moves_is_an_error(small_rig, scenes_dir):
    env, made = _env(small_rig, scenes_dir)
    env.reset(make_episode(), seed=0)
    made[0].agent.set_state = _snapping_set_state(made[0].agent)
    with pytest.raises(EnvError, match="moved the start"):
        env.reset(make_episode(start=(1.0, 0.0, 1.0)), seed=0)


def _snapping_set_state(agent):
    original = agent.set_state

    def set_state(state, reset_sensors=True):
        state.position = np.asarray(state.position) + np.array([0.5, 0.0, 0.0])
        original(state, reset_sensors)

    return set_state


def test_resolve_scene_follows_the_vlnce_layout(scenes_dir):
    assert resolve_scene(scenes_dir, "mp3d/fakeScan/fakeScan.glb").is_file()
    assert resolve_scene(scenes_dir, "fakeScan/fakeScan.glb").is_file()
    with pytest.raises(EnvError, match="mp3d/noScan/noScan.glb"):
        resolve_scene(scenes_dir, "mp3d/noScan/noScan.glb")


def test_check_env_passes_on_the_double(small_rig, scenes_dir):
    checker = pytest.importorskip("himemvln.envs.checker", reason="the env checker is not built")
    env, _ = _env(small_rig, scenes_dir)
    checker.check_env(env, make_episode())


# -- configuration for both habitat-sim APIs ---------------------------------------------------


class _Attrs(SimpleNamespace):
    pass


def _fake_habitat_sim(modern: bool) -> SimpleNamespace:
    def sensor_spec():
        s = _Attrs()
        if not modern:
            s.parameters = {}
        return s

    def sim_configuration():
        c = _Attrs(allow_sliding=False, gpu_device_id=-1)
        if modern:
            c.scene_id = ""
            c.scene_dataset_config_file = "default"
        else:
            c.scene = _Attrs(id="")
        return c

    ns = SimpleNamespace(
        SensorType=SimpleNamespace(COLOR="COLOR", DEPTH="DEPTH", SEMANTIC="SEMANTIC"),
        SimulatorConfiguration=sim_configuration,
        Configuration=lambda sim_cfg, agents: SimpleNamespace(sim_cfg=sim_cfg, agents=agents),
        agent=SimpleNamespace(
            AgentConfiguration=_Attrs,
            ActionSpec=lambda name, actuation: SimpleNamespace(name=name, actuation=actuation),
            ActuationSpec=lambda amount: SimpleNamespace(amount=amount),
        ),
    )
    if modern:
        ns.CameraSensorSpec = sensor_spec
        ns.SensorSubType = SimpleNamespace(PINHOLE="PINHOLE")
    else:
        ns.SensorSpec = sensor_spec
    return ns


@pytest.mark.parametrize("modern", [False, True], ids=["0.1.7", "0.2+"])
def test_build_sim_config_for_each_api(modern):
    hs = _fake_habitat_sim(modern)
    rig = RigConfig(rgb_size=224, depth_size=256, semantic=True)
    cfg = build_sim_config(hs, Path("/s/x.glb"), rig, allow_sliding=True, gpu_device_id=2)
    scene = cfg.sim_cfg.scene_id if modern else cfg.sim_cfg.scene.id
    assert scene == "/s/x.glb" and cfg.sim_cfg.allow_sliding and cfg.sim_cfg.gpu_device_id == 2
    (agent,) = cfg.agents
    assert agent.radius == 0.1 and agent.height == 1.5
    assert agent.action_space["move_forward"].actuation.amount == 0.25
    specs = agent.sensor_specifications
    assert len(specs) == 36
    s5 = next(s for s in specs if s.uuid == "depth_5")
    assert s5.sensor_type == "DEPTH" and s5.resolution == [256, 256]
    assert s5.orientation == pytest.approx([0.0, 5 * math.pi / 6, 0.0])
    assert s5.position == [0.0, 1.25, 0.0]
    if modern:
        assert s5.hfov == 90.0 and s5.sensor_subtype == "PINHOLE"
    else:
        assert s5.parameters["hfov"] == "90.0"


@pytest.mark.skipif(HAS_HABITAT, reason="habitat-sim is installed")
def test_missing_habitat_sim_names_the_conda_command(tmp_path):
    with pytest.raises(MissingExtraError, match="conda install .*habitat-sim"):
        make_habitat_env(tmp_path)


# -- the real simulator --------------------------------------------------------------------------


def _real_scene() -> Path | None:
    """A scene for the real test: $HIMEMVLN_HABITAT_SCENE, else habitat's test scene."""
    env = os.environ.get("HIMEMVLN_HABITAT_SCENE")
    candidates = [Path(env)] if env else []
    candidates.append(Path("data/scene_datasets/habitat-test-scenes/van-gogh-room.glb"))
    return next((p for p in candidates if p.is_file()), None)


@pytest.mark.skipif(
    not HAS_HABITAT,
    reason="habitat-sim is not installed (it installs through conda: see docs/habitat.md)",
)
def test_check_env_on_real_habitat_sim(tmp_path):
    checker = pytest.importorskip("himemvln.envs.checker", reason="the env checker is not built")
    scene = _real_scene()
    if scene is None:
        pytest.skip("no habitat scene: set HIMEMVLN_HABITAT_SCENE to a .glb with its .navmesh")
    link = tmp_path / "mp3d" / "scan" / "scan.glb"
    link.parent.mkdir(parents=True)
    for f in scene.parent.glob(scene.stem + "*"):
        (link.parent / f.name.replace(scene.stem, "scan", 1)).symlink_to(f.resolve())
    env = make_habitat_env(tmp_path, rgb_size=32, depth_size=32)
    sim = env._load_scene(link)
    rng = np.random.default_rng(0)
    start = np.asarray(sim.pathfinder.get_random_navigable_point(), float)
    goal = np.asarray(sim.pathfinder.get_random_navigable_point(), float)
    episode = make_episode(
        start=tuple(start),
        goal=tuple(goal),
        heading=float(rng.uniform(-3, 3)),
        scene_id="mp3d/scan/scan.glb",
    )
    checker.check_env(env, episode)
    env.close()
