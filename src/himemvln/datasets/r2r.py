"""R2R-CE episode files (``{split}.json.gz``) and their ground-truth paths (``{split}_gt.json.gz``).

The format is the one the VLN-CE dataset loader reads::

    {"episodes": [{"episode_id": 7, "trajectory_id": 42, "scene_id": "mp3d/.../X.glb",
                   "start_position": [x, y, z], "start_rotation": [x, y, z, w],
                   "info": {"geodesic_distance": d},
                   "goals": [{"position": [x, y, z], "radius": 3.0}],
                   "instruction": {"instruction_text": "...", "instruction_tokens": [...]},
                   "reference_path": [[x, y, z], ...]}, ...],
     "instruction_vocab": {...}}

    {"7": {"locations": [[x, y, z], ...], "forward_steps": n, "actions": [1, 2, ..., 0]}, ...}

Instruction tokens come in two forms: 200 ids into the file's own R2R vocabulary, or 80 BERT
word-piece ids (``instruction_vocab`` is then BERT's 30,522-entry table). Both load as a
plain tuple of ints.

An *unscored* split (R2R-CE's leaderboard ``test``) has none of ``info``, ``goals`` and
``reference_path``: its episodes load with no goals, ``geodesic_distance`` NaN and no gt
file; an episode with only some of the three, or a file mixing both kinds, is an error.

Loading validates everything: the first problem raises one :class:`DatasetError` naming the
file, the episode and the field and saying what was expected. Writing keeps the file's key
order and numbers as they were read, so ``load -> save`` gives back the same JSON text (the
real files were written by Python's ``json.dumps`` with its default separators).
"""

from __future__ import annotations

import gzip
import json
import math
import os
import zlib
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from himemvln.core.jsonable import json_default
from himemvln.core.types import Episode, Goal, GroundTruthPath, Instruction
from himemvln.errors import DatasetError, where

__all__ = [
    "DatasetStats",
    "EpisodeFile",
    "Summary",
    "dataset_statistics",
    "episode_from_json",
    "episode_to_json",
    "is_scored",
    "load_episode_file",
    "load_episodes",
    "load_ground_truth",
    "save_episode_file",
    "save_episodes",
    "save_ground_truth",
]

# Keys of an episode, in the order the VLN-CE files write them.
EPISODE_KEYS: tuple[str, ...] = (
    "episode_id",
    "trajectory_id",
    "scene_id",
    "start_position",
    "start_rotation",
    "info",
    "goals",
    "instruction",
    "reference_path",
)
# What a scored split has and an unscored (leaderboard) split leaves out.
SCORING_KEYS: tuple[str, ...] = ("info", "goals", "reference_path")
INSTRUCTION_KEYS: tuple[str, ...] = ("instruction_text", "instruction_tokens")
GOAL_KEYS: tuple[str, ...] = ("position", "radius")
GT_KEYS: tuple[str, ...] = ("locations", "forward_steps", "actions")
GT_ACTIONS = {0: "STOP", 1: "MOVE_FORWARD", 2: "TURN_LEFT", 3: "TURN_RIGHT"}

# The two token forms of the VLN-CE R2R files: R2R vocabulary ids padded to 200, BERT ids to 80.
TOKEN_FORMS = {200: "R2R vocabulary ids", 80: "BERT ids"}

_GZIP_MAGIC = b"\x1f\x8b"
_VEC3 = "[x, y, z]: a list of 3 finite numbers"


# --------------------------------------------------------------------------------------------
# Reading and writing JSON (plain or gzip)


def _read_json(path: Path, what: str) -> Any:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file; expected {what}") from None
    except OSError as exc:
        raise DatasetError(
            f"{path}: cannot be read ({exc.strerror or exc}); expected {what}"
        ) from None
    gz = raw[:2] == _GZIP_MAGIC
    if path.name.endswith(".gz") and not gz:
        raise DatasetError(
            f"{path}: not a gzip file (the name ends in .gz but the content does not start "
            f"with the gzip magic bytes); expected {what}, gzip-compressed"
        )
    if gz:
        try:
            raw = gzip.decompress(raw)
        except (EOFError, gzip.BadGzipFile, zlib.error, OSError) as exc:
            raise DatasetError(
                f"{path}: unreadable gzip ({exc}): the file is truncated or corrupt; expected "
                f"a complete gzip-compressed JSON file ({what}). Copy or download it again."
            ) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DatasetError(
            f"{path}: not UTF-8 text (byte {exc.start}); expected {what} as JSON"
        ) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasetError(
            f"{path}:{exc.lineno}:{exc.colno}: not valid JSON ({exc.msg}); expected {what}"
        ) from None


