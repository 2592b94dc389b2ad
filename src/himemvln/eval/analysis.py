"""Why episodes fail: one failure class per episode of a finished run, and their shares.

Each episode gets the first class that fits, in this order (``FAILURE_CLASSES``):

- ``success``: scored a success under the run's protocol.
- ``passed_not_stopped``: came within 3 m of the goal (OSR) but did not end there.
- ``stopped_wrong_place``: chose STOP with steps left, inside the goal's room, > 3 m away.
- ``stopped_early``: chose STOP with steps left, outside the goal's room.
- ``looped``: spent its step budget with a revisit rate above ``LOOP_REVISIT_RATE``.
- ``never_reached_goal_room``: spent its step budget and never entered the goal's room.
- ``step_limit``: spent its step budget after having been in the goal's room.
- ``error``: ended by an exception (an error line; not scored).

"Spent its step budget": truncated by the environment, or its last decision was the last
allowed one (the heuristic navigator stops there rather than be truncated). The goal's room
is the house spec's room holding the goal where the environment knows rooms (house env);
elsewhere it is the region within ``GOAL_REGION_M`` geodesic metres of the goal.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal, get_args

from himemvln.core import Episode
from himemvln.errors import ConfigError
from himemvln.eval.metrics import SUCCESS_DISTANCE
from himemvln.eval.results import RunLines, read_result_lines

FailureClass = Literal[
    "success",
    "passed_not_stopped",
    "stopped_wrong_place",
    "stopped_early",
    "looped",
    "never_reached_goal_room",
    "step_limit",
    "error",
]
FAILURE_CLASSES: tuple[FailureClass, ...] = get_args(FailureClass)  # in the report's order
CLASS_LABELS: Mapping[FailureClass, str] = {
    "success": "success",
    "passed_not_stopped": "passed within 3 m but did not stop there",
    "stopped_wrong_place": "stopped in the goal's room at the wrong place",
    "stopped_early": "stopped early, before reaching the goal's room",
    "looped": "looped (revisit rate over the threshold) until the step limit",
    "never_reached_goal_room": "never reached the goal's room (step limit)",
    "step_limit": "step limit after reaching the goal's room",
    "error": "error (not scored)",
}
# A definition, not a tuned value: more than half of its decision ends came back within
# metrics.AMNESIA_RADIUS of an earlier one.
LOOP_REVISIT_RATE = 0.5
# Without rooms, "in the goal's room" is within this geodesic distance of the goal: house-train
# rooms have a median half-diagonal of 2.9 m (623 rooms), so 5 m takes in the far corners.
GOAL_REGION_M = 5.0
EXAMPLES_PER_CLASS = 5

RoomOf = Callable[[Sequence[float]], int | None]  # a position's room id, None outside rooms


@dataclass(frozen=True)
class EpisodeDiagnosis:
    """One episode's class and the facts that chose it."""

    episode_id: str
    failure: FailureClass
    final_distance: float | None  # geodesic metres to the goal at the end
    closest_distance: float | None  # the smallest geodesic distance along the way
    steps: int
    budget_spent: bool
    revisit_rate: float | None
    ended_in_goal_room: bool | None
    entered_goal_room: bool | None
    goal_room_by: Literal["rooms", "distance"]

    def to_json(self) -> dict[str, Any]:
        return {
            "episode_id": self.episode_id,
            "class": self.failure,
            "final_distance": self.final_distance,
            "closest_distance": self.closest_distance,
            "steps": self.steps,
            "budget_spent": self.budget_spent,
            "revisit_rate": self.revisit_rate,
            "ended_in_goal_room": self.ended_in_goal_room,
            "entered_goal_room": self.entered_goal_room,
            "goal_room_by": self.goal_room_by,
        }


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    v = float(value)
    return None if math.isnan(v) else v


