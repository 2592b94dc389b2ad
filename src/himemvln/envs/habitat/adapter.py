"""``HabitatEnv``: the ``NavEnv`` protocol over habitat-sim, for paper-comparable R2R-CE runs.

The simulator side lives in :mod:`.sidecar` (one file, Python 3.6+, so it also runs in
VLN-CE's habitat-sim 0.1.7 environment); this class reaches it through a
:class:`~.client.HabitatBackend`: in this process, or a sidecar over a local socket. Either
way the episode logic is here and the simulator calls are the sidecar's, so both modes give
the same trajectory for the same episode and seed.

Setup as Discrete-Continuous-VLN's task config: the panorama rig of :mod:`.sensors` on agent
0, a cylinder of radius 0.1 m and height 1.5 m (habitat-lab's defaults that VLN-CE keeps), a
``move_forward`` action of 0.25 m with ``allow_sliding`` on. An episode's scene is
``{scenes_dir}/{episode.scene_id}`` (VLN-CE's layout: ``mp3d/{scan}/{scan}.glb``, with the
``.navmesh``, ``.house`` and ``_semantic.ply`` beside it). habitat-lab is not needed: the
task logic (MoveTo, metrics) is ours.

``MoveTo(angle, distance)`` is Discrete-Continuous-VLN's ``MoveHighToLowActionEval``: set the
rotation to ``heading + angle`` in place, then ``floor(distance / 0.25)`` ``move_forward``
steps, recording each position, whether it collided and its geodesic distance to the goal.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from himemvln.core import (
    DEPTH_SIZE,
    FORWARD_STEP,
    MAX_DECISION_STEPS,
    RGB_SIZE,
    Action,
    Episode,
    MoveTo,
    ObjectLabel,
    Observation,
    Pose,
    StepResult,
    Stop,
    TrajectoryRecord,
    Vec3,
    heading_from_quaternion,
    quaternion_from_heading,
)
from himemvln.envs.habitat.client import (
    HabitatBackend,
    SidecarClient,
    local_backend,
    spawn_sidecar,
)
from himemvln.envs.habitat.labels import CategoryMapping, labels_from_records
from himemvln.envs.habitat.sensors import RigConfig, panorama_from_views, sensor_specs
from himemvln.envs.habitat.sidecar import TOKEN_ENV
from himemvln.envs.recording import EpisodeRecorder
from himemvln.errors import ConfigError, EnvError

logger = logging.getLogger(__name__)

AGENT_RADIUS = 0.1
AGENT_HEIGHT = 1.5
# A start farther than this from the navmesh is not on it: the agent's radius (it stands on
# the mesh up to its own size). Not tuned: R2R-CE starts are navmesh points.
START_TOLERANCE = AGENT_RADIUS
# How far above or below a point the navmesh may lie for is_navigable: habitat-sim's own
# default max_y_delta (not tuned). A landing point up or down a flight of stairs farther
# than this from the agent's height counts as off the floor.
NAVIGABLE_Y_DELTA = 0.5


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


def _vec3(v: Any) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _distance(d: float | None) -> float:
    return math.inf if d is None else float(d)  # the sidecar sends null for "no path"


class HabitatEnv:
    """R2R-CE episodes in habitat-sim (see the module doc)."""

    def __init__(
        self,
        scenes_dir: str | Path,
        *,
        backend: HabitatBackend | None = None,
        rig: RigConfig | None = None,
        max_decision_steps: int = MAX_DECISION_STEPS,
        allow_sliding: bool = True,
        gpu_device_id: int = 0,
        scene_dataset_config: str | None = None,
        category_mapping: CategoryMapping = "mpcat40",
        semantic_background_id: int | None = 0,
        start_tolerance: float = START_TOLERANCE,
        navigable_y_delta: float = NAVIGABLE_Y_DELTA,
    ) -> None:
        self.scenes_dir = Path(scenes_dir)
        self.rig = rig or RigConfig()
        self.max_decision_steps = int(max_decision_steps)
        self.allow_sliding = allow_sliding
        self.gpu_device_id = int(gpu_device_id)
        self.scene_dataset_config = scene_dataset_config
        self.category_mapping: CategoryMapping = category_mapping
        # habitat-sim clears semantic images to id 0, which Matterport also gives object 0
        self.semantic_background_id = semantic_background_id
        self.start_tolerance = float(start_tolerance)
        self.navigable_y_delta = float(navigable_y_delta)
        self.backend: HabitatBackend = backend if backend is not None else local_backend()
        self.reconfigurations = 0  # scene switches done with Simulator.reconfigure
        self._sensors = [dataclasses.asdict(s) for s in sensor_specs(self.rig)]
        self._scene: Path | None = None
        self._labels: dict[int, ObjectLabel] = {}
        self._episode: Episode | None = None
        self._recorder: EpisodeRecorder | None = None
        self._rotation: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
        self._closed = False

    @property
    def where(self) -> str:
        return self.backend.where

    @property
    def simulator_info(self) -> dict[str, Any]:
        """What simulates: habitat-sim's version and API, and the Python and numpy it runs in
        (a run's numbers depend on them)."""
        return dict(self.backend.info)

    # -- scene ------------------------------------------------------------------------------

    def _open_scene(self, scene: Path) -> None:
        if self._scene == scene:
            return
        logger.info("habitat: loading scene %s (%s, %s)", scene, self.where, self.simulator_info)
        result, _ = self.backend.call(
            "open_scene",
            scene=str(scene),
            sensors=self._sensors,
            agent={"radius": AGENT_RADIUS, "height": AGENT_HEIGHT, "forward_step": FORWARD_STEP},
            allow_sliding=bool(self.allow_sliding),
            gpu_device_id=self.gpu_device_id,
            scene_dataset_config=self.scene_dataset_config,
            category_mapping=self.category_mapping,
        )
        self.reconfigurations += bool(result.get("reconfigured"))
        self._scene = scene
        self._labels = {}
        if self.rig.semantic:
            self._labels = labels_from_records(
                result.get("objects") or [], background_id=self.semantic_background_id
            )
            if not self._labels:
                logger.warning("habitat: scene %s has no semantic annotations", scene)

    # -- NavEnv -----------------------------------------------------------------------------

    def reset(self, episode: Episode, *, seed: int | None = None) -> Observation:
        if self._closed:
            raise EnvError("HabitatEnv.reset() after close(): build a new env")
        self._recorder, self._episode = None, None  # a failed reset leaves no episode running
        self._open_scene(resolve_scene(self.scenes_dir, episode.scene_id))
        if seed is not None:
            self.backend.call("seed", seed=int(seed))
        placed, _ = self.backend.call(
            "place", position=list(episode.start_position), rotation=list(episode.start_rotation)
        )
        self._check_start(episode, placed)
        start = _vec3(placed["position"])
        self._rotation = tuple(placed["rotation"])
        distance, _ = self.backend.call(
            "distance", position=list(start), goals=self._goals(episode)
        )
        self._episode = episode
        self._recorder = EpisodeRecorder(
            episode.episode_id,
            start,
            _distance(distance["distance"]),
            self._heading(),
            self.max_decision_steps,
        )
        return self._observe()

    def _check_start(self, episode: Episode, placed: dict[str, Any]) -> None:
        """An error naming the episode when its start is off the navmesh (set_state does not
        snap, so a wrong scene or a bad start would otherwise walk from nowhere)."""
        if placed.get("navigable"):
            return
        snapped = placed.get("snapped")
        off = math.inf if snapped is None else math.dist(snapped, episode.start_position)
        if off > self.start_tolerance:
            if snapped is None:
                near = "no navmesh near it"
            else:
                near = f"the nearest navigable point {_vec3(snapped)} is {off:.2f} m away"
            raise EnvError(
                f"episode {episode.episode_id}: the start {episode.start_position} is off the "
                f"navmesh of {episode.scene_id} ({near}; tolerance {self.start_tolerance} m): is "
                "it the right scene, and its .navmesh the one built for radius 0.1 m?"
            )
        logger.info(
            "episode %s: start %.3f m off the navmesh (within %.2f m), kept as given",
            episode.episode_id,
            off,
            self.start_tolerance,
        )

    def step(self, action: Action) -> StepResult:
        rec = self._running()
        if isinstance(action, Stop):
            rec.add_stop(self._heading())
            return StepResult(self._observe(), stopped=True, truncated=False)
        if not isinstance(action, MoveTo):
            raise TypeError(f"HabitatEnv.step takes MoveTo or Stop, got {action!r}")
        assert self._episode is not None
        heading = self._heading() + float(action.angle)
        goals = self._goals(self._episode)
        calls: list[dict[str, Any]] = [
            {"op": "set_rotation", "args": {"rotation": list(quaternion_from_heading(heading))}}
        ]
        if action.forward_steps:
            calls.append({"op": "forward", "args": {"steps": action.forward_steps, "goals": goals}})
        calls.append({"op": "render", "args": {}})
        # one round trip per decision step: turn, forward steps, render
        out, views = self.backend.call("batch", calls=calls)
        results = out["results"]
        self._rotation = tuple(results[0]["rotation"])
        moved = results[1] if action.forward_steps else {}
        positions = [_vec3(p) for p in moved.get("positions", [])]
        collided = [bool(c) for c in moved.get("collided", [])]
        distances = [_distance(d) for d in moved.get("distances", [])]
        rec.add_move(positions, distances, sum(collided), heading)
        return StepResult(
            self._observe(views),
            stopped=False,
            truncated=rec.truncated,
            collided=any(collided),
            forward_steps_taken=len(positions),
        )

    def is_navigable(self, point: Sequence[float]) -> bool:
        """Whether the agent may stand at a world point ``(x, y, z)`` or ``(x, z)`` of the
        current scene: habitat-sim's ``pathfinder.is_navigable`` (a navmesh polygon under the
        point within ``navigable_y_delta`` of its height; ``(x, z)`` is taken at the agent's
        current height), so ``agent.navigable_candidates`` works here as in the mesh env."""
        if self._recorder is None:
            raise EnvError("HabitatEnv.is_navigable() before reset(): no scene is open")
        if len(point) == 2:
            point = (point[0], self._recorder.position[1], point[1])
        elif len(point) != 3:
            raise EnvError(f"HabitatEnv.is_navigable takes (x, y, z) or (x, z), got {point!r}")
        out, _ = self.backend.call(
            "is_navigable",
            points=[[float(v) for v in point]],
            max_y_delta=self.navigable_y_delta,
        )
        return bool(out["navigable"][0])

    def trajectory(self) -> TrajectoryRecord:
        if self._recorder is None:
            raise EnvError("HabitatEnv.trajectory() before reset(): no episode has started")
        return self._recorder.record()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.backend.close()
        self._scene = None
        self._recorder = None
        self._episode = None

    # -- helpers ----------------------------------------------------------------------------

    @staticmethod
    def _goals(episode: Episode) -> list[list[float]]:
        # the metrics' goal: R2R-CE episodes have one, and the distances are to goals[0]
        return [list(episode.goal_position)]

    def _heading(self) -> float:
        return heading_from_quaternion(self._rotation)

    def _running(self) -> EpisodeRecorder:
        if self._recorder is None:
            raise EnvError("HabitatEnv.step() before reset(): no episode has started")
        self._recorder.check_running()
        return self._recorder

    def _observe(self, views: Mapping[str, np.ndarray] | None = None) -> Observation:
        assert self._recorder is not None and self._episode is not None
        if views is None:
            _, views = self.backend.call("render")
        pano = panorama_from_views(views, self.rig, self._labels)
        return Observation(
            panorama=pano,
            instruction=self._episode.instruction.text,
            pose=Pose(self._recorder.position, self._heading()),
            step=self._recorder.steps,
        )


def make_backend(
    *, habitat_python: str | None = None, habitat_server: str | None = None
) -> HabitatBackend:
    """In-process habitat-sim, a sidecar started with ``habitat_python``, or a running one."""
    if habitat_python and habitat_server:
        raise ConfigError(
            "env.habitat_python starts a sidecar and env.habitat_server uses a running one: "
            "set one of them"
        )
    if habitat_server:
        return SidecarClient(habitat_server, token=os.environ.get(TOKEN_ENV))
    if habitat_python:
        return spawn_sidecar(habitat_python)
    return local_backend()


def make_habitat_env(
    scenes_dir: str | Path,
    *,
    rgb_size: int = RGB_SIZE,
    depth_size: int = DEPTH_SIZE,
    semantic: bool = False,
    max_decision_steps: int = MAX_DECISION_STEPS,
    allow_sliding: bool = True,
    gpu_device_id: int = 0,
    scene_dataset_config: str | None = None,
    habitat_python: str | None = None,
    habitat_server: str | None = None,
) -> HabitatEnv:
    """The env ``himemvln eval --env habitat --scenes-dir DIR`` runs episodes in.

    In-process unless ``habitat_python`` (start a sidecar in that Python) or
    ``habitat_server`` (``unix:///path`` or ``tcp://127.0.0.1:PORT`` of a running one; the
    token from ``$HIMEMVLN_HABITAT_TOKEN``). Raises MissingExtraError (naming both ways) when
    in-process habitat-sim is not installed.
    """
    rig = RigConfig(rgb_size=rgb_size, depth_size=depth_size, semantic=semantic)
    backend = make_backend(habitat_python=habitat_python, habitat_server=habitat_server)
    return HabitatEnv(
        scenes_dir,
        backend=backend,
        rig=rig,
        max_decision_steps=max_decision_steps,
        allow_sliding=allow_sliding,
        gpu_device_id=gpu_device_id,
        scene_dataset_config=scene_dataset_config,
    )


__all__ = [
    "AGENT_HEIGHT",
    "AGENT_RADIUS",
    "NAVIGABLE_Y_DELTA",
    "START_TOLERANCE",
    "HabitatEnv",
    "make_backend",
    "make_habitat_env",
    "resolve_scene",
]