def _write_json(path: Path, obj: Any) -> None:
    """Write atomically (a half-written episode file is worse than none)."""
    try:
        data = json.dumps(obj, default=json_default, allow_nan=False).encode("utf-8")
    except ValueError as exc:
        raise DatasetError(f"{path}: cannot be written: {exc}; expected finite numbers") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        if path.name.endswith(".gz"):
            # mtime=0 and no file name in the header: the same episodes give the same bytes
            with gzip.GzipFile(filename="", mode="wb", fileobj=f, mtime=0) as gz:
                gz.write(data)
        else:
            f.write(data)
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------------
# Validation


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return f"a list of {len(value)} item{'s' if len(value) != 1 else ''}"
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, str):
        return repr(value if len(value) <= 40 else value[:37] + "...")
    return repr(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class _Checker:
    """Validates one episode (or gt entry) of one file; every error names file/episode/field."""

    path: Path
    episode: str

    def fail(self, fld: str, message: str) -> DatasetError:
        return DatasetError(f"{where(self.path, episode=self.episode, field=fld)}: {message}")

    def get(self, obj: Mapping[str, Any], key: str, fld: str, expected: str) -> Any:
        if key not in obj:
            raise self.fail(fld, f"missing; expected {expected}")
        return obj[key]

    def obj(self, value: Any, fld: str, expected: str = "an object") -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(fld, f"expected {expected}, got {_describe(value)}")
        return value

    def number(self, value: Any, fld: str, *, minimum: float | None = None) -> float:
        expected = "a finite number" + (f" >= {minimum:g}" if minimum is not None else "")
        if not _is_number(value):
            raise self.fail(fld, f"expected {expected}, got {_describe(value)}")
        if minimum is not None and value < minimum:
            raise self.fail(fld, f"expected {expected}, got {value!r}")
        return cast(float, value)  # kept as read (int or float): a round trip writes the same text

    def integer(self, value: Any, fld: str, *, minimum: int = 0) -> int:
        if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
            raise self.fail(fld, f"expected an integer >= {minimum}, got {_describe(value)}")
        return value

    def string(self, value: Any, fld: str, *, nonempty: bool = True) -> str:
        if not isinstance(value, str) or (nonempty and not value.strip()):
            what = "a non-empty string" if nonempty else "a string"
            raise self.fail(fld, f"expected {what}, got {_describe(value)}")
        return value

    def ident(self, value: Any, fld: str) -> int | str:
        if isinstance(value, bool) or not isinstance(value, int | str) or value == "":
            raise self.fail(
                fld, f"expected an integer or a non-empty string, got {_describe(value)}"
            )
        return value

    def vector(self, value: Any, fld: str, n: int, expected: str) -> tuple[float, ...]:
        if not isinstance(value, list):
            raise self.fail(fld, f"expected {expected}, got {_describe(value)}")
        if len(value) != n:
            raise self.fail(fld, f"expected {expected}, got a list of {len(value)}")
        for i, v in enumerate(value):
            if not _is_number(v):
                raise self.fail(f"{fld}[{i}]", f"expected a finite number, got {_describe(v)}")
        return tuple(value)

    def vec3(self, value: Any, fld: str) -> tuple[float, float, float]:
        x, y, z = self.vector(value, fld, 3, _VEC3)
        return (x, y, z)

    def path_list(
        self, value: Any, fld: str, *, nonempty: bool
    ) -> tuple[tuple[float, float, float], ...]:
        expected = f"a {'non-empty ' if nonempty else ''}list of [x, y, z] positions"
        if not isinstance(value, list) or (nonempty and not value):
            raise self.fail(fld, f"expected {expected}, got {_describe(value)}")
        return tuple(self.vec3(p, f"{fld}[{i}]") for i, p in enumerate(value))

    def no_unknown(
        self, obj: Mapping[str, Any], known: Sequence[str], fld: str, owner: str
    ) -> None:
        unknown = [k for k in obj if k not in known]
        if unknown:
            sub = f"{fld}.{unknown[0]}" if fld else unknown[0]
            raise self.fail(
                sub,
                f"unknown key; expected only {', '.join(map(repr, known))}: {owner} keeps "
                "nothing else, so the key would be lost on writing the file back. Remove it "
                "or extend the core type.",
            )


def _vocab_size(extras: Mapping[str, Any]) -> int | None:
    vocab = extras.get("instruction_vocab")
    if isinstance(vocab, dict):
        n = vocab.get("num_vocab")
        if isinstance(n, int) and not isinstance(n, bool) and n > 0:
            return n
    return None


def _parse_instruction(c: _Checker, raw: Any, vocab_size: int | None) -> Instruction:
    instr = c.obj(raw, "instruction", "an object {instruction_text, instruction_tokens}")
    text = c.string(
        c.get(instr, "instruction_text", "instruction.instruction_text", "the instruction string"),
        "instruction.instruction_text",
    )
    fld = "instruction.instruction_tokens"
    tokens = c.get(
        instr,
        "instruction_tokens",
        fld,
        "a list of token ids (200 R2R vocabulary ids or 80 BERT ids)",
    )
    if not isinstance(tokens, list):
        raise c.fail(fld, f"expected a list of token ids, got {_describe(tokens)}")
    for i, t in enumerate(tokens):
        if not isinstance(t, int) or isinstance(t, bool) or t < 0:
            raise c.fail(f"{fld}[{i}]", f"expected a token id (integer >= 0), got {_describe(t)}")
        if vocab_size is not None and t >= vocab_size:
            raise c.fail(
                f"{fld}[{i}]",
                f"expected a token id below the instruction_vocab size {vocab_size}, got {t}",
            )
    extra = {k: v for k, v in instr.items() if k not in INSTRUCTION_KEYS}
    return Instruction(text=text, tokens=tuple(tokens), extra=extra)


def _parse_goals(c: _Checker, raw: Any) -> tuple[Goal, ...]:
    expected = "a non-empty list of goals {position: [x, y, z], radius: r}"
    if not isinstance(raw, list) or not raw:
        raise c.fail("goals", f"expected {expected}, got {_describe(raw)}")
    goals = []
    for i, g in enumerate(raw):
        fld = f"goals[{i}]"
        g = c.obj(g, fld, "an object {position: [x, y, z], radius: r}")
        position = c.vec3(c.get(g, "position", f"{fld}.position", _VEC3), f"{fld}.position")
        radius = c.get(g, "radius", f"{fld}.radius", "the success radius in metres (3.0 in R2R-CE)")
        if radius is None:
            raise c.fail(
                f"{fld}.radius", "expected the success radius in metres (3.0 in R2R-CE), got null"
            )
        radius = c.number(radius, f"{fld}.radius", minimum=0.0)
        c.no_unknown(g, GOAL_KEYS, fld, "a goal")
        goals.append(Goal(position=position, radius=radius))
    return tuple(goals)


def is_unscored_json(raw: Mapping[str, Any]) -> bool:
    """An episode object of an unscored split: none of ``info``, ``goals``,
    ``reference_path`` (R2R-CE's leaderboard ``test`` file)."""
    return not any(k in raw for k in SCORING_KEYS)


def is_scored(episode: Episode) -> bool:
    """Whether metrics can be computed for the episode (it has a goal)."""
    return bool(episode.goals)


def episode_from_json(
    raw: Any, *, path: str | Path = "<memory>", index: int = 0, vocab_size: int | None = None
) -> Episode:
    """Validate and convert one episode object of an R2R-CE file (``index`` is for messages)."""
    path = Path(path)
    if not isinstance(raw, dict):
        raise DatasetError(
            f"{where(path, field=f'episodes[{index}]')}: expected an episode object, got "
            f"{_describe(raw)}"
        )
    if "episode_id" not in raw:
        raise DatasetError(
            f"{where(path, episode=f'#{index} (position in the list)', field='episode_id')}: "
            "missing; expected the episode's id (an integer or a string)"
        )
    raw_id = raw["episode_id"]
    episode_id = _Checker(path, f"#{index} (position in the list)").ident(raw_id, "episode_id")
    c = _Checker(path, str(episode_id))

    def req(key: str, expected: str) -> Any:
        return c.get(raw, key, key, expected)

    trajectory_id = c.ident(req("trajectory_id", "the R2R path id (an integer)"), "trajectory_id")
    scene_id = c.string(req("scene_id", "the scene file, e.g. 'mp3d/X/X.glb'"), "scene_id")
    start_position = c.vec3(req("start_position", _VEC3), "start_position")
    quat = "[x, y, z, w]: a unit quaternion, a list of 4 finite numbers"
    start_rotation = c.vector(req("start_rotation", quat), "start_rotation", 4, quat)
    norm = math.sqrt(sum(float(v) ** 2 for v in start_rotation))
    if abs(norm - 1.0) > 1e-3:
        raise c.fail("start_rotation", f"expected {quat}, got one of norm {norm:.4f}")
    instruction = _parse_instruction(
        c, req("instruction", "an object {instruction_text, instruction_tokens}"), vocab_size
    )
    if is_unscored_json(raw):  # a leaderboard split: where the goal is stays secret
        geodesic: float = math.nan
        goals: tuple[Goal, ...] = ()
        reference_path: tuple[tuple[float, float, float], ...] = ()
        info: dict[str, Any] = {}
    else:
        missing = [k for k in SCORING_KEYS if k not in raw]
        if missing:
            raise c.fail(
                missing[0],
                f"missing; expected {', '.join(SCORING_KEYS)} together (a scored split) or "
                "none of them (an unscored leaderboard split, such as R2R-CE test)",
            )
        info = c.obj(raw["info"], "info", "an object {geodesic_distance: d}")
        geodesic = c.number(
            c.get(
                info,
                "geodesic_distance",
                "info.geodesic_distance",
                "the geodesic start-to-goal distance in metres",
            ),
            "info.geodesic_distance",
            minimum=0.0,
        )
        goals = _parse_goals(c, raw["goals"])
        reference_path = c.path_list(raw["reference_path"], "reference_path", nonempty=True)
    x, y, z, w = start_rotation
    return Episode(
        episode_id=str(episode_id),
        trajectory_id=trajectory_id,
        scene_id=scene_id,
        start_position=start_position,
        start_rotation=(x, y, z, w),
        goals=goals,
        instruction=instruction,
        geodesic_distance=geodesic,
        reference_path=reference_path,
        info=dict(info),
        extra={k: v for k, v in raw.items() if k not in EPISODE_KEYS},
        id_is_int=isinstance(episode_id, int),
    )


def episode_to_json(episode: Episode) -> dict[str, Any]:
    """The episode object as the R2R-CE file writes it (standard keys first, then ``extra``)."""
    episode_id: int | str = episode.episode_id
    if episode.id_is_int:
        try:
            episode_id = int(episode.episode_id)
        except ValueError:
            raise DatasetError(
                f"episode {episode.episode_id}: field 'episode_id': id_is_int is set but the id "
                "is not an integer; expected digits or id_is_int=False"
            ) from None
    clash = [k for k in episode.extra if k in EPISODE_KEYS]
    if clash:
        raise DatasetError(
            f"episode {episode.episode_id}: field {clash[0]!r}: also in Episode.extra; expected "
            "extra to hold only keys the Episode type has no field for"
        )
    instruction: dict[str, Any] = {
        "instruction_text": episode.instruction.text,
        "instruction_tokens": list(episode.instruction.tokens),
    }
    instruction.update(episode.instruction.extra)
    out: dict[str, Any] = {
        "episode_id": episode_id,
        "trajectory_id": episode.trajectory_id,
        "scene_id": episode.scene_id,
        "start_position": list(episode.start_position),
        "start_rotation": list(episode.start_rotation),
        # geodesic_distance stays where the file had it inside info
        "info": {**episode.info, "geodesic_distance": episode.geodesic_distance},
        "goals": [{"position": list(g.position), "radius": g.radius} for g in episode.goals],
        "instruction": instruction,
        "reference_path": [list(p) for p in episode.reference_path],
    }
    if not is_scored(episode):  # unscored split: the file has none of the three
        for key in SCORING_KEYS:
            del out[key]
    out.update(episode.extra)
    return out


# --------------------------------------------------------------------------------------------
# Episode files


@dataclass(frozen=True)
class EpisodeFile:
    """An episode file: the episodes plus the other top-level keys (``instruction_vocab``).

    ``save_episode_file(path, load_episode_file(path))`` writes the same JSON back.
    """

    episodes: tuple[Episode, ...]
    extras: Mapping[str, Any] = field(default_factory=dict)
    path: Path | None = field(default=None, compare=False)

    @property
    def instruction_vocab(self) -> Mapping[str, Any] | None:
        vocab = self.extras.get("instruction_vocab")
        return vocab if isinstance(vocab, Mapping) else None

    def by_id(self) -> dict[str, Episode]:
        return {e.episode_id: e for e in self.episodes}

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"episodes": [episode_to_json(e) for e in self.episodes]}
        out.update(self.extras)
        return out


