"""Helpers of the Habitat tests: the strict habitat-sim double (double/habitat_sim.py) per
version, in this process or as the PYTHONPATH of a sidecar subprocess, and episodes in its
world (the room x in [-2, 4], z in [-2, 2]; an unreachable island at x in [8, 10])."""

from __future__ import annotations

import importlib.util
import math
import os
import sys
from pathlib import Path
from types import ModuleType

from himemvln.core import Episode, Goal, Instruction, quaternion_from_heading

DOUBLE_DIR = Path(__file__).resolve().parent / "double"
VERSIONS = ("0.1.7", "0.2.5", "0.3.3", "0.3.4")
X0, X1, Z0, Z1 = -2.0, 4.0, -2.0, 2.0  # the room's navigable area (already eroded)


def _double_source() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "habitat_sim_double", DOUBLE_DIR / "habitat_sim.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_SOURCE = _double_source()


def habitat_sim_double(version: str) -> ModuleType:
    """A fresh ``habitat_sim`` double of one version (a module object, not in sys.modules)."""
    return _SOURCE.make(version)  # type: ignore[no-any-return]


def sidecar_env(version: str) -> dict[str, str]:
    """The environment of a sidecar subprocess that imports the double as ``habitat_sim``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(DOUBLE_DIR), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep
    )
    env["HABITAT_SIM_DOUBLE_VERSION"] = version
    return env


PYTHON = sys.executable


def make_episode(
    start=(0.0, 0.0, 0.0),
    heading=0.0,
    goal=(3.0, 0.0, 0.0),
    scene_id="mp3d/fakeScan/fakeScan.glb",
    episode_id="7",
) -> Episode:
    return Episode(
        episode_id=episode_id,
        trajectory_id=1,
        scene_id=scene_id,
        start_position=tuple(float(v) for v in start),
        start_rotation=quaternion_from_heading(heading),
        goals=(Goal(tuple(float(v) for v in goal), 3.0),),
        instruction=Instruction("walk to the kitchen"),
        geodesic_distance=math.dist(start, goal),
    )
