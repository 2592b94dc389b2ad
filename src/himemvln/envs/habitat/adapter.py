"""``HabitatEnv``: the ``NavEnv`` protocol over habitat-sim, for paper-comparable R2R-CE runs.

One ``habitat_sim.Simulator`` per scene, with the panorama rig of :mod:`.sensors` on agent 0
(cylinder of radius 0.1 m and height 1.5 m, habitat-lab's defaults that VLN-CE keeps), a
``move_forward`` action of 0.25 m and ``allow_sliding`` on, as Discrete-Continuous-VLN's task
config. Episodes come from the R2R-CE files; the scene of an episode is
``{scenes_dir}/{episode.scene_id}`` (VLN-CE's layout: ``mp3d/{scan}/{scan}.glb``, with the
``.navmesh``, ``.house`` and ``_semantic.ply`` beside it).

Supported habitat-sim versions: 0.1.7 (VLN-CE's; ``SensorSpec`` with ``parameters["hfov"]``
and ``SimulatorConfiguration.scene.id``) and 0.2.x / 0.3.x (``CameraSensorSpec`` with
``hfov`` and ``sensor_subtype``, ``SimulatorConfiguration.scene_id``). The simulator calls
made after construction are the same in all of them (see :mod:`.actions`). habitat-lab is not
needed: the task logic (MoveTo, metrics) is ours.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from himemvln.core import (
    Action,
    Episode,
    MoveTo,
    ObjectLabel,
    Observation,
    Pose,
    StepResult,
    Stop,
    TrajectoryRecord,
)
from himemvln.envs.habitat.actions import (
    FORWARD_ACTION,
    PathFactory,
    SimulatorLike,
    agent_heading,
    agent_position,
    execute_move_to,
    geodesic_distance,
    set_agent_pose,
)
from himemvln.envs.habitat.labels import CategoryMapping, labels_from_semantic_objects
from himemvln.envs.habitat.sensors import RigConfig, SensorSpecData, assemble_panorama, sensor_specs
from himemvln.envs.recording import EpisodeRecorder
from himemvln.errors import EnvError, MissingExtraError

logger = logging.getLogger(__name__)

# himemvln needs Python >= 3.10: the stable aihabitat channel builds habitat-sim 0.3.3 for
# Python 3.9 only, and VLN-CE's 0.1.7 for Python <= 3.8; the nightly channel has 3.10-3.12.
CONDA_INSTALL = (
    "conda install -c conda-forge -c aihabitat-nightly habitat-sim headless "
    "(in the Python >= 3.10 environment himemvln is installed in; see docs/habitat.md)"
)
AGENT_RADIUS = 0.1
AGENT_HEIGHT = 1.5

# Builds a simulator for one scene file: (simulator, ShortestPath factory).
SimulatorFactory = Callable[[Path], tuple[SimulatorLike, PathFactory]]


def import_habitat_sim() -> Any:
    """``habitat_sim``, or MissingExtraError naming the conda command."""
    try:
        import habitat_sim
    except ImportError as exc:
        raise MissingExtraError("the Habitat environment (habitat-sim)", CONDA_INSTALL) from exc
    return habitat_sim


def _camera_spec(habitat_sim: Any, spec: SensorSpecData) -> Any:
    """The simulator's sensor spec for one camera, in the API of the installed version."""
    kinds = {"rgb": "COLOR", "depth": "DEPTH", "semantic": "SEMANTIC"}
    modern = hasattr(habitat_sim, "CameraSensorSpec")  # 0.2.0 and later
    s = habitat_sim.CameraSensorSpec() if modern else habitat_sim.SensorSpec()
    s.uuid = spec.uuid
    s.sensor_type = getattr(habitat_sim.SensorType, kinds[spec.kind])
    s.resolution = [spec.resolution[0], spec.resolution[1]]
    s.position = list(spec.position)
    s.orientation = list(spec.orientation)
    if modern:
        s.hfov = spec.hfov_deg
        s.sensor_subtype = habitat_sim.SensorSubType.PINHOLE
    else:
        s.parameters["hfov"] = str(spec.hfov_deg)
    if spec.kind != "rgb" and hasattr(s, "channels"):
        s.channels = 1
    return s