_EPISODES_WHAT = 'an R2R-CE episode file: a JSON object {"episodes": [...], ...}'


def _parse_episode_file(path: Path, data: Any) -> EpisodeFile:
    if not isinstance(data, dict):
        raise DatasetError(
            f"{path}: expected {_EPISODES_WHAT} at the top level, got {_describe(data)}"
        )
    if "episodes" not in data:
        raise DatasetError(f"{where(path, field='episodes')}: missing; expected {_EPISODES_WHAT}")
    raw = data["episodes"]
    if not isinstance(raw, list):
        raise DatasetError(
            f"{where(path, field='episodes')}: expected a list of episodes, got {_describe(raw)}"
        )
    extras = {k: v for k, v in data.items() if k != "episodes"}
    vocab_size = _vocab_size(extras)
    episodes: list[Episode] = []
    seen: dict[str, int] = {}
    for i, item in enumerate(raw):
        ep = episode_from_json(item, path=path, index=i, vocab_size=vocab_size)
        if episodes and is_scored(ep) != is_scored(episodes[0]):
            kinds = ("unscored (no info, goals, reference_path)", "scored")
            raise DatasetError(
                f"{where(path, episode=ep.episode_id, field='goals')}: episode #{i} is "
                f"{kinds[is_scored(ep)]} but episode #0 is {kinds[is_scored(episodes[0])]}; "
                "expected one kind per file (split the file in two)"
            )
        if ep.episode_id in seen:
            raise DatasetError(
                f"{where(path, episode=ep.episode_id, field='episode_id')}: duplicate (episodes "
                f"#{seen[ep.episode_id]} and #{i}); expected every episode id once"
            )
        seen[ep.episode_id] = i
        episodes.append(ep)
    return EpisodeFile(episodes=tuple(episodes), extras=extras, path=path)


