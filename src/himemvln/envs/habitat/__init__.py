"""The Habitat adapter: R2R-CE episodes in habitat-sim, in-process or through a sidecar.

Importing this package never imports ``habitat_sim``. :mod:`.sidecar` is the simulator side
(one file for Python 3.6+ with numpy and habitat_sim only, so it runs in VLN-CE's 0.1.7
environment too); :func:`make_habitat_env` reaches it in this process or over a local socket
(:mod:`.client`), and raises :class:`~himemvln.errors.MissingExtraError` naming both ways
when neither is set up. The plain parts (sensor specs, panorama assembly, label mapping)
work and are tested without habitat-sim.
"""

from __future__ import annotations

from himemvln.envs.habitat.adapter import (
    HabitatEnv,
    make_backend,
    make_habitat_env,
    resolve_scene,
)
from himemvln.envs.habitat.client import (
    SIDECAR_PATH,
    HabitatBackend,
    LocalBackend,
    SidecarClient,
    spawn_sidecar,
)
from himemvln.envs.habitat.labels import labels_from_records, labels_from_semantic_objects
from himemvln.envs.habitat.sensors import (
    RigConfig,
    assemble_panorama,
    panorama_from_views,
    sensor_specs,
)

__all__ = [
    "SIDECAR_PATH",
    "HabitatBackend",
    "HabitatEnv",
    "LocalBackend",
    "RigConfig",
    "SidecarClient",
    "assemble_panorama",
    "labels_from_records",
    "labels_from_semantic_objects",
    "make_backend",
    "make_habitat_env",
    "panorama_from_views",
    "resolve_scene",
    "sensor_specs",
    "spawn_sidecar",
]
