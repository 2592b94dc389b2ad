"""Typed configuration of an evaluation run: one model per component.

Loaded from YAML (``--config FILE.yaml``) with ``--set section.key=value`` overrides on top.
Every model forbids unknown keys, and the error lists the valid ones, so a typo never runs
an experiment with a silently ignored setting.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, get_args

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from himemvln.core import DEPTH_SIZE, MAX_DECISION_STEPS, RGB_SIZE
from himemvln.errors import ConfigError
from himemvln.navigator.llm_client import API_KEY_ENV, LLMConfig


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class EnvSettings(_Section):
    kind: Literal["house", "habitat", "mesh"] = "house"
    rgb_size: int = Field(RGB_SIZE, ge=16, le=1024)
    depth_size: int = Field(DEPTH_SIZE, ge=16, le=1024)
    semantic: bool = True
    max_decision_steps: int = Field(MAX_DECISION_STEPS, ge=1, le=500)
    allow_sliding: bool = True
    scenes_dir: str | None = None  # habitat / mesh scenes
    up_axis: Literal["auto", "y", "z"] = "auto"  # mesh scenes: Matterport's raw meshes are z-up
    # mesh scenes (docs/mesh.md): auto shows real textures unlit, shades untextured meshes
    lighting: Literal["auto", "lambert", "textured", "flat"] = "auto"
    # habitat-sim >= 0.2: the scenes' dataset config (Matterport: mp3d.scene_dataset_config.json)
    scene_dataset_config: str | None = None
    # habitat-sim in its own Python (docs/habitat.md): start a sidecar per worker with this
    # interpreter, or use a running one (unix:///path, tcp://127.0.0.1:PORT; the token in
    # $HIMEMVLN_HABITAT_TOKEN); neither: habitat-sim in this process
    habitat_python: str | None = None
    habitat_server: str | None = None


class _KindSection(_Section):
    """One kind of a component (a discriminated union on ``_kind_key``): its options, named
    as the component's constructor names them, so the factory passes them as they are; an
    unset (None) option takes the component's own default."""

    _kind_key: ClassVar[str]
    _union_keys: ClassVar[frozenset[str]] = frozenset()  # every kind's keys (set below)

    @model_validator(mode="before")
    @classmethod
    def _drop_other_kinds_nulls(cls, data: Any) -> Any:
        # config.yaml before the union listed every key of the section, other kinds' as null
        if not isinstance(data, dict):
            return data
        return {k: v for k, v in data.items()
                if k in cls.model_fields or k not in cls._union_keys or v is not None}  # fmt: skip

    def options(self) -> dict[str, Any]:
        return self.model_dump(exclude={self._kind_key}, exclude_none=True)


def _close_union(*kinds: type[_KindSection]) -> None:
    keys = frozenset().union(*(k.model_fields for k in kinds))
    for kind in kinds:
        kind._union_keys = keys


class _WaypointSection(_KindSection):
    _kind_key = "predictor"


class DepthWaypointSettings(_WaypointSection):
    """``waypoints.predictor=depth`` (perception.waypoints.depth, DepthWaypointConfig)."""

    predictor: Literal["depth"] = "depth"
    max_candidates: int = Field(5, ge=1, le=12)
    # the bonus of the directions ahead (None: the predictor's, 0 = off); see
    # DepthWaypointConfig.forward_bonus for what it buys and costs
    forward_bonus: float | None = Field(None, ge=0.0)
    # worth of covering the way back after a move, relative to the other directions (None:
    # the predictor's, 0; 1 spreads them evenly); see DepthWaypointConfig.back_weight
    back_weight: float | None = Field(None, ge=0.0, le=1.0)


class CwpWaypointSettings(_WaypointSection):
    """``waypoints.predictor=cwp`` (perception.waypoints.cwp; the published weights)."""

    predictor: Literal["cwp"]
    max_candidates: int = Field(5, ge=1, le=12)
    checkpoint: str  # the CWP predictor's weights


_close_union(DepthWaypointSettings, CwpWaypointSettings)
WaypointSettings = Annotated[
    DepthWaypointSettings | CwpWaypointSettings, Field(discriminator="predictor")
]


class _EncoderSection(_KindSection):
    _kind_key = "name"


