"""A strict habitat-sim double, one variant per API version (test double only).

Imported as ``habitat_sim`` (the sidecar tests put this folder on the subprocess's
PYTHONPATH), it builds the variant named by ``$HABITAT_SIM_DOUBLE_VERSION`` (default 0.3.4);
in-process tests call :func:`make` for a variant as a module object.

Strict where the real bindings are loose: every spec and configuration class has exactly the
fields of that version's bindings and raises ``AttributeError`` on any other name (pybind's
``py::dynamic_attr()`` would silently keep e.g. ``hfov`` on a 0.1.7 ``SensorSpec``, where the
camera never reads it). The fields follow the habitat-sim sources:

* 0.1.7 (VLN-CE's): ``SensorSpec`` with ``parameters["hfov"]`` (a string), no
  ``CameraSensorSpec``; ``SimulatorConfiguration.scene_id``, no ``scene_dataset_config_file``.
* 0.2.5 / 0.3.x: ``CameraSensorSpec`` with ``hfov`` and ``sensor_subtype``;
  ``SimulatorConfiguration.scene_id`` and ``scene_dataset_config_file``.

Behaviour as habitat-sim's: ``agent.set_state`` does not snap to the navmesh;
``move_forward`` moves by the configured amount through the move filter (sliding along walls
when ``allow_sliding``, else staying put) and returns whether it collided; ``find_path`` snaps
both ends to the navmesh and gives ``inf`` (and ``False``) when no path joins them;
``snap_point`` gives NaNs off every island; colour cameras return RGBA uint8, depth cameras
float32 metres ``[H, W]`` (0 where nothing is hit), semantic cameras uint32 ids whose
background (nothing hit) is 0 — which is also the index of the scene's object 0.

The world: a room (x in [-2, 4], z in [-2, 2], floor y = 0) and a second island (x in
[8, 10], z in [-1, 1]) no path reaches, both already eroded by the agent radius as a navmesh
is; walls 2.5 m high. The renderer casts one ray per image column against the room's walls.
"""

import math
import os
import sys
import types

import numpy as np

DEFAULT_VERSION = "0.3.4"
VERSIONS = ("0.1.7", "0.2.5", "0.3.3", "0.3.4")
ISLANDS = ((-2.0, 4.0, -2.0, 2.0), (8.0, 10.0, -1.0, 1.0))  # x0, x1, z0, z1 (navigable)
WALL_MARGIN = 0.1  # the navmesh is eroded by the agent radius: walls stand this far out
WALL_HEIGHT = 2.5
WALL_IDS = (3, 4, 5, 6)  # semantic ids of the -z, +x, +z, -x walls
CHAIR_ID = 7


class Strict:
    """Only the names in ``__slots__`` can be set; defaults come from ``_defaults``."""

    __slots__ = ()
    _defaults = {}

    def __init__(self, **kw):
        for name in self.__all_slots():
            value = self._defaults.get(name)
            setattr(self, name, value() if callable(value) else value)
        for name, value in kw.items():
            setattr(self, name, value)

    @classmethod
    def __all_slots(cls):
        names = []
        for klass in reversed(cls.__mro__):
            names.extend(getattr(klass, "__slots__", ()))
        return names


class Quaternion:
    """numpy-quaternion's attribute names."""

    __slots__ = ("w", "x", "y", "z")

    def __init__(self, w, x, y, z):
        self.w, self.x, self.y, self.z = float(w), float(x), float(y), float(z)


def _as_quaternion(rotation):
    if isinstance(rotation, Quaternion):
        return Quaternion(rotation.w, rotation.x, rotation.y, rotation.z)
    q = [float(v) for v in rotation]  # quat_from_coeffs: [x, y, z, w]
    if len(q) != 4:
        raise ValueError(f"rotation must be a quaternion or [x, y, z, w], got {rotation!r}")
    if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-5:
        raise ValueError(f"rotation {rotation!r} is not a unit quaternion")
    return Quaternion(q[3], q[0], q[1], q[2])


