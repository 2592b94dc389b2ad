"""``HouseEnv``: the ``NavEnv`` adapter of the embedded house world.

An episode's ``scene_id`` is ``house/<house_id>``; the env asks its spec provider for that
house (a mapping or a callable, e.g. :func:`house_spec_provider` over a folder of spec files),
builds the mesh, the renderer and the navigation grid once, and caches a few scenes.

Motion follows the ARCHITECTURE conventions: ``MoveTo(angle, distance)`` turns in place to
``heading + angle`` and then takes ``floor(distance / forward_step)`` forward sub-steps. Each
sub-step is checked on the navigation grid (the straight segment must stay navigable). A
blocked sub-step slides when ``allow_sliding`` is on: the step is projected onto the x and z
axes and the longer free projection is taken (the grid is axis-aligned, so this slides along
walls and furniture); a sub-step that cannot move at all ends the move's forward motion, since
repeating it from the same pose would be blocked the same way. Every sub-step that moved is
recorded, with its geodesic distance to the goal. Slid and blocked sub-steps count as
collisions.

``max_decision_steps`` (default 15) caps the decision steps (moves and STOP) of an episode;
the step that reaches it returns ``truncated``. Open-Nav and HiMemVLN evaluate their
zero-shot LLM navigators with a cap of this order (a few tens of LLM calls per episode are
what their budget allows); raise it for agents that take many short moves.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from himemvln.core import (
    CAMERA_HEIGHT,
    DEPTH_SIZE,
    FORWARD_STEP,
    HFOV_DEG,
    MAX_DECISION_STEPS,
    MAX_DEPTH,
    RGB_SIZE,
    Action,
    Episode,
    MoveTo,
    Observation,
    Pose,
    StepResult,
    Stop,
    TrajectoryRecord,
    heading_from_quaternion,
    wrap_angle,
)
from himemvln.envs.grid import goal_field, walk
from himemvln.envs.house.mesh import build_mesh
from himemvln.envs.house.navgrid import GeodesicField, NavGrid
from himemvln.envs.house.spec import HouseSpec
from himemvln.envs.house.surfaces import house_renderer
from himemvln.envs.raycast import CameraConfig
from himemvln.errors import EnvError, HiMemVLNError

SCENE_PREFIX = "house/"
SpecProvider = Callable[[str], HouseSpec] | Mapping[str, HouseSpec]


@dataclass(frozen=True)
class HouseEnvConfig:
    """Settings of a :class:`HouseEnv` (the camera defaults are the Open-Nav rig)."""

    rgb_size: int = RGB_SIZE
    depth_size: int = DEPTH_SIZE
    semantic: bool = True
    hfov_deg: float = HFOV_DEG
    camera_height: float = CAMERA_HEIGHT
    max_depth: float = MAX_DEPTH
    max_decision_steps: int = MAX_DECISION_STEPS
    allow_sliding: bool = True
    agent_radius: float = 0.18
    forward_step: float = FORWARD_STEP
    grid_cell: float = 0.05
    render_threads: int = 0  # 0: min(2, cpu count)
    scene_cache: int = 4  # scenes (mesh + renderer + grid) kept in memory

    def __post_init__(self) -> None:
        if self.max_decision_steps < 1:
            raise ValueError(f"max_decision_steps must be >= 1, got {self.max_decision_steps}")
        if self.forward_step <= 0:
            raise ValueError(f"forward_step must be positive, got {self.forward_step}")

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


def house_id_of(scene_id: str, *, episode: object | None = None) -> str:
    """``"house/<id>"`` -> ``"<id>"``; anything else raises EnvError."""
    if (
        not isinstance(scene_id, str)
        or not scene_id.startswith(SCENE_PREFIX)
        or len(scene_id) == len(SCENE_PREFIX)
    ):
        where = f"episode {episode}: " if episode is not None else ""
        raise EnvError(
            f"{where}scene_id {scene_id!r} is not a house scene; the house env "
            f"reads scene ids of the form 'house/<house_id>'"
        )
    return scene_id[len(SCENE_PREFIX) :]


def house_spec_provider(spec_dir: str | Path) -> Callable[[str], HouseSpec]:
    """A spec provider reading ``<spec_dir>/<house_id>.json`` (errors name the file)."""
    root = Path(spec_dir)

    def load(house_id: str) -> HouseSpec:
        path = root / f"{house_id}.json"
        if not path.is_file():
            raise EnvError(
                f"{path}: no spec for house {house_id!r} (scene 'house/{house_id}'); expected "
                f"<spec_dir>/<house_id>.json in {root} — write one with HouseSpec.save or "
                "'himemvln episodes generate'"
            )
        spec = HouseSpec.load(path)
        if spec.house_id != house_id:
            raise EnvError(
                f"{path}: field 'house_id' is {spec.house_id!r}, but the file name "
                f"says {house_id!r}; rename the file or fix the field"
            )
        return spec

    return load


class HouseScene:
    """One loaded house: its spec, mesh renderer and navigation grid."""

    def __init__(self, spec: HouseSpec, config: HouseEnvConfig) -> None:
        self.spec = spec
        self.mesh = build_mesh(spec)
        self.renderer = house_renderer(self.mesh, config.camera())
        self.grid = NavGrid(spec, agent_radius=config.agent_radius, cell=config.grid_cell)

    def close(self) -> None:
        self.renderer.close()


class HouseEnv:
    """The embedded simulator as a :class:`himemvln.envs.base.NavEnv` (see the module doc)."""

    def __init__(self, spec_provider: SpecProvider, config: HouseEnvConfig | None = None) -> None:
        self.config = config or HouseEnvConfig()
        self.max_decision_steps = self.config.max_decision_steps
        self._provider = spec_provider
        self._scenes: OrderedDict[str, HouseScene] = OrderedDict()
        self._episode: Episode | None = None
        self._scene: HouseScene | None = None
        self._field: GeodesicField | None = None
        self._done = True

    # -- scenes -----------------------------------------------------------------------------

    def _spec(self, house_id: str) -> HouseSpec:
        provider = self._provider
        if isinstance(provider, Mapping):
            for key in (house_id, SCENE_PREFIX + house_id):
                if key in provider:
                    return provider[key]
            known = ", ".join(sorted(map(str, provider))[:10])
            raise EnvError(f"no spec for house {house_id!r}; the provided mapping has: {known}")
        try:
            return provider(house_id)
        except HiMemVLNError:
            raise
        except (KeyError, OSError, ValueError) as exc:
            raise EnvError(f"house {house_id!r}: the spec provider failed ({exc})") from exc

    def scene(self, scene_id: str) -> HouseScene:
        """The loaded scene for ``house/<id>`` (cached)."""
        house_id = house_id_of(scene_id)
        hit = self._scenes.get(house_id)
        if hit is not None:
            self._scenes.move_to_end(house_id)
            return hit
        scene = HouseScene(self._spec(house_id), self.config)
        self._scenes[house_id] = scene
        while len(self._scenes) > max(self.config.scene_cache, 1):
            _, old = self._scenes.popitem(last=False)
            if old is not self._scene:
                old.close()
        return scene

    # -- NavEnv -----------------------------------------------------------------------------

    def reset(self, episode: Episode, *, seed: int | None = None) -> Observation:
        """Place the agent at the start. The house world has no randomness, so ``seed`` only
        exists for the protocol: the same episode always gives the same observation."""
        del seed
        house_id = house_id_of(episode.scene_id, episode=episode.episode_id)
        scene = self.scene(episode.scene_id)
        grid = scene.grid
        x, y, z = (float(v) for v in episode.start_position)
        where = f"house {house_id}: episode {episode.episode_id}"
        if abs(y) > 0.5:
            raise EnvError(
                f"{where}: start position ({x:.3f}, {y:.3f}, {z:.3f}) is not on the "
                "floor; house floors are at y = 0"
            )
        if not grid.is_navigable((x, z)):
            near = grid.nearest_navigable((x, z))
            hint = (
                (
                    f"; the nearest navigable point is ({near[0]:.2f}, 0, {near[1]:.2f}), "
                    f"{math.dist(near, (x, z)):.2f} m away"
                )
                if near
                else ""
            )
            room = grid.room_at((x, z))
            inside = (
                f" (in room {room}: {scene.spec.room(room).kind})"
                if room is not None
                else " (outside every room)"
            )
            raise EnvError(
                f"{where}: start position ({x:.3f}, {y:.3f}, {z:.3f}){inside} is off "
                f"the navigable area{hint}"
            )
        field, d0 = goal_field(grid, episode, where, (x, z))
        self._episode, self._scene, self._field = episode, scene, field
        self._x, self._z = x, z
        self._heading = heading_from_quaternion(episode.start_rotation)
        self._positions: list[tuple[float, float, float]] = [(x, 0.0, z)]
        self._geodesic: list[float] = [d0]
        self._decisions: list[int] = [0]
        self._headings: list[float] = []
        self._collisions = 0
        self._steps = 0
        self._stopped = self._truncated = False
        self._done = False
        self._obs = self._observe()
        return self._obs

    def _observe(self) -> Observation:
        assert self._scene is not None and self._episode is not None
        pano = self._scene.renderer.render((self._x, 0.0, self._z), self._heading)
        return Observation(
            panorama=pano,
            instruction=self._episode.instruction.text,
            pose=self.pose,
            step=self._steps,
        )

    @property
    def pose(self) -> Pose:
        return Pose((self._x, 0.0, self._z), self._heading)

    def step(self, action: Action) -> StepResult:
        if self._episode is None:
            raise EnvError("HouseEnv.step before reset: call reset(episode) first")
        if self._done:
            raise EnvError(
                f"episode {self._episode.episode_id} is over (stopped or truncated); "
                "call reset(episode) to start another"
            )
        if isinstance(action, Stop):
            self._stopped = True
            self._finish_decision()
            self._done = True
            self._obs = Observation(
                self._obs.panorama, self._obs.instruction, self.pose, self._steps
            )
            return StepResult(self._obs, stopped=True, truncated=False)
        if not isinstance(action, MoveTo):
            raise EnvError(f"HouseEnv.step takes MoveTo or Stop, got {type(action).__name__}")
        if (
            not (math.isfinite(action.angle) and math.isfinite(action.distance))
            or action.distance < 0
        ):
            raise EnvError(
                f"invalid MoveTo(angle={action.angle}, distance={action.distance}): "
                "angle must be finite and distance finite and >= 0"
            )
        self._heading = wrap_angle(self._heading + action.angle)
        n = int(math.floor(action.distance / self.config.forward_step + 1e-6))
        collided, taken = self._walk(n)
        self._finish_decision()
        self._truncated = self._steps >= self.max_decision_steps
        self._done = self._truncated
        self._obs = self._observe()
        return StepResult(
            self._obs,
            stopped=False,
            truncated=self._truncated,
            collided=collided,
            forward_steps_taken=taken,
        )

    def _walk(self, n: int) -> tuple[bool, int]:
        """``n`` forward sub-steps on the grid (the shared motion model,
        :func:`himemvln.envs.grid.walk`), recording each with its geodesic distance."""
        assert self._scene is not None
        field = self._field
        moved = walk(
            self._scene.grid,
            (self._x, self._z),
            self._heading,
            n,
            forward_step=self.config.forward_step,
            allow_sliding=self.config.allow_sliding,
        )
        self._collisions += moved.collisions
        for x, z in moved.points:
            self._positions.append((x, 0.0, z))
            self._geodesic.append(field.distance_at((x, z)) if field is not None else math.nan)
        if moved.points:
            self._x, self._z = moved.points[-1]
        return moved.collided, len(moved.points)

    def _finish_decision(self) -> None:
        self._steps += 1
        self._decisions.append(len(self._positions) - 1)
        self._headings.append(self._heading)

    def trajectory(self) -> TrajectoryRecord:
        if self._episode is None:
            raise EnvError("HouseEnv.trajectory before reset: call reset(episode) first")
        return TrajectoryRecord(
            episode_id=self._episode.episode_id,
            positions=tuple(self._positions),
            geodesic_distances=tuple(self._geodesic),
            stopped=self._stopped,
            collisions=self._collisions,
            steps=self._steps,
            decision_indices=tuple(self._decisions),
            headings=tuple(self._headings),
            truncated=self._truncated,
        )

    def geodesic_distance(self, position: tuple[float, ...]) -> float:
        """Geodesic distance from a position to the current episode's goal."""
        if self._episode is None:
            raise EnvError("HouseEnv.geodesic_distance before reset")
        if self._field is None:
            raise EnvError(f"episode {self._episode.episode_id} has no goal (an unscored split)")
        return self._field.distance_at(position)

    def is_navigable(self, point: tuple[float, ...]) -> bool:
        """Whether the agent may stand at a world point ``(x, y, z)`` or ``(x, z)`` of the
        current episode's house (the grid its walks use)."""
        if self._scene is None:
            raise EnvError("HouseEnv.is_navigable before reset: call reset(episode) first")
        return bool(self._scene.grid.is_navigable(point))

    def close(self) -> None:
        for scene in self._scenes.values():
            scene.close()
        self._scenes.clear()
        self._scene = None
        self._episode = None
        self._done = True


def make_house_env(spec_dir: str | Path, **options: Any) -> HouseEnv:
    """The env ``himemvln eval --env house`` runs episodes in: the house specs of
    ``spec_dir``; ``options`` are HouseEnvConfig's fields (the ``env`` section)."""
    return HouseEnv(house_spec_provider(spec_dir), HouseEnvConfig(**options))