def diagnose_episode(
    line: Mapping[str, Any],
    episode: Episode,
    *,
    protocol: str,
    max_decision_steps: int,
    room_of: RoomOf | None = None,
) -> EpisodeDiagnosis:
    """The failure class of one episodes.jsonl line (finished or error)."""
    eid = str(line["episode_id"])
    by: Literal["rooms", "distance"] = "rooms" if room_of is not None else "distance"
    if line.get("status") == "error" or line.get("error"):
        return EpisodeDiagnosis(eid, "error", None, None, 0, False, None, None, None, by)
    metrics = line["metrics"][protocol]
    distances = [float(d) for d in line["geodesic_distances"]]
    positions: Sequence[Sequence[float]] = line["positions"]
    steps = int(line["steps"])
    budget_spent = bool(line.get("truncated")) or steps >= max_decision_steps
    if room_of is not None:
        goal_room = room_of(episode.goal_position)
        rooms = [room_of(p) for p in positions]
        inside = [goal_room is not None and r == goal_room for r in rooms]
    else:
        inside = [d < GOAL_REGION_M for d in distances]
    diagnosis = EpisodeDiagnosis(
        eid,
        "success",
        distances[-1],
        min(distances),
        steps,
        budget_spent,
        _finite(metrics.get("revisit_rate")),
        inside[-1],
        any(inside),
        by,
    )
    return _with_class(diagnosis, metrics)


def _with_class(d: EpisodeDiagnosis, metrics: Mapping[str, Any]) -> EpisodeDiagnosis:
    if metrics["SR"] >= 1.0:
        failure: FailureClass = "success"
    elif metrics["OSR"] >= 1.0:
        failure = "passed_not_stopped"
    elif not d.budget_spent:
        failure = "stopped_wrong_place" if d.ended_in_goal_room else "stopped_early"
    elif d.revisit_rate is not None and d.revisit_rate > LOOP_REVISIT_RATE:
        failure = "looped"
    elif not d.entered_goal_room:
        failure = "never_reached_goal_room"
    else:
        failure = "step_limit"
    return replace(d, failure=failure)


@dataclass(frozen=True)
class RunAnalysis:
    """Every episode's diagnosis and the totals per class."""

    split: str
    protocol: str
    episodes: tuple[EpisodeDiagnosis, ...]

    def counts(self) -> dict[FailureClass, int]:
        counts = dict.fromkeys(FAILURE_CLASSES, 0)
        for d in self.episodes:
            counts[d.failure] += 1
        return counts

    def shares(self) -> dict[FailureClass, float]:
        n = len(self.episodes)
        return {k: (v / n if n else 0.0) for k, v in self.counts().items()}

    def examples(self, failure: FailureClass) -> list[str]:
        return [d.episode_id for d in self.episodes if d.failure == failure][:EXAMPLES_PER_CLASS]

    def to_json(self) -> dict[str, Any]:
        counts, shares = self.counts(), self.shares()
        return {
            "split": self.split,
            "protocol": self.protocol,
            "episodes": len(self.episodes),
            "loop_revisit_rate": LOOP_REVISIT_RATE,
            "success_distance": SUCCESS_DISTANCE,
            "totals": {
                k: {
                    "label": CLASS_LABELS[k],
                    "count": counts[k],
                    "share": shares[k],
                    "examples": self.examples(k),
                }
                for k in FAILURE_CLASSES
            },
            "per_episode": [d.to_json() for d in self.episodes],
        }


def analyse_run(
    lines: Sequence[Mapping[str, Any]],
    episodes: Mapping[str, Episode],
    *,
    split: str,
    protocol: str,
    max_decision_steps: int,
    room_of_scene: Callable[[str], RoomOf | None] | None = None,
) -> RunAnalysis:
    """Diagnose every line (one per episode: the finished one, else the latest error);
    ``room_of_scene(scene_id)`` gives a scene's room lookup where the env knows rooms."""
    out = []
    for line in lines:
        episode = episodes[str(line["episode_id"])]
        room_of = room_of_scene(episode.scene_id) if room_of_scene is not None else None
        out.append(
            diagnose_episode(
                line,
                episode,
                protocol=protocol,
                max_decision_steps=max_decision_steps,
                room_of=room_of,
            )
        )
    return RunAnalysis(split, protocol, tuple(out))