def _yaw(q):
    """Heading of a pure-yaw quaternion (0 = looking along -z, CCW positive)."""
    return 2.0 * math.atan2(q.y, q.w)


def _island(p):
    for i, (x0, x1, z0, z1) in enumerate(ISLANDS):
        if x0 <= p[0] <= x1 and z0 <= p[2] <= z1:
            return i
    return None


def _clamp(p, island):
    x0, x1, z0, z1 = ISLANDS[island]
    return np.array([min(max(p[0], x0), x1), 0.0, min(max(p[2], z0), z1)], np.float32)


def make(version=DEFAULT_VERSION):  # noqa: C901 - one closure per version
    """The ``habitat_sim`` module of one version, as a fresh module object."""
    if version not in VERSIONS:
        raise ValueError(f"no double for habitat-sim {version} (have {VERSIONS})")
    legacy = version == "0.1.7"
    mod = types.ModuleType("habitat_sim")
    mod.__version__ = version
    mod.log = []  # what the simulators did, for the tests

    class SensorType:
        NONE, COLOR, DEPTH, SEMANTIC = "NONE", "COLOR", "DEPTH", "SEMANTIC"

    class SensorSubType:
        NONE, PINHOLE, ORTHOGRAPHIC = "NONE", "PINHOLE", "ORTHOGRAPHIC"

    _sensor_defaults = {
        "uuid": "",
        "sensor_type": SensorType.COLOR,
        "sensor_subtype": SensorSubType.PINHOLE,
        "position": lambda: [0.0, 1.5, 0.0],
        "orientation": lambda: [0.0, 0.0, 0.0],
        "resolution": lambda: [128, 128],
        "channels": 4,
        "noise_model": "None",
        "noise_model_kwargs": dict,
        "gpu2gpu_transfer": False,
    }
    if legacy:

        class SensorSpec(Strict):
            __slots__ = (
                "uuid",
                "sensor_type",
                "sensor_subtype",
                "parameters",
                "position",
                "orientation",
                "resolution",
                "channels",
                "encoding",
                "gpu2gpu_transfer",
                "observation_space",
                "noise_model",
                "noise_model_kwargs",
            )
            _defaults = dict(
                _sensor_defaults,
                encoding="",
                observation_space="",
                parameters=lambda: {"hfov": "90", "near": "0.01", "far": "1000"},
            )

        mod.SensorSpec = SensorSpec
    else:

        class CameraSensorSpec(Strict):
            __slots__ = (
                "uuid",
                "sensor_type",
                "sensor_subtype",
                "position",
                "orientation",
                "noise_model",
                "noise_model_kwargs",
                "near",
                "far",
                "resolution",
                "gpu2gpu_transfer",
                "channels",
                "clear_color",
                "hfov",
                "ortho_scale",
            )
            _defaults = dict(
                _sensor_defaults,
                near=0.01,
                far=1000.0,
                hfov=90.0,
                ortho_scale=0.1,
                clear_color=lambda: [0, 0, 0, 1],
            )

        mod.CameraSensorSpec = CameraSensorSpec
        mod.SensorSpec = CameraSensorSpec  # still exported; has no ``parameters``

    sim_fields = [
        "scene_id",
        "default_agent_id",
        "default_camera_uuid",
        "gpu_device_id",
        "random_seed",
        "compress_textures",
        "create_renderer",
        "allow_sliding",
        "frustum_culling",
        "enable_physics",
        "physics_config_file",
        "scene_light_setup",
        "load_semantic_mesh",
        "requires_textures",
    ]
    if not legacy:
        sim_fields += [
            "scene_dataset_config_file",
            "override_scene_light_defaults",
            "enable_gfx_replay_save",
            "force_separate_semantic_scene_graph",
        ]

    class SimulatorConfiguration(Strict):
        __slots__ = tuple(sim_fields)
        _defaults = {
            "scene_id": "",
            "default_agent_id": 0,
            "default_camera_uuid": "rgba_camera",
            "gpu_device_id": 0,
            "random_seed": 0,
            "allow_sliding": True,
            "create_renderer": True,
            "frustum_culling": True,
            "scene_dataset_config_file": "default",
            "load_semantic_mesh": True,
            "requires_textures": True,
        }

    class ActuationSpec(Strict):
        __slots__ = ("amount", "constraint")

        def __init__(self, amount, constraint=None):
            super().__init__(amount=amount, constraint=constraint)

    class ActionSpec(Strict):
        __slots__ = ("name", "actuation")

        def __init__(self, name, actuation=None):
            super().__init__(name=name, actuation=actuation)

    class AgentConfiguration(Strict):
        __slots__ = (
            "height",
            "radius",
            "mass",
            "linear_acceleration",
            "angular_acceleration",
            "linear_friction",
            "angular_friction",
            "coefficient_of_restitution",
            "sensor_specifications",
            "action_space",
            "body_type",
        )
        _defaults = {
            "height": 1.5,
            "radius": 0.1,
            "mass": 32.0,
            "sensor_specifications": list,
            "action_space": dict,
            "body_type": "cylinder",
        }

    class AgentState(Strict):
        __slots__ = (
            "position",
            "rotation",
            "velocity",
            "angular_velocity",
            "force",
            "torque",
            "sensor_states",
        )
        _defaults = {
            "position": lambda: np.zeros(3, np.float32),
            "rotation": lambda: Quaternion(1, 0, 0, 0),
            "sensor_states": dict,
        }

    class Configuration:
        def __init__(self, sim_cfg, agents):
            if not isinstance(sim_cfg, SimulatorConfiguration):
                raise TypeError("Configuration: sim_cfg must be a SimulatorConfiguration")
            if not all(isinstance(a, AgentConfiguration) for a in agents):
                raise TypeError("Configuration: agents must be AgentConfiguration objects")
            self.sim_cfg = sim_cfg
            self.agents = list(agents)

    class ShortestPath(Strict):
        __slots__ = ("requested_start", "requested_end", "points", "geodesic_distance")
        _defaults = {
            "requested_start": lambda: np.zeros(3, np.float32),
            "requested_end": lambda: np.zeros(3, np.float32),
            "points": list,
            "geodesic_distance": math.inf,
        }

    class PathFinder:
        is_loaded = True

        def snap_point(self, point):
            p = np.asarray(point, np.float64)
            best = None
            for i in range(len(ISLANDS)):
                q = _clamp(p, i)
                d = math.hypot(q[0] - p[0], q[2] - p[2])
                if d <= 2.0 and (best is None or d < best[0]):
                    best = (d, q)
            return best[1] if best else np.full(3, np.nan, np.float32)

        def is_navigable(self, point, max_y_delta=0.5):
            p = np.asarray(point, np.float64)
            return _island(p) is not None and abs(float(p[1])) <= max_y_delta

        def find_path(self, path):
            if not isinstance(path, ShortestPath):
                raise TypeError("find_path takes a habitat_sim.ShortestPath")
            a, b = self.snap_point(path.requested_start), self.snap_point(path.requested_end)
            ia = _island(a) if np.isfinite(a).all() else None
            ib = _island(b) if np.isfinite(b).all() else None
            if ia is None or ia != ib:
                path.geodesic_distance, path.points = math.inf, []
                return False
            path.points = [a, b]
            path.geodesic_distance = float(math.hypot(b[0] - a[0], b[2] - a[2]))
            return True

    class SemanticCategory:
        def __init__(self, mp, raw):
            self._mp, self._raw = mp, raw

        def name(self, mapping=""):
            return self._raw if mapping == "raw" else self._mp

    class SemanticRegion:
        def __init__(self, label):
            self.category = SemanticCategory(label, label)

    class SemanticObject:
        def __init__(self, index, mp, raw, region):
            level_region = 0 if region.category.name() == "kitchen" else 1
            self.id = f"0_{level_region}_{index}"
            if not legacy:
                self.semantic_id = index
            self.category = SemanticCategory(mp, raw)
            self.region = region

    class SemanticScene:
        def __init__(self):
            kitchen, lounge = SemanticRegion("kitchen"), SemanticRegion("familyroom/lounge")
            self.objects = [
                SemanticObject(0, "floor", "floor", kitchen),  # Matterport's object 0
                None,  # habitat-sim lists holes as None
                SemanticObject(3, "wall", "wall", kitchen),
                SemanticObject(4, "wall", "wall", kitchen),
                SemanticObject(5, "wall", "wall", lounge),
                SemanticObject(6, "wall", "wall", lounge),
                SemanticObject(CHAIR_ID, "chair", "kitchen chair", kitchen),
            ]

    class Agent:
        def __init__(self, sim, cfg):
            self._sim, self.agent_config = sim, cfg
            self._position = np.zeros(3, np.float32)
            self._rotation = Quaternion(1, 0, 0, 0)

        def get_state(self):
            return AgentState(
                position=self._position.copy(),
                rotation=_as_quaternion(self._rotation),
                sensor_states={s.uuid: "pose" for s in self.agent_config.sensor_specifications},
            )

        def _set_state(self, state, reset_sensors):
            if not isinstance(state, AgentState):
                raise TypeError("set_state takes a habitat_sim.AgentState")
            p = np.asarray(state.position, np.float32)
            if p.shape != (3,):
                raise ValueError("AgentState.position must have 3 components")
            self._position = p.copy()  # no navmesh snapping: habitat-sim places it as given
            self._rotation = _as_quaternion(state.rotation)
            mod.log.append(("set_state", state.sensor_states == {}))

        if legacy:

            def set_state(self, state, reset_sensors=True):
                self._set_state(state, reset_sensors)
        else:

            def set_state(
                self, state, reset_sensors=True, infer_sensor_states=True, is_initial=False
            ):
                self._set_state(state, reset_sensors)

        def act(self, action_id):
            spec = self.agent_config.action_space.get(action_id)
            if spec is None:
                raise KeyError(f"no action {action_id!r} in the agent's action space")
            if spec.name != "move_forward":
                raise ValueError(f"the double moves only forward, not {spec.name!r}")
            h = _yaw(self._rotation)
            step = float(spec.actuation.amount)
            here = self._position.astype(np.float64)
            target = here + step * np.array([-math.sin(h), 0.0, -math.cos(h)])
            island = _island(here)
            if island is not None and _island(target) == island:
                self._position = target.astype(np.float32)
                return False
            if self._sim.config.sim_cfg.allow_sliding and island is not None:
                self._position = _clamp(target, island)
            return True

    class Simulator:
        def __init__(self, config):
            self._closed = False
            self._load(config)
            mod.log.append(("init", config.sim_cfg.scene_id))

        def _load(self, config):
            sim_cfg = config.sim_cfg
            if not os.path.isfile(sim_cfg.scene_id):
                raise RuntimeError(f"cannot load scene {sim_cfg.scene_id!r}: no such file")
            if not legacy and sim_cfg.scene_dataset_config_file not in ("default", ""):
                if not os.path.isfile(sim_cfg.scene_dataset_config_file):
                    raise RuntimeError(
                        f"no scene dataset config {sim_cfg.scene_dataset_config_file!r}"
                    )
            (agent_cfg,) = config.agents
            self.config = config
            self._cameras = [self._camera(s) for s in agent_cfg.sensor_specifications]
            self.pathfinder = PathFinder()
            self.semantic_scene = SemanticScene()
            self._agent = Agent(self, agent_cfg)
            self.seeds = []

        def _camera(self, spec):
            if legacy:
                hfov = float(spec.parameters["hfov"])  # a string in 0.1.7
            else:
                if spec.sensor_subtype != SensorSubType.PINHOLE:
                    raise ValueError("the double renders pinhole cameras only")
                hfov = float(spec.hfov)
            h, w = (int(v) for v in spec.resolution)
            return (
                spec.uuid,
                spec.sensor_type,
                h,
                w,
                math.radians(hfov),
                float(spec.position[1]),
                float(spec.orientation[1]),
            )

        def reconfigure(self, config):
            self._check_open()
            self._load(config)
            mod.log.append(("reconfigure", config.sim_cfg.scene_id))

        def _check_open(self):
            if self._closed:
                raise RuntimeError("the simulator is closed")

        def get_agent(self, agent_id):
            self._check_open()
            if agent_id != 0:
                raise IndexError("the double has one agent")
            return self._agent

        def seed(self, new_seed):
            self.seeds.append(int(new_seed))

        def close(self):
            self._closed = True
            mod.log.append(("close", self.config.sim_cfg.scene_id))

        def get_sensor_observations(self, agent_ids=0):
            self._check_open()
            p = self._agent._position.astype(np.float64)
            heading = _yaw(self._agent._rotation)
            return {cam[0]: _render(cam, p, heading) for cam in self._cameras}

    def _render(cam, p, heading):
        uuid, kind, h, w, hfov, cam_height, cam_yaw = cam
        f = (w / 2.0) / math.tan(hfov / 2.0)
        u = (np.arange(w) + 0.5 - w / 2.0) / f  # column ray slope, +u to the right
        yaw = heading + cam_yaw
        fx, fz = -math.sin(yaw), -math.cos(yaw)
        rx, rz = math.cos(yaw), -math.sin(yaw)  # the camera's right
        dx, dz = fx + u * rx, fz + u * rz
        x0, x1, z0, z1 = ISLANDS[0]
        x0, x1, z0, z1 = x0 - WALL_MARGIN, x1 + WALL_MARGIN, z0 - WALL_MARGIN, z1 + WALL_MARGIN
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx > 0, (x1 - p[0]) / dx, np.where(dx < 0, (x0 - p[0]) / dx, np.inf))
            tz = np.where(dz > 0, (z1 - p[2]) / dz, np.where(dz < 0, (z0 - p[2]) / dz, np.inf))
        t = np.minimum(tx, tz)  # z-depth along the optical axis of the first wall hit
        wall = np.where(tx < tz, np.where(dx > 0, 1, 3), np.where(dz > 0, 2, 0))
        v = (np.arange(h) + 0.5 - h / 2.0)[:, None] / f  # row slope, +v downwards
        height = cam_height - v * t[None, :]  # height of the wall point each pixel sees
        on_wall = (height >= 0.0) & (height <= WALL_HEIGHT)
        if kind == "DEPTH":
            return np.where(on_wall, t[None, :], 0.0).astype(np.float32)
        if kind == "SEMANTIC":
            ids = np.asarray(WALL_IDS, np.uint32)[wall][None, :].repeat(h, 0)
            ids[(height < 0.8) & on_wall & (wall == 0)[None, :]] = CHAIR_ID
            ids[~on_wall] = 0  # the clear colour: floor and ceiling are not meshed here
            return ids
        img = np.empty((h, w, 4), np.uint8)
        img[..., 0] = (wall * 60 + 40)[None, :]
        img[..., 1] = np.clip(t * 20.0, 0, 255).astype(np.uint8)[None, :]
        img[..., 2] = np.where(on_wall, 200, 30)
        img[..., 3] = 255
        return img

    mod.SensorType, mod.SensorSubType = SensorType, SensorSubType
    mod.SimulatorConfiguration, mod.Configuration = SimulatorConfiguration, Configuration
    mod.Simulator, mod.ShortestPath, mod.PathFinder = Simulator, ShortestPath, PathFinder
    mod.AgentState = AgentState
    mod.agent = types.SimpleNamespace(
        AgentConfiguration=AgentConfiguration,
        ActionSpec=ActionSpec,
        ActuationSpec=ActuationSpec,
        AgentState=AgentState,
        Agent=Agent,
    )
    mod.AgentConfiguration = AgentConfiguration
    mod.ActionSpec, mod.ActuationSpec = ActionSpec, ActuationSpec
    return mod


if __name__ == "habitat_sim":  # imported under the real name: become that version
    _mod = make(os.environ.get("HABITAT_SIM_DOUBLE_VERSION", DEFAULT_VERSION))
    _mod.make = make
    sys.modules[__name__] = _mod