def load_episode_file(path: str | Path) -> EpisodeFile:
    """Read and validate an R2R-CE episode file (``.json.gz`` or ``.json``)."""
    path = Path(path)
    return _parse_episode_file(path, _read_json(path, _EPISODES_WHAT))


def load_episodes(path: str | Path) -> list[Episode]:
    """The validated episodes of an R2R-CE file, in file order."""
    return list(load_episode_file(path).episodes)


def save_episode_file(path: str | Path, episode_file: EpisodeFile) -> None:
    """Write an episode file (gzip when the name ends in ``.gz``); validated before writing."""
    path = Path(path)
    data = episode_file.to_json()
    # Never write what load_episode_file would refuse: check the very object written.
    _parse_episode_file(path, json.loads(json.dumps(data, default=json_default)))
    _write_json(path, data)


def save_episodes(
    path: str | Path,
    episodes: Iterable[Episode],
    *,
    instruction_vocab: Mapping[str, Any] | None = None,
) -> None:
    """Write episodes in the R2R-CE format, with ``instruction_vocab`` when given."""
    extras = {} if instruction_vocab is None else {"instruction_vocab": instruction_vocab}
    save_episode_file(path, EpisodeFile(episodes=tuple(episodes), extras=extras))


# --------------------------------------------------------------------------------------------
# Ground truth


