"""Reading the model's answer: the JSON schema we ask for, and a tolerant parser.

Servers that enforce ``response_format`` (vLLM guided decoding, llama.cpp grammars) return
valid JSON; others return whatever the model wrote. So the parser takes the first balanced
JSON object anywhere in the text (models like to wrap it in prose or code fences), and if
there is none, looks for the decision in the prose with a few explicit patterns. Anything
still ambiguous is an :class:`AnswerError` whose message becomes the repair request.
"""

from __future__ import annotations

import ast
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from himemvln.navigator.base import Reasoning

MAX_SUBGOALS = 8
MAX_THOUGHT_CHARS = 400


class AnswerError(ValueError):
    """The answer cannot be used; the message says why (and is sent back in a repair call)."""


@dataclass(frozen=True)
class ParsedAnswer:
    choice: int | None  # None = STOP
    reasoning: Reasoning
    method: Literal["json", "pattern"]


def decision_schema(candidate_ids: Sequence[int]) -> dict[str, Any]:
    """JSON schema of the answer, with ``decision`` restricted to this step's ids or STOP.

    Reasoning fields come before ``decision`` so a model that writes in order thinks first.
    Lengths are bounded so a small model under guided decoding cannot loop forever.
    """
    return {
        "type": "object",
        "properties": {
            "subgoals": {
                "type": "array",
                "items": {"type": "string", "maxLength": 120},
                "maxItems": MAX_SUBGOALS,
            },
            "current_subgoal": {"type": "integer", "minimum": 0},
            "progress": {"type": "number", "minimum": 0, "maximum": 1},
            "thought": {"type": "string", "maxLength": MAX_THOUGHT_CHARS},
            "decision": {"enum": [*[int(i) for i in candidate_ids], "STOP"]},
        },
        "required": ["subgoals", "current_subgoal", "progress", "thought", "decision"],
        "additionalProperties": False,
    }


def first_json_object(text: str) -> Mapping[str, Any] | None:
    """The first balanced ``{...}`` in ``text`` that parses as a JSON (or Python) mapping."""
    start = text.find("{")
    while start != -1:
        end = _balanced_end(text, start)
        if end is None:
            return None  # unbalanced from here on: truncated output
        candidate = text[start : end + 1]
        obj = _loads_lenient(candidate)
        if isinstance(obj, Mapping):
            return obj
        start = text.find("{", start + 1)
    return None


def _balanced_end(text: str, start: int) -> int | None:
    depth, in_string, escape, quote = 0, False, False, ""
    for i in range(start, len(text)):
        ch = text[i]
        if in_string:
            if escape:
                escape = False
            elif ch == "\\":
                escape = True
            elif ch == quote:
                in_string = False
        elif ch in "\"'":
            in_string, quote = True, ch
        elif ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
            if depth == 0:
                return i
    return None


def _loads_lenient(s: str) -> Any:
    try:
        return json.loads(s)
    except json.JSONDecodeError:
        pass
    no_trailing = re.sub(r",\s*([}\]])", r"\1", s)
    try:
        return json.loads(no_trailing)
    except json.JSONDecodeError:
        pass
    try:  # Python-style dicts: single quotes, True/None
        return ast.literal_eval(no_trailing)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return None


_DECISION_VALUE = re.compile(r"^\[?\s*(?:candidate|waypoint|option|id)?\s*#?\s*(\d+)\b", re.I)


def _decision_value(value: Any) -> int | None | str:
    """int id, None for STOP, or a str describing why the value is not a decision."""
    if isinstance(value, bool):
        return f"decision {value!r} is not a candidate id"
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value) and value == int(value):
        return int(value)
    if isinstance(value, str):
        s = value.strip().strip("\"'").strip()
        if s.upper().rstrip(".!") == "STOP":
            return None
        m = _DECISION_VALUE.match(s)
        if m:
            return int(m.group(1))
    return f'decision {value!r} is neither a candidate id nor "STOP"'


_PATTERNS: tuple[re.Pattern[str], ...] = (
    re.compile(r"[\"']?decision[\"']?\s*[:=]\s*[\"']?\s*(stop|\d+)", re.I),
    re.compile(
        r"\b(?:i\s+(?:will\s+)?(?:choose|chose|select|pick|take|go\s+with)|my\s+(?:choice|decision|"
        r"answer)\s+is|(?:choose|select|pick)|final\s+answer\s*(?:is)?)\s*:?\s*(?:candidate|"
        r"waypoint|option)?\s*\[?#?\s*(stop|\d+)\b",
        re.I,
    ),
)
_UPPER_STOP = re.compile(r"\bSTOP\b")
_MENTION = re.compile(r"\b(?:candidate|waypoint|option)\s*\[?#?\s*(\d+)", re.I)


def _decision_from_prose(text: str) -> int | None | str:
    for pattern in _PATTERNS:
        m = pattern.search(text)
        if m:
            token = m.group(1)
            return None if token.upper() == "STOP" else int(token)
    if _UPPER_STOP.search(text):
        return None
    mentioned = {int(m) for m in _MENTION.findall(text)}
    if len(mentioned) == 1:
        return mentioned.pop()
    if mentioned:
        return f"the answer mentions candidates {sorted(mentioned)} but does not say which one"
    return "the answer contains no JSON object and names no decision"


def reasoning_from(obj: Mapping[str, Any]) -> Reasoning:
    """The reasoning fields, coerced; missing or malformed ones get neutral defaults."""
    raw_subgoals = obj.get("subgoals", ())
    if isinstance(raw_subgoals, str):
        raw_subgoals = [raw_subgoals]
    subgoals = tuple(str(s) for s in raw_subgoals if isinstance(s, str | int | float))
    try:
        current = max(0, int(obj.get("current_subgoal", 0)))
    except (TypeError, ValueError):
        current = 0
    try:
        progress = float(obj.get("progress", 0.0))
        progress = min(1.0, max(0.0, progress)) if math.isfinite(progress) else 0.0
    except (TypeError, ValueError):
        progress = 0.0
    thought = str(obj.get("thought", "") or "")[: MAX_THOUGHT_CHARS * 2]
    return Reasoning(subgoals[:MAX_SUBGOALS], current, progress, thought)


def parse_answer(
    text: str, candidate_ids: Sequence[int], *, truncated: bool = False
) -> ParsedAnswer:
    """Read a decision from the model's text or raise :class:`AnswerError` saying why.

    ``truncated`` (finish_reason == "length") only improves the error message.
    """
    ids = [int(i) for i in candidate_ids]
    obj = first_json_object(text)
    if obj is not None and "decision" in obj:
        value = _decision_value(obj["decision"])
        method: Literal["json", "pattern"] = "json"
        reasoning = reasoning_from(obj)
    else:
        value = _decision_from_prose(text)
        method = "pattern"
        reasoning = (
            reasoning_from(obj)
            if obj is not None
            else Reasoning(thought=text.strip()[:MAX_THOUGHT_CHARS])
        )
        if isinstance(value, str) and truncated:
            value = "the answer was cut off (max_tokens reached) before the decision; be brief"
    if isinstance(value, str):
        raise AnswerError(value)
    if value is not None and value not in ids:
        raise AnswerError(f"decision {value} is not one of the candidate ids {ids}")
    return ParsedAnswer(choice=value, reasoning=reasoning, method=method)
