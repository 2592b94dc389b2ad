"""Fixtures of the Habitat tests (the simulator double is double/habitat_sim.py)."""

from __future__ import annotations

import pytest

from himemvln.envs.habitat.sensors import RigConfig


@pytest.fixture
def small_rig() -> RigConfig:
    return RigConfig(rgb_size=8, depth_size=6, semantic=True)


@pytest.fixture
def scenes_dir(tmp_path):
    for scan in ("fakeScan", "otherScan"):
        folder = tmp_path / "mp3d" / scan
        folder.mkdir(parents=True)
        (folder / f"{scan}.glb").write_bytes(b"glTF")
    return tmp_path
