"""Fixtures of the Habitat adapter tests (the simulator double is in habitat_double.py)."""

from __future__ import annotations

import pytest

from himemvln.envs.habitat.sensors import RigConfig


@pytest.fixture
def small_rig() -> RigConfig:
    return RigConfig(rgb_size=8, depth_size=6, semantic=True)


@pytest.fixture
def scenes_dir(tmp_path):
    scan = tmp_path / "mp3d" / "fakeScan"
    scan.mkdir(parents=True)
    (scan / "fakeScan.glb").write_bytes(b"glTF")
    return tmp_path
