"""The double is as strict as the issue asks, and the sidecar configures each version right."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from habitat_double import VERSIONS, habitat_sim_double

from himemvln.envs.habitat import sidecar
from himemvln.envs.habitat.sensors import RigConfig, sensor_specs


def test_0_1_7_has_sensor_spec_with_string_parameters_and_scene_id_only():
    hs = habitat_sim_double("0.1.7")
    assert not hasattr(hs, "CameraSensorSpec")
    spec = hs.SensorSpec()
    spec.parameters["hfov"] = "90"
    with pytest.raises(AttributeError):
        spec.hfov = 90.0  # pybind's dynamic_attr would keep it, and the camera would ignore it
    cfg = hs.SimulatorConfiguration()
    cfg.scene_id = "/s.glb"
    for old_or_new in ("scene", "scene_dataset_config_file"):  # <= 0.1.6's, and 0.2's
        with pytest.raises(AttributeError):
            setattr(cfg, old_or_new, "x")


@pytest.mark.parametrize("version", ["0.2.5", "0.3.3", "0.3.4"])
def test_0_2_and_later_have_camera_sensor_spec_with_hfov(version):
    hs = habitat_sim_double(version)
    spec = hs.CameraSensorSpec()
    spec.hfov = 90.0
    spec.sensor_subtype = hs.SensorSubType.PINHOLE
    with pytest.raises(AttributeError):
        spec.parameters = {"hfov": "90"}
    hs.SimulatorConfiguration().scene_dataset_config_file = "mp3d.scene_dataset_config.json"
    with pytest.raises(AttributeError):
        hs.agent.AgentConfiguration().sensor_spec = []  # a typo is an error


@pytest.mark.parametrize("version", VERSIONS)
def test_the_sidecar_configures_each_version_with_its_own_fields(version):
    hs = habitat_sim_double(version)
    rig = RigConfig(rgb_size=224, depth_size=256, semantic=True)
    args = {
        "scene": "/s/x.glb",
        "sensors": [dataclasses.asdict(s) for s in sensor_specs(rig)],
        "agent": {"radius": 0.1, "height": 1.5, "forward_step": 0.25},
        "allow_sliding": True,
        "gpu_device_id": 2,
    }
    cfg = sidecar.build_configuration(hs, args)
    assert cfg.sim_cfg.scene_id == "/s/x.glb" and cfg.sim_cfg.allow_sliding
    assert cfg.sim_cfg.gpu_device_id == 2
    (agent,) = cfg.agents
    assert agent.radius == 0.1 and agent.height == 1.5
    assert agent.action_space["move_forward"].actuation.amount == 0.25
    specs = agent.sensor_specifications
    assert len(specs) == 36
    s5 = next(s for s in specs if s.uuid == "depth_5")
    assert s5.sensor_type == "DEPTH" and s5.resolution == [256, 256] and s5.channels == 1
    assert s5.orientation == pytest.approx([0.0, 5 * math.pi / 6, 0.0])
    assert s5.position == [0.0, 1.25, 0.0]
    if version == "0.1.7":
        assert s5.parameters["hfov"] == "90.0"
    else:
        assert s5.hfov == 90.0 and s5.sensor_subtype == "PINHOLE"


def test_the_double_behaves_like_habitat_sim(tmp_path: Path):
    hs = habitat_sim_double("0.3.4")
    pf = hs.PathFinder()
    path = hs.ShortestPath()
    path.requested_start, path.requested_end = [0.0, 0.0, 0.0], [3.0, 0.0, 2.3]  # end off mesh
    assert pf.find_path(path) and path.geodesic_distance == pytest.approx(math.hypot(3.0, 2.0))
    path.requested_end = [9.0, 0.0, 0.0]  # the other island
    assert not pf.find_path(path) and path.geodesic_distance == math.inf
    assert np.isnan(pf.snap_point([30.0, 0.0, 0.0])).all()
    assert not pf.is_navigable([0.0, 1.0, 0.0]) and pf.is_navigable([0.0, 0.2, 0.0])