class EfficientNetSettings(_EncoderSection):
    """``encoder.name=efficientnet-lite0`` (perception.encoders.efficientnet)."""

    name: Literal["efficientnet-lite0"] = "efficientnet-lite0"
    projection_dim: int | None = Field(None, ge=1)  # a fixed orthogonal projection after pooling
    # where the network runs; unset: the encoder's default, resolved here so that the run's
    # config.yaml names it; see himemvln.perception.encoders.runtime
    backend: Literal["torch", "onnxruntime", "openvino"] | None = None

    @field_validator("backend")
    @classmethod
    def _default_backend(cls, value: str | None) -> str:
        if value is not None:
            return value
        from himemvln.perception.encoders.efficientnet import DEFAULT_BACKEND

        return DEFAULT_BACKEND


def _openclip_default_model() -> str:
    from himemvln.perception.encoders.openclip import DEFAULT_MODEL

    return DEFAULT_MODEL


class OpenClipSettings(_EncoderSection):
    """``encoder.name=openclip`` (perception.encoders.openclip; the extra ``[clip]``)."""

    name: Literal["openclip"]
    model: str = Field(default_factory=_openclip_default_model)  # e.g. ViT-B-16-SigLIP
    checkpoint: str | None = None  # local checkpoint file or directory (nothing downloads)
    backend: Literal["torch"] = "torch"  # open_clip runs on torch only


_close_union(EfficientNetSettings, OpenClipSettings)
EncoderSettings = Annotated[EfficientNetSettings | OpenClipSettings, Field(discriminator="name")]
# a union section without its kind key is the default kind's
_DEFAULT_KINDS: dict[str, type[_KindSection]] = {
    "waypoints": DepthWaypointSettings, "encoder": EfficientNetSettings,
}  # fmt: skip


class DescriberSettings(_Section):
    tagger: Literal["sim", "vlm", "ram", "none"] = "sim"


class LocalerSettings(_Section):
    enabled: bool = True
    initial_threshold: float = Field(0.85, gt=0.0, le=1.0)
    momentum: float = Field(0.15, ge=0.0, le=1.0)
    # The space the Localer compares views in (centred, reduced): None takes the one the
    # package ships for the encoder, "none" compares raw features, else a .npz written by
    # 'himemvln calibrate-localer --save-feature-space'.
    feature_space: str | None = None


class GlobalerSettings(_Section):
    enabled: bool = True
    extractor: Literal["rules", "llm"] = "rules"
    last_k: int = Field(5, ge=1, le=50)
    # the file of the LLM's schema answers (extractor=llm); unset: the default one
    # ($HIMEMVLN_CACHE/schema_cache.json, else ~/.cache/himemvln/), resolved here so that
    # config.yaml names it; '' keeps no cache (every schema call reaches the server)
    schema_cache: str | None = None

    @field_validator("schema_cache")
    @classmethod
    def _resolve_schema_cache(cls, value: str | None, info: ValidationInfo) -> str | None:
        if value is not None or info.data.get("extractor") != "llm":
            return value
        from himemvln.memory.globaler import default_cache_path

        return str(default_cache_path())


_LLM = LLMConfig()  # one set of LLM defaults: the client's


class NavigatorSettings(_Section):
    kind: Literal["heuristic", "llm"] = "heuristic"
    # one endpoint, or several: each worker is pinned to one (eval/executors/endpoints.py)
    llm_url: str | list[str] = _LLM.url
    model: str = _LLM.model
    api_key_env: str = API_KEY_ENV
    vision: bool = _LLM.vision
    timeout_s: float = Field(_LLM.timeout_s, gt=0)  # each attempt once the server answered
    first_call_timeout_s: float = Field(_LLM.first_call_timeout_s, gt=0)  # a cold prompt
    max_tokens: int = Field(_LLM.max_tokens, ge=16)
    temperature: float = Field(_LLM.temperature, ge=0.0, le=2.0)
    # "auto": negotiated with the server at the start of the run, which pins the result here
    response_format: Literal["auto", "json_schema", "json_object", "none"] = _LLM.response_format
    # heuristic navigator: the weight of a candidate's move length (None: its default, 0.3;
    # 0 = the navigator before it preferred longer moves); see HeuristicConfig.w_distance
    move_length_weight: float | None = Field(None, ge=0.0)


