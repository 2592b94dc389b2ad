"""The Habitat adapter: R2R-CE episodes in habitat-sim (extra ``[habitat]``, through conda).

Importing this package never imports ``habitat_sim``; :func:`make_habitat_env` does, and
raises :class:`~himemvln.errors.MissingExtraError` with the conda command when it is missing.
The plain parts (sensor specs, the MoveTo loop over :class:`SimulatorLike`, the label
mapping) work and are tested without it.
"""

from __future__ import annotations

from himemvln.envs.habitat.actions import MoveResult, SimulatorLike, execute_move_to
from himemvln.envs.habitat.adapter import (
    CONDA_INSTALL,
    HabitatEnv,
    build_sim_config,
    make_habitat_env,
    resolve_scene,
)
from himemvln.envs.habitat.labels import labels_from_semantic_objects
from himemvln.envs.habitat.sensors import RigConfig, assemble_panorama, sensor_specs

__all__ = [
    "CONDA_INSTALL", "HabitatEnv", "MoveResult", "RigConfig", "SimulatorLike",
    "assemble_panorama", "build_sim_config", "execute_move_to", "labels_from_semantic_objects",
    "make_habitat_env", "resolve_scene", "sensor_specs",
]  # fmt: skip