def build_sim_config(
    habitat_sim: Any,
    scene: Path,
    rig: RigConfig,
    *,
    allow_sliding: bool = True,
    gpu_device_id: int = 0,
    scene_dataset_config: str | None = None,
) -> Any:
    """``habitat_sim.Configuration`` for one scene with the panorama rig."""
    sim_cfg = habitat_sim.SimulatorConfiguration()
    if hasattr(sim_cfg, "scene_id"):
        sim_cfg.scene_id = str(scene)
    else:  # 0.1.7
        sim_cfg.scene.id = str(scene)
    if scene_dataset_config and hasattr(sim_cfg, "scene_dataset_config_file"):
        sim_cfg.scene_dataset_config_file = scene_dataset_config
    sim_cfg.allow_sliding = bool(allow_sliding)
    sim_cfg.gpu_device_id = int(gpu_device_id)
    agent_cfg = habitat_sim.agent.AgentConfiguration()
    agent_cfg.radius = AGENT_RADIUS
    agent_cfg.height = AGENT_HEIGHT
    agent_cfg.sensor_specifications = [_camera_spec(habitat_sim, s) for s in sensor_specs(rig)]
    agent_cfg.action_space = {
        FORWARD_ACTION: habitat_sim.agent.ActionSpec(
            FORWARD_ACTION, habitat_sim.agent.ActuationSpec(amount=0.25)
        ),
    }
    return habitat_sim.Configuration(sim_cfg, [agent_cfg])


def resolve_scene(scenes_dir: Path, scene_id: str) -> Path:
    """``{scenes_dir}/{scene_id}``, accepting scene ids with or without the ``mp3d/`` prefix."""
    tried = [scenes_dir / scene_id]
    sid = Path(scene_id)
    if sid.parts and sid.parts[0] != "mp3d":
        tried.append(scenes_dir / "mp3d" / scene_id)
    elif len(sid.parts) > 1:
        tried.append(scenes_dir / Path(*sid.parts[1:]))
    for path in tried:
        if path.is_file():
            return path
    raise EnvError(
        f"scene {scene_id!r} not found under {scenes_dir} (tried "
        f"{', '.join(str(p) for p in tried)}); --scenes-dir must hold VLN-CE's layout "
        f"mp3d/{{scan}}/{{scan}}.glb"
    )