def house_rooms(scenes_dir: Path) -> Callable[[str], RoomOf]:
    """``scene_id -> (position -> room id)`` from the house specs (specs read once each)."""
    from himemvln.envs.house.env import house_id_of, house_spec_provider

    provider = house_spec_provider(scenes_dir)
    cache: dict[str, RoomOf] = {}

    def rooms_of(scene_id: str) -> RoomOf:
        if scene_id not in cache:
            spec = provider(house_id_of(scene_id))

            def room_of(p: Sequence[float]) -> int | None:
                room = spec.room_at(float(p[0]), float(p[2]))
                return None if room is None else room.room_id

            cache[scene_id] = room_of
        return cache[scene_id]

    return rooms_of


def analyse_run_dir(run_dir: Path, protocol: str | None = None) -> RunAnalysis:
    """The analysis of an eval ``--out`` folder, from its config.yaml and episodes.jsonl."""
    from himemvln.eval.config import load_config
    from himemvln.eval.factory import resolve_dataset

    config_path = run_dir / "config.yaml"
    if not config_path.is_file():
        raise ConfigError(
            f"{config_path}: missing; expected the --out folder of a 'himemvln eval' run"
        )
    config = load_config(config_path)
    dataset = resolve_dataset(config.run, config.env.scenes_dir)
    if not all(e.goals for e in dataset.episodes):
        raise ConfigError(
            f"{config_path}: field 'run.split': {dataset.name} is unscored (no goals): "
            "nothing to analyse"
        )
    state = RunLines.of(read_result_lines(run_dir / "episodes.jsonl"))
    lines = [*state.finished.values(), *state.errored.values()]
    if not lines:
        raise ConfigError(f"{run_dir / 'episodes.jsonl'}: no episode has ended yet")
    rooms = None
    if config.env.kind == "house" and dataset.scenes_dir is not None:
        rooms = house_rooms(Path(dataset.scenes_dir))
    return analyse_run(
        lines,
        {e.episode_id: e for e in dataset.episodes},
        split=dataset.name,
        protocol=protocol or config.run.protocol,
        max_decision_steps=config.env.max_decision_steps,
        room_of_scene=rooms,
    )


def _m(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def analysis_md(analysis: RunAnalysis, title: str) -> str:
    """The markdown report: totals with shares and example ids, then every episode."""
    n = len(analysis.episodes)
    by = {d.goal_room_by for d in analysis.episodes}
    lines = [
        f"# {title}",
        "",
        f"Split `{analysis.split}`, {n} episodes, protocol `{analysis.protocol}`; the goal's "
        f"room from {'the house rooms' if by == {'rooms'} else 'distances'} "
        f"(loop: revisit rate > {LOOP_REVISIT_RATE:.2f}).",
        "",
        "| class | episodes | share (%) | examples |",
        "|---|---:|---:|---|",
    ]
    counts, shares = analysis.counts(), analysis.shares()
    for k in FAILURE_CLASSES:
        examples = ", ".join(analysis.examples(k))
        lines.append(f"| {CLASS_LABELS[k]} | {counts[k]} | {100 * shares[k]:.1f} | {examples} |")
    lines += [
        "",
        "## Episodes",
        "",
        "| episode | class | final (m) | closest (m) | steps | revisit (%) | in goal room at end |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for d in analysis.episodes:
        revisit = "-" if d.revisit_rate is None else f"{100 * d.revisit_rate:.0f}"
        room = "-" if d.ended_in_goal_room is None else ("yes" if d.ended_in_goal_room else "no")
        lines.append(
            f"| {d.episode_id} | {d.failure} | {_m(d.final_distance)} | "
            f"{_m(d.closest_distance)} | {d.steps} | {revisit} | {room} |"
        )
    return "\n".join(lines) + "\n"
