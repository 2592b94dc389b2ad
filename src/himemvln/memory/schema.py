"""The navigation schema S = {PrimaryDir, FinalTarget, NavPattern} and its rule-based extractor.

The rules are :mod:`himemvln.language`'s reading of the instruction, the same one the heuristic
navigator follows (its stop target is this FinalTarget). They are the Globaler's embedded default
and its fallback when the LLM's answer is unusable.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from himemvln.language import (
    NOT_SPECIFIED,
    TURN_ANGLES_DEG,
    landmarks_of,
    parse_instruction,
    turn_angle,
    turn_words,
)

__all__ = [
    "DIRECTION_ANGLES",
    "NOT_SPECIFIED",
    "NavigationSchema",
    "extract_directions",
    "extract_final_target",
    "extract_landmarks",
    "rule_schema",
]

# PrimaryDir word -> radians CCW (left positive): the language layer's one angle table.
DIRECTION_ANGLES: Mapping[str, float] = {turn_words(k): turn_angle(k) for k in TURN_ANGLES_DEG}


@dataclass(frozen=True)
class NavigationSchema:
    """S = {PrimaryDir, FinalTarget, NavPattern}, plus the parsed parts the navigator can use.

    ``directions`` holds the turn words of ``primary_dir`` in order (keys of
    ``DIRECTION_ANGLES`` or "up the stairs"/"down the stairs"); ``source`` says who made it:
    "rules", "llm" or "llm-cache".
    """

    primary_dir: str
    final_target: str
    nav_pattern: str
    directions: tuple[str, ...] = ()
    landmarks: tuple[str, ...] = ()
    source: str = "rules"

    def to_json(self) -> dict[str, Any]:
        return {
            "PrimaryDir": self.primary_dir,
            "FinalTarget": self.final_target,
            "NavPattern": self.nav_pattern,
            "directions": list(self.directions),
            "landmarks": list(self.landmarks),
            "source": self.source,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> NavigationSchema:
        return cls(
            primary_dir=str(data["PrimaryDir"]),
            final_target=str(data["FinalTarget"]),
            nav_pattern=str(data["NavPattern"]),
            directions=tuple(str(d) for d in data.get("directions", ())),
            landmarks=tuple(str(x) for x in data.get("landmarks", ())),
            source=str(data.get("source", "rules")),
        )


def extract_final_target(instruction: str) -> str:
    """The place where the instruction ends, as a short phrase ("the corner of the bar")."""
    return parse_instruction(instruction).final_target


def extract_directions(instruction: str) -> tuple[str, ...]:
    """Turn, straight and stairs words in the order they occur."""
    return parse_instruction(instruction).directions


def extract_landmarks(text: str) -> tuple[str, ...]:
    """Every named place or object of a text in order, repeats dropped."""
    return landmarks_of(text)


def rule_schema(instruction: str) -> NavigationSchema:
    """The rule-based schema: no model, deterministic, well under a millisecond."""
    parsed = parse_instruction(instruction)
    return NavigationSchema(
        primary_dir=parsed.primary_dir,
        final_target=parsed.final_target,
        nav_pattern=parsed.nav_pattern,
        directions=parsed.directions,
        landmarks=parsed.landmarks,
        source="rules",
    )