class HabitatEnv:
    """R2R-CE episodes in habitat-sim (see the module doc)."""

    def __init__(
        self,
        scenes_dir: str | Path,
        *,
        rig: RigConfig | None = None,
        max_decision_steps: int = 15,
        allow_sliding: bool = True,
        gpu_device_id: int = 0,
        scene_dataset_config: str | None = None,
        category_mapping: CategoryMapping = "mpcat40",
        simulator_factory: SimulatorFactory | None = None,
    ) -> None:
        self.scenes_dir = Path(scenes_dir)
        self.rig = rig or RigConfig()
        self.max_decision_steps = int(max_decision_steps)
        self.allow_sliding = allow_sliding
        self.category_mapping: CategoryMapping = category_mapping
        if simulator_factory is None:
            habitat_sim = import_habitat_sim()

            def simulator_factory(scene: Path) -> tuple[SimulatorLike, PathFactory]:
                cfg = build_sim_config(
                    habitat_sim,
                    scene,
                    self.rig,
                    allow_sliding=allow_sliding,
                    gpu_device_id=gpu_device_id,
                    scene_dataset_config=scene_dataset_config,
                )
                return habitat_sim.Simulator(cfg), habitat_sim.ShortestPath

        self._factory = simulator_factory
        self._sim: SimulatorLike | None = None
        self._path_factory: PathFactory | None = None
        self._scene: Path | None = None
        self._labels: dict[int, ObjectLabel] = {}
        self._episode: Episode | None = None
        self._recorder: EpisodeRecorder | None = None

    # -- scene ------------------------------------------------------------------------------

    def _load_scene(self, scene: Path) -> SimulatorLike:
        if self._sim is not None and self._scene == scene:
            return self._sim
        self._close_sim()
        logger.info("habitat: loading scene %s", scene)
        self._sim, self._path_factory = self._factory(scene)
        self._scene = scene
        self._labels = {}
        if self.rig.semantic:
            objects = getattr(getattr(self._sim, "semantic_scene", None), "objects", None) or []
            self._labels = labels_from_semantic_objects(objects, mapping=self.category_mapping)
            if not self._labels:
                logger.warning("habitat: scene %s has no semantic annotations", scene)
        return self._sim

    def _close_sim(self) -> None:
        if self._sim is not None:
            self._sim.close()
        self._sim = None
        self._scene = None

    # -- NavEnv -----------------------------------------------------------------------------

    def reset(self, episode: Episode, *, seed: int | None = None) -> Observation:
        sim = self._load_scene(resolve_scene(self.scenes_dir, episode.scene_id))
        if seed is not None:
            sim.seed(int(seed))
        agent = sim.get_agent(0)
        set_agent_pose(agent, episode.start_position, episode.start_rotation)
        start = agent_position(agent)
        if math.dist(start, episode.start_position) > 0.05:
            raise EnvError(
                f"episode {episode.episode_id}: the simulator moved the start "
                f"{episode.start_position} to {start}; is {episode.scene_id} the right scene?"
            )
        self._episode = episode
        self._recorder = EpisodeRecorder(
            episode.episode_id,
            start,
            self._distance(start),
            agent_heading(agent),
            self.max_decision_steps,
        )
        return self._observe()

    def step(self, action: Action) -> StepResult:
        rec, sim = self._running()
        if isinstance(action, Stop):
            rec.add_stop(agent_heading(sim.get_agent(0)))
            return StepResult(self._observe(), stopped=True, truncated=False)
        if not isinstance(action, MoveTo):
            raise TypeError(f"HabitatEnv.step takes MoveTo or Stop, got {action!r}")
        assert self._episode is not None and self._path_factory is not None
        move = execute_move_to(
            sim, action, self._episode.goal_position, path_factory=self._path_factory
        )
        rec.add_move(move.positions, move.geodesic_distances, sum(move.collided), move.heading)
        return StepResult(
            self._observe(),
            stopped=False,
            truncated=rec.truncated,
            collided=move.any_collision,
            forward_steps_taken=len(move.positions),
        )

    def trajectory(self) -> TrajectoryRecord:
        if self._recorder is None:
            raise EnvError("HabitatEnv.trajectory() before reset(): no episode has started")
        return self._recorder.record()

    def close(self) -> None:
        self._close_sim()
        self._recorder = None
        self._episode = None

    # -- helpers ----------------------------------------------------------------------------

    def _running(self) -> tuple[EpisodeRecorder, SimulatorLike]:
        if self._recorder is None or self._sim is None:
            raise EnvError("HabitatEnv.step() before reset(): no episode has started")
        self._recorder.check_running()
        return self._recorder, self._sim

    def _distance(self, position: tuple[float, float, float]) -> float:
        assert self._sim is not None and self._path_factory is not None
        assert self._episode is not None
        return geodesic_distance(
            self._sim.pathfinder, self._path_factory, position, self._episode.goal_position
        )

    def _observe(self) -> Observation:
        assert self._sim is not None and self._recorder is not None and self._episode is not None
        pano = assemble_panorama(self._sim.get_sensor_observations(), self.rig, self._labels)
        heading = agent_heading(self._sim.get_agent(0))
        return Observation(
            panorama=pano,
            instruction=self._episode.instruction.text,
            pose=Pose(self._recorder.position, heading),
            step=self._recorder.steps,
        )


def make_habitat_env(
    scenes_dir: str | Path,
    *,
    rgb_size: int = 224,
    depth_size: int = 256,
    semantic: bool = False,
    max_decision_steps: int = 15,
    allow_sliding: bool = True,
    gpu_device_id: int = 0,
    scene_dataset_config: str | None = None,
) -> HabitatEnv:
    """The env ``himemvln eval --env habitat --scenes-dir DIR`` runs episodes in.

    Raises MissingExtraError (with the conda command) when habitat-sim is not installed.
    """
    rig = RigConfig(rgb_size=rgb_size, depth_size=depth_size, semantic=semantic)
    return HabitatEnv(
        scenes_dir,
        rig=rig,
        max_decision_steps=max_decision_steps,
        allow_sliding=allow_sliding,
        gpu_device_id=gpu_device_id,
        scene_dataset_config=scene_dataset_config,
    )


__all__ = [
    "CONDA_INSTALL",
    "HabitatEnv",
    "build_sim_config",
    "import_habitat_sim",
    "make_habitat_env",
    "resolve_scene",
]
