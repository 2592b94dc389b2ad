"""``MeshEnv``: R2R-CE episodes in scene meshes (Matterport3D, HM3D, Replica) without habitat-sim.

The scene mesh is loaded through trimesh (:mod:`.loader`), labelled from its annotation files
when it has them (:mod:`.semantics`), rendered with the shared Embree renderer
(:class:`~himemvln.envs.raycast.MeshRenderer`: textures where the mesh has them) and walked on
the navigable grid found from the mesh itself (:mod:`.floors`): the level of an episode is
the floor under its start position, stairs included.

Motion is the house world's (:func:`himemvln.envs.grid.walk`): ``MoveTo(angle, distance)``
turns in place to ``heading + angle``, then takes ``floor(distance / 0.25)`` forward sub-steps
checked on the grid, sliding along obstacles (``allow_sliding``); slid and blocked sub-steps
count as collisions. Each position is recorded in the episode's own height convention: the
floor height there plus the offset of the episode's start above the floor under it (episodes
made on a Habitat navmesh sit ~0.18 m above a scan's floor; nDTW is 3-D), with its geodesic
distance to the goal. The offset is logged and kept as ``height_offset``.

Lighting (``lighting``): ``auto`` shows real textures unlit (scans have their light baked in)
and shades untextured meshes with lambert light on the faces' normals; ``textured`` insists on
the textures (an error for a mesh without one), ``lambert`` lights whatever the mesh shows,
``flat`` shows per-face colours unlit (textures dropped). A one-colour texture (trimesh's
placeholder for UVs without an image) is no texture (:mod:`.loader`).

Scenes: ``make_mesh_env(path)`` with a mesh file runs every episode in it; with a folder, an
episode's ``scene_id`` names its file under the folder (VLN-CE's ``mp3d/{scan}/{scan}.glb``;
a scene id without a suffix gets ``.glb``, ``.ply`` or ``.obj``).

Up axis: episodes are in Habitat's y-up frame, but habitat-sim loads a ``.glb`` stage as
z-up by default (Matterport3D's are, and it turns them), while glTF and the house world's
exports are y-up. ``up_axis="auto"`` (the default) reads the mesh as y-up and, when no floor
lies under the first episode's start that way, as z-up turned to y-up; ``"y"``/``"z"`` force
it (:func:`~himemvln.envs.mesh.axis.choose_up_axis`: the same detection as the benches and
``himemvln render``, with a warning when the axis puts the agent on a wall).
"""

from __future__ import annotations

import logging
import math
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from himemvln.core import (
    CAMERA_HEIGHT,
    DEPTH_SIZE,
    FORWARD_STEP,
    HFOV_DEG,
    MAX_DECISION_STEPS,
    MAX_DEPTH,
    NO_LABEL,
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
    heading_from_quaternion,
    wrap_angle,
)
from himemvln.envs.grid import GeodesicField, NavigableGrid, goal_field, walk
from himemvln.envs.habitat.labels import CategoryMapping
from himemvln.envs.mesh.axis import choose_up_axis
from himemvln.envs.mesh.floors import (
    FloorLayers,
    FloorSettings,
    floor_layers,
    level_grid,
    start_node,
)
from himemvln.envs.mesh.loader import MESH_SUFFIXES, UpAxis, load_surface_mesh, turn_z_up
from himemvln.envs.mesh.semantics import find_semantic_sources, scene_semantics
from himemvln.envs.raycast import CameraConfig, Lighting, MeshRenderer, RayCaster, SurfaceMesh
from himemvln.envs.recording import EpisodeRecorder
from himemvln.errors import EnvError

logger = logging.getLogger(__name__)

SceneLighting = Literal["auto", "lambert", "textured", "flat"]


