"""The VLN-CE leaderboard's predictions file, from a run's finished episodes.

VLN-CE's ``inference`` run type (``vlnce_baselines/common/base_il_trainer.py``, format
``r2r``) writes ``INFERENCE.PREDICTIONS_FILE`` with ``json.dump(episode_predictions, f,
indent=2)``: an object mapping each episode id to the list of the agent's states, the start
first and then one per step, each what ``VLNCEInferenceEnv.get_info`` returns::

    {"1": [{"position": [x, y, z], "heading": h, "stop": false}, ...,
           {"position": [x, y, z], "heading": h, "stop": true}], ...}

``heading`` is Habitat's yaw in radians in (-pi, pi] (counter-clockwise seen from above, 0
looking along -z: our convention); ``stop`` is whether STOP has been called, so only the
last state of an episode that stopped has ``true``. Our records hold every 0.25 m
sub-step's position and the heading after each decision; a state is written per recorded
position, with the heading the agent walked it at.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from himemvln.core import Episode
from himemvln.core.geometry import heading_from_quaternion
from himemvln.errors import TrajectoryError, where


def _wrap(heading: float) -> float:
    """Into (-pi, pi], as Habitat's ``cartesian_to_polar`` returns it."""
    wrapped = math.atan2(math.sin(heading), math.cos(heading))
    return math.pi if wrapped == -math.pi else wrapped


def episode_states(line: Mapping[str, Any], episode: Episode) -> list[dict[str, Any]]:
    """The states of one finished episode line, in VLN-CE's ``get_info`` form."""
    positions: Sequence[Sequence[float]] = line["positions"]
    decisions: Sequence[int] = line.get("decision_indices") or [0]
    headings: Sequence[float] = line.get("headings") or []
    heading = heading_from_quaternion(episode.start_rotation)
    states = [
        {"position": [float(v) for v in positions[0]], "heading": _wrap(heading), "stop": False}
    ]
    step = 0  # the decision whose move the position belongs to
    for i in range(1, len(positions)):
        while step + 1 < len(decisions) and decisions[step + 1] < i:
            step += 1
        if step < len(headings):
            heading = headings[step]
        states.append(
            {"position": [float(v) for v in positions[i]], "heading": _wrap(heading), "stop": False}
        )
    if line.get("stopped"):
        last = dict(states[-1])
        if headings:
            last["heading"] = _wrap(headings[-1])
        last["stop"] = True
        states.append(last)  # STOP is a step of its own in VLN-CE: same place, stop called
    return states


def predictions_of(
    lines: Iterable[Mapping[str, Any]], episodes: Sequence[Episode]
) -> dict[str, list[dict[str, Any]]]:
    """``{episode_id: states}`` in the episodes' order, for every finished line given."""
    by_line = {str(line["episode_id"]): line for line in lines}
    return {
        e.episode_id: episode_states(by_line[e.episode_id], e)
        for e in episodes
        if e.episode_id in by_line
    }


def write_predictions(
    path: Path, lines: Iterable[Mapping[str, Any]], episodes: Sequence[Episode]
) -> Path:
    """Write the predictions file atomically (``indent=2``, as VLN-CE writes it)."""
    predictions = predictions_of(lines, episodes)
    if not predictions:
        raise TrajectoryError(f"{path}: no finished episode to write predictions for")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(predictions, indent=2), encoding="utf-8")
    os.replace(tmp, path)
    return path


def missing_episodes(lines: Iterable[Mapping[str, Any]], episodes: Sequence[Episode]) -> list[str]:
    """Episodes of the split that have no finished line (a leaderboard needs them all)."""
    done = {str(line["episode_id"]) for line in lines}
    return [e.episode_id for e in episodes if e.episode_id not in done]


def check_complete(
    run_dir: Path, lines: Iterable[Mapping[str, Any]], episodes: Sequence[Episode]
) -> None:
    missing = missing_episodes(lines, episodes)
    if missing:
        shown = ", ".join(missing[:10]) + (" ..." if len(missing) > 10 else "")
        raise TrajectoryError(
            f"{where(run_dir / 'episodes.jsonl')}: {len(missing)} of the {len(episodes)} "
            f"selected episodes have not finished ({shown}); rerun the same 'himemvln eval' "
            "command to finish them, then write the predictions"
        )
