"""The Long-Term Globaler: the instruction's global schema and where the agent has been.

Once per episode ``reset(instruction)`` extracts S = {PrimaryDir, FinalTarget, NavPattern}:
with an injected :class:`SchemaLLM`, one call answered as JSON of :data:`ANSWER_SCHEMA` (in the
response format the server negotiated) and cached per (instruction, model) on disk so a rerun
costs nothing; without one, or when its answer is unusable, the rule-based extractor of
:mod:`himemvln.memory.schema` (fallbacks are counted, per episode). A fatal LLM error (a
refused key) is raised, not hidden behind the rules. The memory layer may not import the
navigator, hence the small protocol.

After each executed move, ``record_move(angle, distance)`` updates CameFrom, the dead-reckoned
origin and the last k moves (:mod:`himemvln.memory.directions`). ``prompt_text`` is of constant
size however long the episode; ``consistency`` gives the heuristic navigator the same
information as a number per candidate.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

from himemvln.core.geometry import wrap_angle
from himemvln.errors import LLMFatalError
from himemvln.memory.directions import DeadReckoning, OriginEstimate
from himemvln.memory.schema import (
    DIRECTION_ANGLES,
    NOT_SPECIFIED,
    NavigationSchema,
    extract_landmarks,
    rule_schema,
)

log = logging.getLogger(__name__)

PROMPT_VERSION = "schema-v2"  # part of the cache key: a changed request is a new question
CACHE_FILE = "schema_cache.json"
# The answer's JSON schema, sent as the response format; lengths bound a looping small model.
ANSWER_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "PrimaryDir": {"type": "string", "maxLength": 200},
        "FinalTarget": {"type": "string", "maxLength": 120},
        "NavPattern": {"type": "string", "maxLength": 300},
    },
    "required": ["PrimaryDir", "FinalTarget", "NavPattern"],
    "additionalProperties": False,
}


@runtime_checkable
class SchemaLLM(Protocol):
    """What the Globaler needs of an LLM client: one completion answered as JSON."""

    model_name: str

    def complete_schema(
        self, messages: list[dict[str, str]], json_schema: Mapping[str, Any]
    ) -> str: ...


def default_cache_path() -> Path:
    """``$HIMEMVLN_CACHE/schema_cache.json``, else ``~/.cache/himemvln/schema_cache.json``."""
    root = os.environ.get("HIMEMVLN_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "himemvln"
    return base / CACHE_FILE


@dataclass(frozen=True)
class GlobalerConfig:
    """Every number of the Globaler. ``enabled=False`` is the ablation without it."""

    enabled: bool = True
    # llm: the schema is the given extractor's answer (the rules without one); rules: never asked
    extractor: Literal["rules", "llm"] = "rules"
    schema_cache: str | None = None  # the LLM's answers; None: default_cache_path(), "": none
    last_k: int = 5
    back_tolerance_deg: float = 45.0  # a candidate this close to CameFrom "leads back"
    turn_threshold_deg: float = 50.0  # an executed move turning more counts as a turn
    direction_weight: float = 0.6  # consistency = w * direction term + (1 - w) * not-back term
    max_field_chars: int = 90  # each schema field in the prompt is cut to this
    # The schema is constant within an episode, so the agent puts it once at the head of the
    # prompt (the part a server's prefix cache reuses) and the per-step text points to it.
    # True repeats it in every step's text (the paper's wording, verbatim).
    repeat_schema: bool = False

    def __post_init__(self) -> None:
        if self.extractor not in ("rules", "llm"):
            raise ValueError(
                f"GlobalerConfig.extractor must be rules or llm, got {self.extractor!r}"
            )
        if self.last_k < 1:
            raise ValueError(f"GlobalerConfig.last_k must be >= 1, got {self.last_k}")
        if not 0.0 <= self.direction_weight <= 1.0:
            raise ValueError("GlobalerConfig.direction_weight must be in [0, 1]")


# -- prompts and answers ----------------------------------------------------------------------
def _prompt(name: str) -> str:
    return resources.files("himemvln.memory").joinpath("prompts").joinpath(name).read_text("utf-8")


def schema_messages(instruction: str) -> list[dict[str, str]]:
    """The one chat the LLM answers: a system message and the instruction."""
    user = _prompt("schema_user.txt").replace("{instruction}", instruction.strip())
    return [
        {"role": "system", "content": _prompt("schema_system.txt").strip()},
        {"role": "user", "content": user.strip()},
    ]


_KEYS = {"primarydir": "PrimaryDir", "finaltarget": "FinalTarget", "navpattern": "NavPattern"}
_DIR_WORDS = re.compile(
    r"\b(?:(slight(?:ly)?|sharp|hard)\s+)?(left|right)\b|\b(around|straight|forward|ahead)\b"
    r"|\b(up|down)\s+the\s+stairs\b"
)


def parse_direction_words(text: str) -> tuple[str, ...]:
    """Direction words of a free-text PrimaryDir ("straight, then slight left") in order."""
    out: list[str] = []
    for m in _DIR_WORDS.finditer(text.lower()):
        if m.group(2):
            mod = m.group(1) or ""
            word = ("slight " if mod.startswith("slight") else "sharp " if mod else "") + m.group(2)
        elif m.group(3):
            word = "around" if m.group(3) == "around" else "straight"
        else:
            word = f"{m.group(4)} the stairs"
        if not out or out[-1] != word:
            out.append(word)
    return tuple(out)


def _field_text(value: Any, sep: str) -> str | None:
    if isinstance(value, str):
        text = value.strip()
    elif isinstance(value, list) and all(isinstance(v, str) for v in value):
        text = sep.join(v.strip() for v in value if v.strip())
    else:
        return None
    return text or None


def parse_schema_answer(answer: str) -> dict[str, str] | None:
    """The three fields of an LLM answer, or None when it is not usable JSON.

    Accepts code fences, text around the object, snake/lower-case keys and list values.
    """
    start, end = answer.find("{"), answer.rfind("}")
    if start < 0 or end <= start:
        return None
    try:
        data = json.loads(answer[start : end + 1])
    except json.JSONDecodeError:
        return None
    if not isinstance(data, dict):
        return None
    fields: dict[str, str] = {}
    for key, value in data.items():
        name = _KEYS.get(re.sub(r"[^a-z]", "", str(key).lower()))
        if name is None:
            continue
        text = _field_text(value, " -> " if name == "NavPattern" else ", then ")
        if text is not None:
            fields[name] = text[:300]
    if "FinalTarget" not in fields:
        return None
    fields.setdefault("PrimaryDir", NOT_SPECIFIED)
    fields.setdefault("NavPattern", NOT_SPECIFIED)
    return fields


# -- the on-disk cache ------------------------------------------------------------------------
class SchemaCache:
    """A JSON file {key: fields} keyed by sha256(prompt version, model, instruction).

    Writes go through a temporary file and ``os.replace`` after re-reading the file, so runner
    processes sharing a cache do not corrupt it (the last writer of a key wins).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._data: dict[str, dict[str, str]] | None = None

    @staticmethod
    def key(instruction: str, model: str) -> str:
        raw = json.dumps([PROMPT_VERSION, model, instruction.strip()], ensure_ascii=False)
        return hashlib.sha256(raw.encode("utf-8")).hexdigest()

    def _read(self) -> dict[str, dict[str, str]]:
        try:
            data = json.loads(self.path.read_text("utf-8"))
        except FileNotFoundError:
            return {}
        except (OSError, json.JSONDecodeError) as exc:
            log.warning("schema cache %s unreadable (%s); starting it afresh", self.path, exc)
            return {}
        return data if isinstance(data, dict) else {}

    def get(self, instruction: str, model: str) -> dict[str, str] | None:
        if self._data is None:
            self._data = self._read()
        entry = self._data.get(self.key(instruction, model))
        return dict(entry) if isinstance(entry, dict) else None

    def put(self, instruction: str, model: str, fields: Mapping[str, str]) -> None:
        data = self._read()
        data[self.key(instruction, model)] = dict(fields)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=".schema_cache.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump(data, fh, ensure_ascii=False, indent=0)
            os.replace(tmp, self.path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        self._data = data


@dataclass
class GlobalerStats:
    """The schema extraction of the current episode (``reset`` starts them afresh), so an
    episode's log holds its own counts and a run's sums do not depend on worker history."""

    extractions: int = 0
    llm_calls: int = 0
    cache_hits: int = 0
    fallbacks: int = 0

    def to_json(self) -> dict[str, int]:
        return dict(vars(self))


def _cut(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 3].rstrip() + "..."


class Globaler:
    """Long-Term Globaler. One instance can serve many episodes: call ``reset`` for each."""

    def __init__(self, config: GlobalerConfig | None = None, extractor: SchemaLLM | None = None):
        self.config = config or GlobalerConfig()
        self.extractor = extractor
        self.stats = GlobalerStats()
        path = self.config.schema_cache
        self.cache = None if path == "" else SchemaCache(path or default_cache_path())
        self.instruction = ""
        self.schema: NavigationSchema | None = None
        self.reckoning = DeadReckoning(self.config.last_k)
        self._pointer = 0  # index into schema.directions of the next expected direction

    # -- schema ---------------------------------------------------------------------------------
    def reset(self, instruction: str) -> NavigationSchema | None:
        """Start an episode: extract the schema once (None when the Globaler is disabled)."""
        self.instruction = instruction
        self.stats = GlobalerStats()
        self.reckoning.reset()
        self._pointer = 0
        self.schema = self._extract(instruction) if self.config.enabled else None
        return self.schema

    def _extract(self, instruction: str) -> NavigationSchema:
        self.stats.extractions += 1
        rules = rule_schema(instruction)
        llm = self.extractor
        if llm is None or self.config.extractor != "llm":
            return rules
        model = str(getattr(llm, "model_name", "unknown"))
        fields = self.cache.get(instruction, model) if self.cache is not None else None
        source = "llm-cache"
        if fields is not None:
            self.stats.cache_hits += 1
        else:
            source = "llm"
            self.stats.llm_calls += 1
            try:
                answer = llm.complete_schema(schema_messages(instruction), ANSWER_SCHEMA)
            except LLMFatalError:
                raise
            except Exception as exc:  # any other client failure means: use the rules
                log.warning("schema extraction by %s failed (%s); using the rules", model, exc)
                answer = ""
            fields = parse_schema_answer(answer)
            if fields is None:
                self.stats.fallbacks += 1
                log.info("unusable schema answer from %s: %.200r", model, answer)
                return rules
            if self.cache is not None:
                self.cache.put(instruction, model, fields)
        directions = parse_direction_words(fields["PrimaryDir"]) or rules.directions
        return NavigationSchema(
            primary_dir=fields["PrimaryDir"],
            final_target=fields["FinalTarget"],
            nav_pattern=fields["NavPattern"],
            directions=directions,
            landmarks=extract_landmarks(fields["NavPattern"].replace("->", ",")) or rules.landmarks,
            source=source,
        )

    # -- moves ----------------------------------------------------------------------------------
    def record_move(self, angle: float, distance: float) -> None:
        """After each executed move: turn ``angle`` (CCW, from the old heading), walked metres."""
        self.reckoning.record_move(angle, distance)
        self._advance(wrap_angle(angle))

    def _advance(self, angle: float) -> None:
        """Move the expected-direction pointer past the turn the agent just made, if planned."""
        if self.schema is None or abs(angle) < math.radians(self.config.turn_threshold_deg):
            return
        dirs = self.schema.directions
        for k in range(self._pointer, min(self._pointer + 3, len(dirs))):
            want = DIRECTION_ANGLES.get(dirs[k])
            if want is None or want == 0.0:
                continue  # straight or stairs: not a turn to match
            if abs(wrap_angle(angle - want)) <= math.radians(75.0):
                self._pointer = k + 1
                return

    @property
    def came_from(self) -> float | None:
        """Relative angle (CCW, [0, 2pi)) of the way back; None before the first move."""
        return self.reckoning.came_from

    @property
    def came_from_word(self) -> str | None:
        return self.reckoning.came_from_word

    def came_from_candidate(self, candidate_angles: Sequence[float]) -> int | None:
        """Index of the candidate that leads back where the agent came from, if any."""
        tol = math.radians(self.config.back_tolerance_deg)
        return self.reckoning.came_from_candidate(candidate_angles, tol)

    def origin(self) -> OriginEstimate:
        return self.reckoning.origin()

    def expected_direction(self) -> tuple[str, float] | None:
        """The next planned direction of PrimaryDir not yet executed (word, relative angle)."""
        if self.schema is None:
            return None
        for word in self.schema.directions[self._pointer :]:
            if word in DIRECTION_ANGLES:
                return word, DIRECTION_ANGLES[word]
        return None

    def consistency(self, candidate_angle: float) -> float:
        """How well a candidate fits the global state, in [0, 1] (0.5 = no information).

        w * (1 + cos(a - expected)) / 2 + (1 - w) * (1 - cos(a - came_from)) / 2: aligned with
        the next planned direction, and not the way back. Either term is 0.5 / 1.0 when
        unknown (no planned direction left / no move yet).
        """
        if not self.config.enabled or self.schema is None:
            return 0.5
        w = self.config.direction_weight
        expected = self.expected_direction()
        direction = 0.5 if expected is None else (1 + math.cos(candidate_angle - expected[1])) / 2
        back = self.came_from
        not_back = 1.0 if back is None else (1 - math.cos(candidate_angle - back)) / 2
        return w * direction + (1 - w) * not_back

    # -- prompt ---------------------------------------------------------------------------------
    def prompt_text(self, candidate_angles: Sequence[float] | None = None) -> str:
        """The Globaler's part of the prompt: two lines of bounded length."""
        if not self.config.enabled or self.schema is None:
            return ""
        limit = self.config.max_field_chars
        s = self.schema
        if self.came_from is None:
            came = "none yet: this is the start"
        else:
            came = str(self.came_from_word)
            if candidate_angles is not None:
                back = self.came_from_candidate(candidate_angles)
                came += f"; candidate {back} leads back" if back is not None else ""
        if self.config.repeat_schema:
            state = (
                f"primary direction: {_cut(s.primary_dir, limit)}; final target: "
                f"{_cut(s.final_target, limit)}; navigation pattern: {_cut(s.nav_pattern, limit)}"
            )
        else:
            state = "the PrimaryDir, FinalTarget and NavPattern of the schema above"
        expected = self.expected_direction()
        if expected is not None:
            state += f" (next planned direction: {expected[0]})"
        first = (
            f"Review the direction you came from ({came}), and check whether the current "
            f"direction aligns with the global state: {state}."
        )
        moves = self.reckoning.recent_summary()
        second = (
            f"Origin: {self.origin().describe()}. "
            f"Last {min(self.reckoning.num_moves, self.config.last_k)} moves: {moves}."
        )
        return first + "\n" + second

    def to_json(self) -> dict[str, Any]:
        origin = self.origin()
        return {
            "enabled": self.config.enabled,
            "schema": self.schema.to_json() if self.schema is not None else None,
            "came_from": self.came_from_word,
            "origin": {
                "direction": origin.direction,
                "distance": round(origin.distance, 3),
                "angle": round(origin.angle, 4),
            },
            "recent_moves": [[m.angle, m.distance] for m in self.reckoning.recent],
            "moves": self.reckoning.num_moves,
            "stats": self.stats.to_json(),
        }
