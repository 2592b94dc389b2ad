"""The environment contract every adapter implements (house, habitat, mesh).

Shaped like Gymnasium's ``Env``: ``reset`` then ``step`` until ``stopped`` or ``truncated``.
The agent never imports an environment; the runner (or the robot server) joins the two.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

from himemvln.core import Action, Episode, Observation, StepResult, TrajectoryRecord


@runtime_checkable
class NavEnv(Protocol):
    """A navigation environment for R2R-CE-style episodes."""

    max_decision_steps: int

    def reset(self, episode: Episode, *, seed: int | None = None) -> Observation:
        """Place the agent at the episode's start and return the first observation."""
        ...

    def step(self, action: Action) -> StepResult:
        """Execute MoveTo (turn, then 0.25 m sub-steps with collision checks) or Stop."""
        ...

    def trajectory(self) -> TrajectoryRecord:
        """Every position recorded since ``reset``, with its geodesic distance to the goal."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class NavigabilityQuery(Protocol):
    """What an environment may add to :class:`NavEnv` (optional; house, mesh and Habitat's
    ``is_navigable`` have it): whether the agent may stand at a world point of the current
    episode, ``(x, y, z)`` or ``(x, z)``, e.g. to keep waypoint candidates on the floor."""

    def is_navigable(self, point: Sequence[float]) -> bool: ...