class AgentSettings(_Section):
    stop_protocol: Literal["navigator", "fixed"] = "navigator"
    fixed_steps: int = Field(6, ge=1, le=50)  # Open-Nav's fixed-length protocol
    # drop candidates whose landing point the env's is_navigable rejects (house, mesh,
    # habitat); off: a robot has no such test, and on house scenes it changes candidates
    # (docs/mesh.md)
    navigable_candidates: bool = False


class RunSettings(_Section):
    split: str = "house-val"
    episodes: str | None = None  # an R2R-CE file instead of a built-in split
    gt: str | None = None
    limit: int | None = Field(None, ge=1)
    workers: int = Field(1, ge=1, le=64)
    seed: int = 0
    protocol: Literal["vlnce", "opennav"] = "vlnce"
    # circuit breaker: this many errored episodes in a row stop the run (0: never stop)
    max_consecutive_errors: int = Field(3, ge=0)
    retry_errors: bool = True  # a rerun runs the errored episodes again
    # per-step view strips for the viewer and videos (eval/step_images.py): px per view, 0 off
    step_images: int = Field(64, ge=0, le=512)


class ExecutorSettings(_Section):
    """Where the episodes run (docs/cluster.md); none of it changes what an episode scores."""

    kind: Literal["local", "ray"] = "local"  # local: run.workers processes on this machine
    # ray: None starts a local Ray instance, "auto" joins the running cluster, or host:port
    ray_address: str | None = None
    workers: int | None = Field(None, ge=1)  # ray actors; None: what the cluster's CPUs offer
    cpus_per_worker: float = Field(1.0, gt=0)
    gpus_per_worker: float = Field(0.0, ge=0)
    # a worker that dies mid-episode is replaced and the episode retried this many times
    max_retries: int = Field(2, ge=0)
    # paths every node must hold (checked at actor start, beside the run's scenes and data)
    required_paths: list[str] = []


# Keys that may change when a run is resumed: they do not change what an episode scores.
RESUMABLE_RUN_KEYS = (
    "limit", "workers", "protocol", "max_consecutive_errors", "retry_errors", "step_images",
)  # fmt: skip
RESUMABLE_NAVIGATOR_KEYS = ("llm_url", "api_key_env")
# Where the schema answers are cached: a cached answer is the same model's answer.
RESUMABLE_GLOBALER_KEYS = ("schema_cache",)