@dataclass(frozen=True)
class MeshEnvConfig:
    """Settings of a :class:`MeshEnv`. The agent follows Habitat's (radius 0.1 m, height
    1.5 m, climbs 0.2 m); the camera is the Open-Nav rig."""

    rgb_size: int = RGB_SIZE
    depth_size: int = DEPTH_SIZE
    semantic: bool = True
    hfov_deg: float = HFOV_DEG
    camera_height: float = CAMERA_HEIGHT
    max_depth: float = MAX_DEPTH
    max_decision_steps: int = MAX_DECISION_STEPS
    allow_sliding: bool = True
    forward_step: float = FORWARD_STEP
    agent_radius: float = 0.1
    agent_height: float = 1.5
    max_step: float = 0.2
    max_slope_deg: float = 45.0
    grid_cell: float = 0.05
    up_axis: UpAxis | Literal["auto"] = "auto"
    lighting: SceneLighting = "auto"
    category_mapping: CategoryMapping = "mpcat40"
    start_snap: float = 0.3  # a start this close to the navigable area is moved onto it
    render_threads: int = 0
    scene_cache: int = 1  # scenes kept loaded (a Matterport scene is a few hundred MB)

    def __post_init__(self) -> None:
        if self.max_decision_steps < 1:
            raise ValueError(f"max_decision_steps must be >= 1, got {self.max_decision_steps}")
        if self.forward_step <= 0:
            raise ValueError(f"forward_step must be positive, got {self.forward_step}")
        if self.lighting not in get_args(SceneLighting):
            raise ValueError(
                f"lighting must be one of {', '.join(get_args(SceneLighting))}, "
                f"got {self.lighting!r}"
            )

    def camera(self) -> CameraConfig:
        return CameraConfig(
            self.rgb_size,
            self.depth_size,
            self.semantic,
            self.hfov_deg,
            self.camera_height,
            self.max_depth,
            self.render_threads,
        )

    def floors(self) -> FloorSettings:
        return FloorSettings(
            cell=self.grid_cell,
            agent_radius=self.agent_radius,
            agent_height=self.agent_height,
            max_step=self.max_step,
            max_slope_deg=self.max_slope_deg,
        )


NOTHING = ObjectLabel(NO_LABEL)  # id 0


def untextured(mesh: SurfaceMesh) -> SurfaceMesh:
    """The mesh with its textures dropped (per-face colours only)."""
    return SurfaceMesh(
        mesh.vertices,
        mesh.faces,
        mesh.face_colours,
        mesh.instance_ids,
        mesh.labels,
        name=mesh.name,
        normals=mesh.normals,
    )


def scene_renderer(
    mesh: SurfaceMesh,
    camera: CameraConfig,
    lighting: SceneLighting,
    *,
    where: str = "",
    caster: RayCaster | None = None,
) -> MeshRenderer:
    """The renderer of a scene mesh under one of the scene lightings (see the module doc)."""
    mode: Lighting
    if lighting == "textured":
        if not mesh.textured:
            raise EnvError(
                f"{where or mesh.name}: lighting 'textured' but the mesh has no "
                "texture image (UVs without an image, or one colour): use "
                "env.lighting auto, lambert or flat"
            )
        mode = "flat"
    elif lighting == "flat":
        mesh, mode = untextured(mesh), "flat"
    elif lighting == "lambert":
        mode = "lambert"
    else:
        mode = "flat" if mesh.textured else "lambert"
    return MeshRenderer(mesh, camera, lighting=mode, caster=caster)


def with_semantics(mesh: SurfaceMesh, path: Path, mapping: CategoryMapping) -> SurfaceMesh:
    """The mesh with instance ids and labels from the scene's annotation files, if any; id 0
    is always in the table (as in the house world)."""
    ids, labels = mesh.instance_ids, dict(mesh.labels)
    sources = None if labels else find_semantic_sources(path)  # glTF extras carry their own
    if sources is not None:
        ids, labels = scene_semantics(mesh, sources, mapping=mapping)
        logger.info("%s: %d labels from %s", path.name, len(labels), sources.labels_file.name)
    labels.setdefault(0, NOTHING)
    unknown = set(np.unique(ids).tolist()) - set(labels)
    if unknown:  # ids in the file's extras without a label entry
        ids = np.where(np.isin(ids, list(unknown)), 0, ids).astype(np.int32)
    return SurfaceMesh(
        mesh.vertices,
        mesh.faces,
        mesh.face_colours,
        ids,
        labels,
        mesh.uvs,
        mesh.texture_ids,
        mesh.textures,
        mesh.name,
    )