_GT_WHAT = (
    'an R2R-CE ground-truth file: a JSON object {episode_id: {"locations": [...], '
    '"forward_steps": n, "actions": [...]}}'
)


def _parse_gt_entry(path: Path, key: str, raw: Any) -> GroundTruthPath:
    c = _Checker(path, key)
    if not isinstance(raw, dict):
        raise DatasetError(
            f"{where(path, episode=key)}: expected an object "
            f'{{"locations", "forward_steps", "actions"}}, got {_describe(raw)}'
        )
    entry = raw
    locations = c.path_list(
        c.get(entry, "locations", "locations", "the dense gt path, a list of [x, y, z]"),
        "locations",
        nonempty=True,
    )
    forward_steps = c.integer(
        c.get(entry, "forward_steps", "forward_steps", "the number of 0.25 m forward steps"),
        "forward_steps",
    )
    actions = c.get(
        entry, "actions", "actions", "the gt action list (0 STOP, 1 FORWARD, 2 LEFT, 3 RIGHT)"
    )
    if not isinstance(actions, list):
        raise c.fail("actions", f"expected a list of actions 0..3, got {_describe(actions)}")
    for i, a in enumerate(actions):
        if isinstance(a, bool) or not isinstance(a, int) or a not in GT_ACTIONS:
            raise c.fail(
                f"actions[{i}]",
                f"expected an action 0 STOP, 1 FORWARD, 2 LEFT or 3 RIGHT, got {_describe(a)}",
            )
    if len(locations) != forward_steps + 1:
        raise c.fail(
            "locations",
            f"expected forward_steps + 1 = {forward_steps + 1} locations (the start, then one "
            f"per forward step), got {len(locations)}",
        )
    c.no_unknown(entry, GT_KEYS, "", "a ground-truth path")
    return GroundTruthPath(
        episode_id=key, locations=locations, actions=tuple(actions), forward_steps=forward_steps
    )