class EvalConfig(_Section):
    run: RunSettings = RunSettings()
    env: EnvSettings = EnvSettings()
    waypoints: WaypointSettings = DepthWaypointSettings()
    encoder: EncoderSettings = EfficientNetSettings()
    describer: DescriberSettings = DescriberSettings()
    localer: LocalerSettings = LocalerSettings()
    globaler: GlobalerSettings = GlobalerSettings()
    navigator: NavigatorSettings = NavigatorSettings()
    agent: AgentSettings = AgentSettings()
    executor: ExecutorSettings = ExecutorSettings()

    @model_validator(mode="before")
    @classmethod
    def _default_kinds(cls, data: Any) -> Any:
        # options without their section's kind key are the default kind's
        if not isinstance(data, dict):
            return data
        out = dict(data)
        for section, kind in _DEFAULT_KINDS.items():
            options = out.get(section)
            if isinstance(options, dict) and kind._kind_key not in options:
                key = kind._kind_key
                out[section] = {key: kind.model_fields[key].default, **options}
        return out

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def behaviour_dict(self) -> dict[str, Any]:
        """The settings that change what an episode does (not how many run, nor how fast).

        Resuming compares these: adding ``--limit`` or ``--workers`` to a resumed run is fine,
        changing the navigator is not. Where the LLM server is and which variable holds its key
        do not change results (the model it serves is in the run's provenance).
        """
        data = self.to_dict()
        for key in RESUMABLE_RUN_KEYS:
            data["run"].pop(key)
        for key in RESUMABLE_NAVIGATOR_KEYS:
            data["navigator"].pop(key)
        for key in RESUMABLE_GLOBALER_KEYS:
            data["globaler"].pop(key)
        data.pop("executor")
        return data

    def fingerprint(self) -> str:
        blob = json.dumps(self.behaviour_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def _section_models(annotation: Any) -> list[type[BaseModel]]:
    """The models a section may be: one, or each kind of a discriminated union."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [a for a in get_args(annotation) if isinstance(a, type) and issubclass(a, BaseModel)]


def _describe_fields(model: type[BaseModel], prefix: str = "") -> list[str]:
    names = []
    for name, field in model.model_fields.items():
        models = _section_models(field.annotation)
        if not models:
            names.append(f"{prefix}{name}")
        for sub in models:
            names.extend(k for k in _describe_fields(sub, f"{prefix}{name}.") if k not in names)
    return names


VALID_KEYS: tuple[str, ...] = tuple(_describe_fields(EvalConfig))


@dataclass(frozen=True)
class Setting:
    """One value a command-line flag sets: the config ``key`` (``section.key``), its typed
    ``value`` (validated as it is, never re-read as YAML) and the ``flag`` an error names."""

    key: str
    value: Any
    flag: str


def _source_of(loc: tuple[Any, ...], sources: Mapping[str, str]) -> str:
    """Who set the key at ``loc`` (or the section above it): a flag, --set, the file."""
    parts = [str(p) for p in loc]
    for end in range(len(parts), 0, -1):
        source = sources.get(".".join(parts[:end]))
        if source is not None:
            return source
    # a section's own error (a missing key): blame what set the keys under it, or beside it
    for prefix in (".".join(parts) + ".", ".".join(parts[:-1]) + "."):
        near = sorted({v for k, v in sources.items() if prefix != "." and k.startswith(prefix)})
        if near:
            return ", ".join(near)
    return "the defaults"


def _format_validation_error(exc: ValidationError, sources: Mapping[str, str]) -> str:
    lines = ["invalid configuration"]
    for err in exc.errors():
        where, kind = _without_kind(tuple(err["loc"]))
        loc = ".".join(str(p) for p in where)
        origin = _source_of(where, sources)
        if err["type"] == "extra_forbidden" and kind is not None:
            section = str(where[0])
            key, model = _kind_model(section, kind)
            options = ", ".join(f"{section}.{k}" for k in model.model_fields)
            lines.append(f"  {origin}: {loc!r} is not an option of {section}.{key}={kind}; "
                         f"its options: {options}")  # fmt: skip
        elif err["type"] == "missing":
            lines.append(f"  {origin}: {loc} is required here: --set {loc}=...")
        elif err["type"] == "extra_forbidden":
            section = loc.rsplit(".", 1)[0] if "." in loc else ""
            valid = [k for k in VALID_KEYS if k.startswith(section + ".")] if section else None
            if not valid:
                valid = sorted(EvalConfig.model_fields)
            lines.append(f"  {origin}: unknown key {loc!r}. Valid keys: {', '.join(valid)}")
        else:
            lines.append(f"  {origin}: {loc}: {err['msg']} (got {err.get('input')!r})")
    return "\n".join(lines)


def _unknown_key_hint(key: str) -> str:
    """'unknown key ... did you mean ...? Valid keys: <the section's keys>'."""
    import difflib

    section = key.split(".", 1)[0]
    same = [k for k in VALID_KEYS if k.startswith(section + ".")]
    close = difflib.get_close_matches(key, VALID_KEYS, n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    return f"unknown key {key!r}.{hint} Valid keys: {', '.join(same or VALID_KEYS)}"


def _field_annotation(key: str) -> Any:
    section, name = key.split(".", 1)
    models = _section_models(EvalConfig.model_fields[section].annotation)
    return next(m.model_fields[name].annotation for m in models if name in m.model_fields)


def _without_kind(loc: tuple[Any, ...]) -> tuple[tuple[Any, ...], str | None]:
    """A union section's error location names the kind after the section: drop it."""
    field = EvalConfig.model_fields.get(str(loc[0])) if loc else None
    if field is not None and len(loc) >= 2 and len(_section_models(field.annotation)) > 1:
        return (loc[0], *loc[2:]), str(loc[1])
    return loc, None


def _kind_model(section: str, kind: str) -> tuple[str, type[BaseModel]]:
    """The discriminator key and the model of ``kind`` in a union section."""
    for model in _section_models(EvalConfig.model_fields[section].annotation):
        for name, field in model.model_fields.items():
            if kind in get_args(field.annotation):
                return name, model
    raise KeyError(f"{section}: no kind {kind!r}")


def _parse_value(key: str, text: str) -> Any:
    """A ``--set`` value: YAML scalars (3 -> int, 0.5 -> float, true -> bool, null -> None,
    [a, b] -> a list), except where the key takes the text as it is (a string key given
    ``2024`` or ``yes`` keeps the text)."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if value is None or isinstance(value, str):
        return value
    adapter: TypeAdapter[Any] = TypeAdapter(_field_annotation(key))
    try:
        adapter.validate_python(value)
    except ValidationError:
        try:
            adapter.validate_python(text)
        except ValidationError:
            return value  # neither fits: the error shows the value as YAML read it
        return text
    return value


def _set_key(data: dict[str, Any], key: str, value: Any) -> None:
    *sections, name = key.split(".")
    node = data
    for part in sections:
        node = node.setdefault(part, {})
    node[name] = value


def apply_overrides(
    data: dict[str, Any], overrides: Sequence[str], sources: dict[str, str] | None = None
) -> dict[str, Any]:
    """Apply ``section.key=value`` strings to a nested dict (copying it); ``sources`` gets
    each key's ``--set`` item, for errors."""
    result = json.loads(json.dumps(data))
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected section.key=value, e.g. env.rgb_size=64")
        key, value = item.split("=", 1)
        key = key.strip()
        if key not in VALID_KEYS:
            raise ConfigError(f"--set {key!r}: {_unknown_key_hint(key)}")
        _set_key(result, key, _parse_value(key, value))
        if sources is not None:
            sources[key] = f"--set {item}"
    return result


def apply_settings(
    data: dict[str, Any], settings: Sequence[Setting], sources: dict[str, str]
) -> dict[str, Any]:
    """Apply typed flag values to a nested dict (copying it); ``sources`` gets each flag."""
    result = json.loads(json.dumps(data))
    for setting in settings:
        if setting.key not in VALID_KEYS:
            raise ConfigError(f"{setting.flag}: {_unknown_key_hint(setting.key)}")
        _set_key(result, setting.key, setting.value)
        sources[setting.key] = setting.flag
    return result


def _leaf_keys(data: Mapping[str, Any], prefix: str = "") -> list[str]:
    keys = []
    for key, value in data.items():
        if isinstance(value, Mapping):
            keys.extend(_leaf_keys(value, f"{prefix}{key}."))
        else:
            keys.append(f"{prefix}{key}")
    return keys


def load_config(
    path: str | Path | None = None,
    overrides: Sequence[str] | None = None,
    base: dict[str, Any] | None = None,
    flags: Sequence[Setting] = (),
) -> EvalConfig:
    """Read a YAML config (or start from defaults), apply the flags, then the ``--set``
    overrides, validate. An error names where each bad value came from: the flag, the
    ``--set`` item, the file, or the defaults."""
    data: dict[str, Any] = dict(base or {})
    sources: dict[str, str] = {}
    if path is not None:
        try:
            loaded = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read the configuration file: {exc}") from exc
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
        if loaded is None:
            loaded = {}
        if not isinstance(loaded, dict):
            raise ConfigError(f"{path}: the top level must be a mapping of sections")
        data = _deep_merge(data, loaded)
        sources.update((key, str(path)) for key in _leaf_keys(loaded))
    data = apply_settings(data, flags, sources)
    data = apply_overrides(data, overrides or [], sources)
    try:
        return EvalConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_validation_error(exc, sources)) from None


def _deep_merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for key, value in b.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def dump_config(config: EvalConfig, path: Path) -> None:
    path.write_text(yaml.safe_dump(config.to_dict(), sort_keys=False), encoding="utf-8")


def config_differences(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    """Human-readable list of keys whose values differ between two config dicts."""
    diffs = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        name = f"{prefix}{key}"
        if isinstance(a, dict) and isinstance(b, dict):
            diffs.extend(config_differences(a, b, name + "."))
        elif a != b:
            diffs.append(f"{name}: {a!r} -> {b!r}")
    return diffs
