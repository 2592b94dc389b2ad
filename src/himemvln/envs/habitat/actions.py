"""``MoveTo`` over habitat-sim, written against the few simulator calls it needs.

The action is Discrete-Continuous-VLN's evaluation action (``MoveHighToLowActionEval``): set
the agent's rotation to ``heading + angle`` in place, then ``floor(distance / 0.25)``
``move_forward`` steps (0.25 m each, sliding along walls when the simulator is configured with
``allow_sliding``), recording the position after every step, whether it collided, and its
geodesic distance to the goal (the pathfinder's shortest path) for the metrics.

The habitat-sim calls used here, and nothing else (the :class:`SimulatorLike` protocol lists
them; the test double implements exactly these):

* ``sim.get_agent(0)`` -> the agent
* ``agent.get_state()`` -> ``AgentState`` with ``.position`` (ndarray [3]) and ``.rotation``
  (a numpy-quaternion with ``.x .y .z .w``), ``.sensor_states`` (dict)
* ``agent.set_state(state, reset_sensors)`` after assigning ``state.position``,
  ``state.rotation`` (a list ``[x, y, z, w]``, which habitat-sim converts) and
  ``state.sensor_states = {}`` (so the sensors follow the body; as habitat-lab does)
* ``agent.act("move_forward")`` -> ``bool``: whether that step collided. This is the value
  habitat-sim's ``Simulator.step`` stores as ``observations["collided"]`` and habitat-lab
  reports as ``sim.previous_step_collided``; calling ``act`` directly is what
  Discrete-Continuous-VLN's ``step_without_obs`` does, and skips rendering 24-36 cameras at
  every 0.25 m sub-step. The move filter (``allow_sliding``) applies either way.
* ``habitat_sim.ShortestPath()`` with ``.requested_start``, ``.requested_end``,
  ``.geodesic_distance``, and ``sim.pathfinder.find_path(path)`` -> ``bool``
* ``sim.pathfinder.is_navigable(point)``, ``sim.pathfinder.snap_point(point)``
* ``sim.get_sensor_observations()`` -> ``{uuid: ndarray}`` (the adapter renders with it)
* ``sim.semantic_scene.objects`` (the label table, :mod:`.labels`)
* ``sim.seed(int)``, ``sim.close()``

These calls have the same names and meaning in habitat-sim 0.1.7 (VLN-CE's version) and in
0.2.x / 0.3.x; only the configuration objects differ (see :mod:`.adapter`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from himemvln.core import MoveTo, Vec3, heading_from_quaternion, quaternion_from_heading

FORWARD_ACTION = "move_forward"


class AgentStateLike(Protocol):
    position: Any  # ndarray [3]
    rotation: Any  # numpy-quaternion (.x .y .z .w) or [x, y, z, w]
    sensor_states: Any


class AgentLike(Protocol):
    def get_state(self) -> AgentStateLike: ...

    def set_state(self, state: AgentStateLike, reset_sensors: bool = True) -> None: ...

    def act(self, action_id: Any) -> bool: ...


class ShortestPathLike(Protocol):
    requested_start: Any
    requested_end: Any
    geodesic_distance: float


class PathFinderLike(Protocol):
    def find_path(self, path: Any) -> bool: ...

    def is_navigable(self, point: Any) -> bool: ...

    def snap_point(self, point: Any) -> Any: ...


class SimulatorLike(Protocol):
    """The habitat-sim ``Simulator`` calls this package makes (see the module doc)."""

    pathfinder: PathFinderLike
    semantic_scene: Any

    def get_agent(self, agent_id: int) -> AgentLike: ...

    def get_sensor_observations(self) -> Mapping[str, Any]: ...

    def seed(self, new_seed: int) -> None: ...

    def close(self) -> None: ...


PathFactory = Callable[[], ShortestPathLike]


def rotation_xyzw(rotation: Any) -> tuple[float, float, float, float]:
    """``[x, y, z, w]`` of a numpy-quaternion (``.x .y .z .w``) or a 4-sequence in xyzw."""
    if hasattr(rotation, "w") and hasattr(rotation, "x"):
        return (float(rotation.x), float(rotation.y), float(rotation.z), float(rotation.w))
    q = [float(v) for v in rotation]
    if len(q) != 4:
        raise ValueError(f"expected a quaternion [x, y, z, w], got {rotation!r}")
    return (q[0], q[1], q[2], q[3])


def agent_heading(agent: AgentLike) -> float:
    return heading_from_quaternion(rotation_xyzw(agent.get_state().rotation))


def agent_position(agent: AgentLike) -> Vec3:
    p = np.asarray(agent.get_state().position, dtype=np.float64)
    return (float(p[0]), float(p[1]), float(p[2]))


def set_agent_pose(agent: AgentLike, position: Sequence[float], rotation: Sequence[float]) -> None:
    """Place the agent's body at ``position`` with ``rotation`` ``[x, y, z, w]``; the sensors
    follow (habitat-lab's ``set_agent_state``)."""
    state = agent.get_state()
    state.position = np.asarray(position, dtype=np.float32)
    state.rotation = [float(v) for v in rotation]
    state.sensor_states = {}
    agent.set_state(state, reset_sensors=True)


def geodesic_distance(
    pathfinder: PathFinderLike,
    path_factory: PathFactory,
    start: Sequence[float],
    goal: Sequence[float],
) -> float:
    """Shortest-path length on the navmesh from ``start`` to ``goal``; inf when none."""
    path = path_factory()
    path.requested_start = np.asarray(start, dtype=np.float32)
    path.requested_end = np.asarray(goal, dtype=np.float32)
    found = pathfinder.find_path(path)
    d = float(path.geodesic_distance)
    return d if found and math.isfinite(d) else math.inf


@dataclass(frozen=True)
class MoveResult:
    """What one ``MoveTo`` did: a position, collision flag and geodesic distance per step."""

    positions: tuple[Vec3, ...]
    collided: tuple[bool, ...]
    geodesic_distances: tuple[float, ...]
    heading: float  # the heading the agent was turned to

    @property
    def any_collision(self) -> bool:
        return any(self.collided)


def execute_move_to(
    sim: SimulatorLike,
    action: MoveTo,
    goal: Sequence[float],
    *,
    path_factory: PathFactory,
    forward_action: Any = FORWARD_ACTION,
) -> MoveResult:
    """Turn to ``heading + action.angle``, then ``action.forward_steps`` forward steps.

    The turn keeps the position and sets a pure-yaw rotation (Discrete-Continuous-VLN sets
    ``quaternion(cos t, 0, sin t, 0)`` with ``t = heading/2 + angle/2``: the same rotation).
    """
    agent = sim.get_agent(0)
    start = agent_position(agent)
    heading = agent_heading(agent) + float(action.angle)
    set_agent_pose(agent, start, quaternion_from_heading(heading))
    positions: list[Vec3] = []
    collided: list[bool] = []
    distances: list[float] = []
    for _ in range(action.forward_steps):
        collided.append(bool(agent.act(forward_action)))
        p = agent_position(agent)
        positions.append(p)
        distances.append(geodesic_distance(sim.pathfinder, path_factory, p, goal))
    return MoveResult(tuple(positions), tuple(collided), tuple(distances), heading)


__all__ = [
    "FORWARD_ACTION", "AgentLike", "AgentStateLike", "MoveResult", "PathFactory",
    "PathFinderLike", "ShortestPathLike", "SimulatorLike", "agent_heading", "agent_position",
    "execute_move_to", "geodesic_distance", "rotation_xyzw", "set_agent_pose",
]  # fmt: skip