class MeshScene:
    """One loaded scene: the mesh, its renderer, floor candidates and level grids."""

    def __init__(
        self,
        path: Path,
        config: MeshEnvConfig,
        up_axis: UpAxis = "y",
        *,
        mesh: SurfaceMesh | None = None,
    ) -> None:
        """``mesh``: the file already loaded (y-up as read); ``up_axis`` turns it."""
        self.path = path
        self.up_axis = up_axis
        if mesh is None:
            mesh = load_surface_mesh(path, up_axis=up_axis)
        elif up_axis == "z":
            mesh = turn_z_up(mesh)
        if config.semantic:
            mesh = with_semantics(mesh, path, config.category_mapping)
        self.mesh = mesh
        self.caster = RayCaster(mesh.vertices, mesh.faces)
        self.renderer = scene_renderer(
            mesh, config.camera(), config.lighting, where=path.name, caster=self.caster
        )
        self._settings = config.floors()
        self._layers: FloorLayers | None = None
        self._levels: dict[tuple[int, int], NavigableGrid] = {}

    @property
    def labels(self) -> dict[int, ObjectLabel]:
        return dict(self.renderer.labels)

    @property
    def layers(self) -> FloorLayers:
        if self._layers is None:
            self._layers = floor_layers(self.mesh, self._settings, caster=self.caster)
        return self._layers

    def has_floor(self, position: tuple[float, float, float]) -> bool:
        """Whether a walkable floor lies under ``position`` (how the up axis is told)."""
        try:
            start_node(self.layers, position)
        except EnvError:
            return False
        return True

    def largest_level_point(self) -> tuple[float, float, float]:
        """A floor point of the largest step-connected level (a default view point)."""
        layers = self.layers
        if not len(layers.cells):
            raise EnvError(
                f"{self.path.name}: no walkable floor found (is the up axis right? "
                "--up-axis / env.up_axis)"
            )
        counts = np.bincount(layers.component)
        nodes = np.flatnonzero(layers.component == int(np.argmax(counts)))
        node = int(nodes[len(nodes) // 2])
        row, col = divmod(int(layers.cells[node]), layers.frame.shape[1])
        x, z = layers.frame.to_world(row, col)
        grid = self.level((x, float(layers.heights[node]), z))
        near = grid.nearest_navigable((x, z)) or (x, z)
        return (near[0], grid.floor_height(near), near[1])

    def level(self, position: tuple[float, float, float]) -> NavigableGrid:
        """The navigable grid of the level under ``position`` (cached per level)."""
        layers = self.layers
        node = start_node(layers, position)
        # storeys of one component (joined by stairs) overlap: the grid keeps the floor nearest
        # the start's height where they do, so it is cached per component and height band
        key = (int(layers.component[node]), int(math.floor(layers.heights[node] / 0.5)))
        grid = self._levels.get(key)
        if grid is None:
            grid = level_grid(layers, position, name=self.path.name)
            self._levels[key] = grid
        return grid

    def close(self) -> None:
        self.renderer.close()


def resolve_scene_file(root: Path, scene_id: str) -> Path:
    """The mesh file of ``scene_id`` under ``root`` (see the module doc)."""
    sid = Path(scene_id)
    bases = [root / sid, root / "mp3d" / sid]
    if len(sid.parts) > 1:
        bases.append(root / Path(*sid.parts[1:]))
    tried = []
    for base in bases:
        options = (
            [base]
            if base.suffix.lower() in MESH_SUFFIXES
            else [base.with_name(base.name + s) for s in MESH_SUFFIXES]
        )
        for p in options:
            tried.append(p)
            if p.is_file():
                return p
    raise EnvError(
        f"scene {scene_id!r}: no mesh file under {root} (tried "
        f"{', '.join(str(p) for p in tried[:6])})"
    )


class MeshEnv:
    """Scene meshes as a :class:`himemvln.envs.base.NavEnv` (see the module doc)."""

    def __init__(self, scene: str | Path, config: MeshEnvConfig | None = None) -> None:
        self.config = config or MeshEnvConfig()
        self.max_decision_steps = self.config.max_decision_steps
        self.root = Path(scene)
        if not self.root.exists():
            raise EnvError(f"{self.root}: no such scene file or folder")
        self._scenes: OrderedDict[Path, MeshScene] = OrderedDict()
        self._scene: MeshScene | None = None
        self._grid: NavigableGrid | None = None
        self._field: GeodesicField | None = None
        self._episode: Episode | None = None
        self._recorder: EpisodeRecorder | None = None
        self._obs: Observation | None = None
        self.height_offset = 0.0  # the current episode's start above the floor under it

    def scene_path(self, scene_id: str) -> Path:
        return self.root if self.root.is_file() else resolve_scene_file(self.root, scene_id)

    def scene(self, scene_id: str, start: tuple[float, float, float] | None = None) -> MeshScene:
        """The loaded scene of ``scene_id`` (cached). With ``up_axis="auto"`` the first
        episode's ``start`` tells the axis: the one that puts a floor under it (y first)."""
        path = self.scene_path(scene_id)
        hit = self._scenes.get(path)
        if hit is not None:
            self._scenes.move_to_end(path)
            return hit
        while len(self._scenes) >= max(self.config.scene_cache, 1):
            _, old = self._scenes.popitem(last=False)
            old.close()
        scene = self._load(path, start)
        self._scenes[path] = scene
        return scene

    def _load(self, path: Path, start: tuple[float, float, float] | None) -> MeshScene:
        raw = load_surface_mesh(path, up_axis="y")
        tried: dict[str, MeshScene] = {}

        def read(axis: UpAxis) -> MeshScene:
            if axis not in tried:
                tried[axis] = MeshScene(path, self.config, axis, mesh=raw)
            return tried[axis]

        fits = None if start is None else (lambda axis: read(axis).has_floor(start))
        choice = choose_up_axis(raw, self.config.up_axis, floor_under_start=fits, where=path.name)
        scene = read(choice.axis)
        for axis, other in tried.items():
            if axis != choice.axis:
                other.close()
        return scene  # no floor under the start either way: reset reports it

    # -- NavEnv -----------------------------------------------------------------------------

    def reset(self, episode: Episode, *, seed: int | None = None) -> Observation:
        """Place the agent at the start (the scene has no randomness: ``seed`` is unused)."""
        del seed
        sx, sy, sz = (float(v) for v in episode.start_position)
        scene = self.scene(episode.scene_id, (sx, sy, sz))
        where = f"{scene.path.name}: episode {episode.episode_id}"
        try:
            grid = scene.level(episode.start_position)
        except EnvError as exc:
            raise EnvError(f"{where}: start {episode.start_position}: {exc}") from exc
        x, z = self._start_on_grid(grid, episode, where)
        field, d0 = goal_field(grid, episode, where, (x, z))
        if field is not None:
            gx, gy, gz = episode.goal_position
            if abs(grid.floor_height((gx, gz), gy) - gy) > 1.0:
                logger.warning("%s: the goal (y=%.2f) is not on the start's level", where, gy)
        self._scene, self._grid, self._field, self._episode = scene, grid, field, episode
        # the episode's height convention: its start's height above the floor under it
        self.height_offset = float(episode.start_position[1]) - grid.floor_height((x, z))
        if abs(self.height_offset) > 0.01:
            logger.info(
                "%s: positions recorded %.3f m above the mesh floor (the start's height)",
                where,
                self.height_offset,
            )
        self._heading = heading_from_quaternion(episode.start_rotation)
        self._recorder = EpisodeRecorder(
            episode.episode_id, self._position(x, z), d0, self._heading, self.max_decision_steps
        )
        self._obs = self._observe()
        return self._obs

    def _start_on_grid(
        self, grid: NavigableGrid, episode: Episode, where: str
    ) -> tuple[float, float]:
        x, _, z = (float(v) for v in episode.start_position)
        if grid.is_navigable((x, z)):
            return x, z
        near = grid.nearest_navigable((x, z))
        if near is None or math.dist(near, (x, z)) > self.config.start_snap:
            hint = (
                f"; the nearest navigable point is {math.dist(near, (x, z)):.2f} m away"
                if near
                else ""
            )
            raise EnvError(f"{where}: start ({x:.2f}, {z:.2f}) is off the navigable area{hint}")
        return near

    def _position(self, x: float, z: float) -> tuple[float, float, float]:
        """A recorded position: the floor of the current level, plus the episode's offset."""
        assert self._grid is not None
        return (x, self._grid.floor_height((x, z)) + self.height_offset, z)

    def _observe(self) -> Observation:
        assert self._scene is not None and self._recorder is not None and self._episode is not None
        pos = self._recorder.position
        floor = (pos[0], pos[1] - self.height_offset, pos[2])  # the camera stands on the mesh
        pano = self._scene.renderer.render(floor, self._heading)
        return Observation(
            panorama=pano,
            instruction=self._episode.instruction.text,
            pose=Pose(pos, self._heading),
            step=self._recorder.steps,
        )

    def step(self, action: Action) -> StepResult:
        if self._recorder is None or self._grid is None:
            raise EnvError("MeshEnv.step before reset: call reset(episode) first")
        rec = self._recorder
        rec.check_running()
        if isinstance(action, Stop):
            rec.add_stop(self._heading)
            assert self._obs is not None
            self._obs = Observation(
                self._obs.panorama,
                self._obs.instruction,
                Pose(rec.position, self._heading),
                rec.steps,
            )
            return StepResult(self._obs, stopped=True, truncated=False)
        if not isinstance(action, MoveTo):
            raise EnvError(f"MeshEnv.step takes MoveTo or Stop, got {type(action).__name__}")
        if (
            not (math.isfinite(action.angle) and math.isfinite(action.distance))
            or action.distance < 0
        ):
            raise EnvError(f"invalid MoveTo(angle={action.angle}, distance={action.distance})")
        self._heading = wrap_angle(self._heading + action.angle)
        here = (rec.position[0], rec.position[2])
        n = int(math.floor(action.distance / self.config.forward_step + 1e-6))
        moved = walk(
            self._grid,
            here,
            self._heading,
            n,
            forward_step=self.config.forward_step,
            allow_sliding=self.config.allow_sliding,
        )
        positions = [self._position(px, pz) for px, pz in moved.points]
        field = self._field
        distances = [field.distance_at(p) if field is not None else math.nan for p in moved.points]
        rec.add_move(positions, distances, moved.collisions, self._heading)
        self._obs = self._observe()
        return StepResult(
            self._obs,
            stopped=False,
            truncated=rec.truncated,
            collided=moved.collided,
            forward_steps_taken=len(positions),
        )

    def trajectory(self) -> TrajectoryRecord:
        if self._recorder is None:
            raise EnvError("MeshEnv.trajectory before reset: call reset(episode) first")
        return self._recorder.record()

    @property
    def grid(self) -> NavigableGrid | None:
        """The navigable grid of the current episode's level."""
        return self._grid

    def is_navigable(self, point: tuple[float, ...]) -> bool:
        """Whether the agent may stand at a world point ``(x, y, z)`` or ``(x, z)`` of the
        current episode's level (the grid walks use; y is not checked)."""
        if self._grid is None:
            raise EnvError("MeshEnv.is_navigable before reset: call reset(episode) first")
        x, z = (point[0], point[2]) if len(point) == 3 else (point[0], point[1])
        return bool(self._grid.is_navigable((float(x), float(z))))

    def close(self) -> None:
        for scene in self._scenes.values():
            scene.close()
        self._scenes.clear()
        self._scene = self._grid = self._field = None
        self._recorder = None
        self._episode = None


def make_mesh_env(scene_path_or_dir: str | Path, **options: Any) -> MeshEnv:
    """The env ``himemvln eval --env mesh --scenes-dir PATH`` runs episodes in; ``options``
    are MeshEnvConfig's fields (the ``env`` section of an eval config)."""
    return MeshEnv(scene_path_or_dir, MeshEnvConfig(**options))


__all__ = [
    "MeshEnv",
    "MeshEnvConfig",
    "MeshScene",
    "SceneLighting",
    "make_mesh_env",
    "resolve_scene_file",
    "scene_renderer",
    "untextured",
]
