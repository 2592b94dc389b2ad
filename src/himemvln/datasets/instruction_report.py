"""What the instruction reader makes of an episode file: one row per episode and the totals.

``himemvln dataset parse`` prints these. With hand labels ({episode_id: {"target", "accept",
"dir"}}, the files under ``tests/language/data`` and ``tests/memory/data``) it also scores the
FinalTarget's head noun, the heuristic navigator's stop target and the first PrimaryDir word.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from himemvln.core import Episode
from himemvln.errors import DatasetError
from himemvln.language import NOT_SPECIFIED, ParsedInstruction, head_noun, parse_instruction
from himemvln.language.phrases import landmark_problem

StopTargets = Callable[[ParsedInstruction], Sequence[str]]


@dataclass(frozen=True)
class Label:
    """A hand label: the final target as written, other accepted head nouns, accepted first
    PrimaryDir words (empty: not labelled)."""

    target: str
    accept: tuple[str, ...] = ()
    directions: tuple[str, ...] = ()

    def matches(self, phrase: str) -> bool:
        """Head noun equal to (or containing) the label's head noun or an accepted one's."""
        got = head_noun(phrase)
        wanted = [head_noun(self.target), *(head_noun(a) for a in self.accept)]
        return bool(got) and any(w and (got == w or w in got) for w in wanted)


def load_labels(path: str | Path) -> dict[str, Label]:
    """Labels keyed by episode id: ``{"labels": {...}}`` or the bare mapping."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot read the labels ({exc}); give a JSON file") from exc
    table = raw.get("labels", raw) if isinstance(raw, dict) else None
    if not isinstance(table, dict):
        raise DatasetError(f"{path}: expected an object of labels keyed by episode id")
    out: dict[str, Label] = {}
    for eid, value in table.items():
        if not isinstance(value, dict) or not isinstance(value.get("target"), str):
            raise DatasetError(
                f"{path}: label {eid!r} needs a field 'target' (a string), got {value!r}"
            )
        accept = value.get("accept", [])
        dirs = value.get("dir", [])
        if not isinstance(accept, list) or not isinstance(dirs, list):
            raise DatasetError(f"{path}: label {eid!r}: 'accept' and 'dir' must be lists")
        out[str(eid)] = Label(value["target"], tuple(map(str, accept)), tuple(map(str, dirs)))
    return out


@dataclass(frozen=True)
class ParsedEpisode:
    episode_id: str
    parsed: ParsedInstruction
    stop_target: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        p = self.parsed
        target = p.target
        return {
            "episode_id": self.episode_id,
            "final_target": {
                "head": target.head if target else None,
                "phrase": p.final_target,
                "qualifier": target.qualifier if target else None,
            },
            "primary_dir": p.primary_dir,
            "nav_pattern": p.nav_pattern,
            "sub_instructions": [
                {
                    "text": s.text,
                    "direction": s.direction,
                    "turn": s.turn,
                    "vertical": s.vertical,
                    "landmarks": list(s.landmarks),
                    "stop": s.is_stop,
                }
                for s in p.subs
            ],
            "stop_target": list(self.stop_target),
        }


@dataclass(frozen=True)
class LabelScore:
    labelled: int
    target_right: int
    stop_right: int
    stop_is_final_target: int
    direction_labelled: int
    direction_right: int
    false_not_specified: int  # "not specified" where the label names a direction
    wrong: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        n = max(self.labelled, 1)
        nd = max(self.direction_labelled, 1)
        return {
            "labelled": self.labelled,
            "final_target_head_noun": round(self.target_right / n, 4),
            "stop_target_head_noun": round(self.stop_right / n, 4),
            "stop_target_is_final_target": round(self.stop_is_final_target / n, 4),
            "direction_labelled": self.direction_labelled,
            "first_direction": round(self.direction_right / nd, 4),
            "false_not_specified": self.false_not_specified,
            "wrong": list(self.wrong),
        }


@dataclass(frozen=True)
class ParseReport:
    rows: tuple[ParsedEpisode, ...]
    parse_s: float  # wall clock
    parse_cpu_s: float  # this process's CPU time: what the parse costs when a core is free
    landmark_problems: Mapping[str, int] = field(default_factory=dict)
    labels: LabelScore | None = None

    @property
    def episodes(self) -> int:
        return len(self.rows)

    def totals(self) -> dict[str, Any]:
        n = max(self.episodes, 1)
        return {
            "episodes": self.episodes,
            "empty_final_target": sum(r.parsed.target is None for r in self.rows),
            "empty_stop_target": sum(not r.stop_target for r in self.rows),
            "primary_dir_not_specified": round(
                sum(r.parsed.primary_dir == NOT_SPECIFIED for r in self.rows) / n, 4
            ),
            "mean_sub_instructions": round(sum(len(r.parsed.subs) for r in self.rows) / n, 3),
            "landmark_problems": dict(self.landmark_problems),
            "parse_s": round(self.parse_s, 3),
            "parse_cpu_s": round(self.parse_cpu_s, 3),
            "parse_ms_per_instruction": round(1000 * self.parse_s / n, 3),
        }

    def to_json(self) -> dict[str, Any]:
        out = {"totals": self.totals()}
        if self.labels is not None:
            out["labels"] = self.labels.to_json()
        return out


def _score(rows: Sequence[ParsedEpisode], labels: Mapping[str, Label]) -> LabelScore:
    by_id = {r.episode_id: r for r in rows}
    missing = sorted(set(labels) - set(by_id))
    if missing:
        raise DatasetError(
            f"{len(missing)} labelled episode(s) are not in the episode file (first: "
            f"{missing[0]}); give the labels of this file"
        )
    t = s = same = nd = d = fns = 0
    wrong: list[str] = []
    for eid, label in labels.items():
        row = by_id[eid]
        p = row.parsed
        t_ok = label.matches(p.final_target)
        s_ok = bool(row.stop_target) and label.matches(row.stop_target[0])
        t += t_ok
        s += s_ok
        same += bool(row.stop_target) and tuple(row.stop_target) == p.stop_terms
        if label.directions:
            nd += 1
            first = p.directions[0] if p.directions else NOT_SPECIFIED
            d += first in label.directions
            fns += first == NOT_SPECIFIED and NOT_SPECIFIED not in label.directions
        if not (t_ok and s_ok):
            wrong.append(f"{eid}: {p.final_target!r} / {list(row.stop_target)} vs {label.target!r}")
    return LabelScore(len(labels), t, s, same, nd, d, fns, tuple(wrong))


def parse_episodes(
    episodes: Sequence[Episode],
    stop_targets: StopTargets,
    labels: Mapping[str, Label] | None = None,
) -> ParseReport:
    """Parse every episode's instruction (timed), check its landmarks, score the labels."""
    texts = [e.instruction.text for e in episodes]
    t0, c0 = time.perf_counter(), time.process_time()
    parsed = [parse_instruction(text) for text in texts]
    parse_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    rows = tuple(
        ParsedEpisode(str(e.episode_id), p, tuple(stop_targets(p)))
        for e, p in zip(episodes, parsed, strict=True)
    )
    problems = {"verb": 0, "distance": 0, "turn": 0}
    for row in rows:
        for lm in row.parsed.landmarks + row.stop_target:
            kind = landmark_problem(lm)
            if kind is not None:
                problems[kind] += 1
    score = _score(rows, labels) if labels is not None else None
    return ParseReport(rows, parse_s, cpu_s, problems, score)
