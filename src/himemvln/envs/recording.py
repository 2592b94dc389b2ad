"""Episode bookkeeping shared by the adapters: decision steps, end signals, the trajectory.

Every adapter records the same things the same way (the metrics depend on it): the start,
then every 0.25 m sub-step position with its geodesic distance to the goal; the index where
each decision step ended; collisions counted per sub-step that slid or was blocked; ``stopped`` when the agent
chose STOP, ``truncated`` when the decision-step limit ran out first.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from himemvln.core import TrajectoryRecord, Vec3
from himemvln.errors import EnvError


class EpisodeRecorder:
    """The running record of one episode (see the module doc)."""

    def __init__(
        self,
        episode_id: str,
        start: Vec3,
        start_distance: float,
        heading: float,
        max_decision_steps: int,
    ) -> None:
        if max_decision_steps < 1:
            raise ValueError(f"max_decision_steps must be >= 1, got {max_decision_steps}")
        self.episode_id = episode_id
        self.max_decision_steps = int(max_decision_steps)
        self.positions: list[Vec3] = [_vec3(start)]
        self.distances: list[float] = [float(start_distance)]
        self.decision_indices: list[int] = [0]
        self.headings: list[float] = []
        self.collisions = 0
        self.steps = 0
        self.stopped = False
        self.truncated = False

    @property
    def done(self) -> bool:
        return self.stopped or self.truncated

    @property
    def position(self) -> Vec3:
        return self.positions[-1]

    def check_running(self) -> None:
        if self.done:
            raise EnvError(
                f"episode {self.episode_id} has ended ({'stopped' if self.stopped else 'truncated'}"
                f" after {self.steps} decision steps): call reset() before step()"
            )

    def add_move(
        self,
        positions: Sequence[Sequence[float]],
        distances: Sequence[float],
        collisions: int,
        heading: float,
    ) -> None:
        """One executed MoveTo: its sub-step positions and distances, and how many of its
        sub-steps collided (slid or were blocked)."""
        self.check_running()
        if len(positions) != len(distances):
            raise ValueError("positions and distances must have one entry per sub-step")
        if collisions < 0:
            raise ValueError(f"collisions must be >= 0, got {collisions}")
        self.positions.extend(_vec3(p) for p in positions)
        self.distances.extend(float(d) for d in distances)
        self.collisions += int(collisions)
        self._end_step(heading)

    def add_stop(self, heading: float) -> None:
        self.check_running()
        self.stopped = True
        self._end_step(heading)

    def _end_step(self, heading: float) -> None:
        self.steps += 1
        self.decision_indices.append(len(self.positions) - 1)
        self.headings.append(float(heading))
        if not self.stopped and self.steps >= self.max_decision_steps:
            self.truncated = True

    def record(self) -> TrajectoryRecord:
        return TrajectoryRecord(
            episode_id=self.episode_id,
            positions=tuple(self.positions),
            geodesic_distances=tuple(self.distances),
            stopped=self.stopped,
            collisions=self.collisions,
            steps=self.steps,
            decision_indices=tuple(self.decision_indices),
            headings=tuple(self.headings),
            truncated=self.truncated,
        )


def _vec3(p: Sequence[float]) -> Vec3:
    if len(p) != 3 or not all(math.isfinite(float(v)) for v in p):
        raise ValueError(f"expected a finite (x, y, z) position, got {tuple(p)!r}")
    return (float(p[0]), float(p[1]), float(p[2]))


__all__ = ["EpisodeRecorder"]