def _parse_gt(path: Path, data: Any) -> dict[str, GroundTruthPath]:
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected {_GT_WHAT}, got {_describe(data)}")
    return {key: _parse_gt_entry(path, key, entry) for key, entry in data.items()}


def load_ground_truth(
    path: str | Path, *, episodes: Sequence[Episode] | None = None
) -> dict[str, GroundTruthPath]:
    """Read and validate a ``*_gt.json.gz`` file: episode id (str) -> :class:`GroundTruthPath`.

    With ``episodes``, every one of them must have an entry (extra entries are fine: a gt file
    of a whole split serves any subset of it).
    """
    path = Path(path)
    gt = _parse_gt(path, _read_json(path, _GT_WHAT))
    for ep in episodes or ():
        if ep.episode_id not in gt:
            raise DatasetError(
                f"{where(path, episode=ep.episode_id, field='locations')}: missing; the "
                f"ground-truth file has no entry for this episode; expected one for each of "
                f"the {len(episodes or ())} episodes"
            )
    return gt


def gt_to_json(gt: Mapping[str, GroundTruthPath]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, path in gt.items():
        if str(key) != path.episode_id:
            raise DatasetError(
                f"episode {key}: field 'episode_id': the mapping key and the GroundTruthPath's "
                f"episode_id {path.episode_id!r} differ; expected the same id"
            )
        out[str(key)] = {
            "locations": [list(p) for p in path.locations],
            "forward_steps": path.forward_steps,
            "actions": list(path.actions),
        }
    return out


def save_ground_truth(path: str | Path, gt: Mapping[str, GroundTruthPath]) -> None:
    """Write a ground-truth file in the R2R-CE format; validated before writing."""
    path = Path(path)
    data = gt_to_json(gt)
    _parse_gt(path, json.loads(json.dumps(data, default=json_default)))
    _write_json(path, data)


# --------------------------------------------------------------------------------------------
# Statistics (``himemvln dataset inspect``)


@dataclass(frozen=True)
class Summary:
    mean: float
    min: float
    max: float

    @classmethod
    def of(cls, values: Sequence[float]) -> Summary | None:
        if not values:
            return None
        return cls(mean=sum(values) / len(values), min=min(values), max=max(values))

    def to_json(self) -> dict[str, float]:
        return {"mean": self.mean, "min": self.min, "max": self.max}


@dataclass(frozen=True)
class DatasetStats:
    """What ``himemvln dataset inspect`` reports about an episode file (and its gt)."""

    episodes: int
    scenes: int
    trajectories: int
    geodesic_distance: Summary | None  # metres
    instruction_words: Summary | None  # whitespace-separated words of instruction_text
    reference_path_nodes: Summary | None
    token_lengths: Mapping[int, int]  # instruction_tokens length -> episodes
    episodes_per_scene: Mapping[str, int]
    gt_episodes: int | None = None  # episodes that have a gt entry (None: no gt given)
    gt_locations: Summary | None = None  # gt locations per covered episode
    gt_missing: tuple[str, ...] = ()  # episodes without a gt entry, in file order
    scored: bool = True  # False for an unscored (leaderboard) split

    @property
    def gt_coverage(self) -> float | None:
        if self.gt_episodes is None:
            return None
        return self.gt_episodes / self.episodes if self.episodes else 0.0

    def token_form(self) -> str:
        """'80 BERT ids', '200 R2R vocabulary ids', or the lengths seen."""
        if not self.token_lengths:
            return "none"
        parts = [f"{n} {TOKEN_FORMS.get(n, 'ids')}" for n in sorted(self.token_lengths)]
        return ", ".join(parts)

    def to_json(self) -> dict[str, Any]:
        def opt(s: Summary | None) -> dict[str, float] | None:
            return None if s is None else s.to_json()

        return {
            "episodes": self.episodes,
            "scenes": self.scenes,
            "trajectories": self.trajectories,
            "geodesic_distance": opt(self.geodesic_distance),
            "instruction_words": opt(self.instruction_words),
            "reference_path_nodes": opt(self.reference_path_nodes),
            "instruction_tokens": {str(k): v for k, v in sorted(self.token_lengths.items())},
            "instruction_token_form": self.token_form(),
            "gt_episodes": self.gt_episodes,
            "gt_coverage": self.gt_coverage,
            "gt_locations": opt(self.gt_locations),
            "gt_missing": list(self.gt_missing),
            "scored": self.scored,
            "episodes_per_scene": dict(self.episodes_per_scene),
        }


def dataset_statistics(
    episodes: Sequence[Episode], gt: Mapping[str, GroundTruthPath] | None = None
) -> DatasetStats:
    """Counts and ranges of an episode list; gt coverage when ``gt`` is given."""
    scenes = Counter(e.scene_id for e in episodes)
    scored = [e for e in episodes if is_scored(e)]
    covered = [gt[e.episode_id] for e in episodes if e.episode_id in gt] if gt is not None else []
    missing = [e.episode_id for e in episodes if e.episode_id not in gt] if gt is not None else []
    return DatasetStats(
        episodes=len(episodes),
        scenes=len(scenes),
        trajectories=len({e.trajectory_id for e in episodes}),
        geodesic_distance=Summary.of([float(e.geodesic_distance) for e in scored]),
        instruction_words=Summary.of([float(len(e.instruction.text.split())) for e in episodes]),
        reference_path_nodes=Summary.of([float(len(e.reference_path)) for e in scored]),
        token_lengths=dict(Counter(len(e.instruction.tokens) for e in episodes)),
        episodes_per_scene=dict(sorted(scenes.items())),
        gt_episodes=None if gt is None else len(covered),
        gt_missing=tuple(missing),
        gt_locations=None if gt is None else Summary.of([float(len(g.locations)) for g in covered]),
        scored=len(scored) == len(episodes),
    )
