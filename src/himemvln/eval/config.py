"""Typed configuration of an evaluation run: one model per component.

Loaded from YAML (``--config FILE.yaml``) with ``--set section.key=value`` overrides on top.
Every model forbids unknown keys, and the error lists the valid ones, so a typo never runs
an experiment with a silently ignored setting.

A component's section is generated from the component's own config (its dataclass fields,
or its constructor's parameters): the same names, the component's defaults read from it,
its own checks run when the config is read, so the factory passes the options as they are.
A component with kinds (env, waypoints, encoder, describer, navigator) is a discriminated
union on its kind key, each kind refusing another kind's keys.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import typing
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal, TypeVar, get_args

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)

from himemvln.agent.agent import AgentConfig
from himemvln.envs.habitat.adapter import make_habitat_env
from himemvln.envs.house.env import HouseEnvConfig
from himemvln.envs.mesh.env import MeshEnvConfig
from himemvln.errors import ConfigError
from himemvln.memory.globaler import GlobalerConfig
from himemvln.memory.localer import LocalerConfig, ThresholdSchedule
from himemvln.navigator.heuristic import HeuristicConfig
from himemvln.navigator.llm_client import LLMConfig
from himemvln.perception.describe.taggers import RAMTagger, SimSemanticsTagger, VLMTagger
from himemvln.perception.waypoints.base import MAX_CANDIDATES
from himemvln.perception.waypoints.depth import DepthWaypointConfig


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


_SectionT = TypeVar("_SectionT", bound="_ComponentSection")


# Bounds the config checks beyond the components' own checks (a bad value is refused with
# its source before anything is built): option name -> Field constraints.
_BOUNDS: dict[str, dict[str, float]] = {
    "rgb_size": {"ge": 16, "le": 1024}, "depth_size": {"ge": 16, "le": 1024},
    "max_decision_steps": {"ge": 1, "le": 500}, "fixed_steps": {"ge": 1, "le": 50},
    "w_distance": {"ge": 0.0}, "max_tokens": {"ge": 16}, "last_k": {"ge": 1, "le": 50},
    "max_candidates": {"ge": 1, "le": 12}, "forward_bonus": {"ge": 0.0},
    "back_weight": {"ge": 0.0, "le": 1.0},
}  # fmt: skip


_NAMED_PARAMETERS = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)


def component_fields(component: Any, exclude: Collection[str] = ()) -> dict[str, Any]:
    """``create_model`` definitions of a component's options: a dataclass's fields, or a
    function's (a class's constructor's) parameters that have a default, typed and with the
    component's own defaults (a default lives once, in the component), bounded as
    ``_BOUNDS`` says."""
    if dataclasses.is_dataclass(component):
        hints = typing.get_type_hints(component)
        params = [
            (f.name, hints[f.name], f.default, f.default_factory)
            for f in dataclasses.fields(component)
        ]
    else:
        params = [
            (p.name, p.annotation, p.default, dataclasses.MISSING)
            for p in inspect.signature(component, eval_str=True).parameters.values()
            if p.kind in _NAMED_PARAMETERS and p.default is not p.empty
        ]
    out: dict[str, Any] = {}
    for name, hint, default, factory in params:
        if name in exclude:
            continue
        bounds: dict[str, Any] = dict(_BOUNDS.get(name, {}))
        if default is not dataclasses.MISSING and default is not inspect.Parameter.empty:
            out[name] = (hint, Field(default=default, **bounds))
        elif factory is not dataclasses.MISSING:
            out[name] = (hint, Field(default_factory=factory, **bounds))
        else:
            out[name] = (hint, Field(**bounds))
    return out


class _ComponentSection(_Section):
    """A component's options, named and defaulted as the component names them (the keys
    are generated from it by :func:`_component_section`), plus the section's own keys
    that the factory resolves (a path, a list of endpoints)."""

    _component: ClassVar[Any] = None  # the dataclass (or function) the options are of
    _checks_itself: ClassVar[bool] = False  # a dataclass: building it runs its checks
    _option_keys: ClassVar[frozenset[str]] = frozenset()

    if TYPE_CHECKING:  # the generated options, typed by the component they build

        def __getattr__(self, name: str) -> Any: ...

    def options(self) -> dict[str, Any]:
        """The component's keyword arguments (the section's own keys left out)."""
        return {k: getattr(self, k) for k in type(self).model_fields if k in self._option_keys}

    @model_validator(mode="before")
    @classmethod
    def _nulls_are_defaults(cls, data: Any) -> Any:
        # an option set to null where the component takes no None is its default (how
        # config.yaml wrote "unset" before the options were the component's own)
        if not isinstance(data, dict):
            return data
        fields = cls.model_fields
        return {
            k: v
            for k, v in data.items()
            if v is not None or k not in fields or _takes_none(fields[k].annotation)
        }

    @model_validator(mode="after")
    def _component_accepts(self) -> Any:
        # the component's own checks (its __post_init__) run when the config is read
        if self._checks_itself:
            self._component(**self.options())
        return self


def _takes_none(annotation: Any) -> bool:
    return annotation is None or annotation is Any or type(None) in get_args(annotation)


def _component_section(
    name: str, base: type[_SectionT], component: Any, exclude: Collection[str] = ()
) -> type[_SectionT]:
    """The section model of ``component``: ``base`` (its kind key and own keys) plus every
    option of the component but ``exclude`` and what ``base`` declares itself."""
    fields = component_fields(component, {*exclude, *base.model_fields})
    model = create_model(name, __base__=base, __module__=__name__, **fields)
    model._component = component
    model._checks_itself = dataclasses.is_dataclass(component)
    model._option_keys = frozenset(fields)
    return model


class _KindSection(_ComponentSection):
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
        return {
            k: v
            for k, v in data.items()
            if k in cls.model_fields or k not in cls._union_keys or v is not None
        }

    def options(self) -> dict[str, Any]:
        if self._option_keys:
            return super().options()
        return self.model_dump(exclude={self._kind_key}, exclude_none=True)


def _close_union(*kinds: type[_KindSection]) -> None:
    keys = frozenset().union(*(k.model_fields for k in kinds))
    for kind in kinds:
        kind._union_keys = keys


# -- env: the chosen environment's own settings -------------------------------------------
class _EnvSection(_KindSection):
    _kind_key = "kind"
    # the scenes (habitat, mesh) or house specs, instead of the dataset's own folder
    scenes_dir: str | None = None


class _HouseEnvBase(_EnvSection):
    """``env.kind=house``: HouseEnvConfig (envs/house/env.py)."""

    kind: Literal["house"] = "house"


class _HabitatEnvBase(_EnvSection):
    """``env.kind=habitat``: make_habitat_env's options (envs/habitat/adapter.py; docs/habitat.md)."""

    kind: Literal["habitat"]


class _MeshEnvBase(_EnvSection):
    """``env.kind=mesh``: MeshEnvConfig (envs/mesh/env.py; docs/mesh.md)."""

    kind: Literal["mesh"]


class _WaypointSection(_KindSection):
    _kind_key = "predictor"


class _DepthWaypointBase(_WaypointSection):
    """``waypoints.predictor=depth``: DepthWaypointConfig (perception/waypoints/depth.py)."""

    predictor: Literal["depth"] = "depth"


class CwpWaypointSettings(_WaypointSection):
    """``waypoints.predictor=cwp`` (perception.waypoints.cwp; the published weights)."""

    predictor: Literal["cwp"]
    max_candidates: int = Field(default=MAX_CANDIDATES, ge=1, le=12)
    checkpoint: str  # the CWP predictor's weights


class _EncoderSection(_KindSection):
    _kind_key = "name"


class EfficientNetSettings(_EncoderSection):
    """``encoder.name=efficientnet-lite0`` (perception.encoders.efficientnet)."""

    name: Literal["efficientnet-lite0"] = "efficientnet-lite0"
    projection_dim: int | None = Field(
        default=None, ge=1
    )  # a fixed orthogonal projection after pooling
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


# -- describer: the chosen tagger's own options ---------------------------------------------
class _TaggerSection(_KindSection):
    _kind_key = "tagger"


class _SimTaggerBase(_TaggerSection):
    """``describer.tagger=sim``: SimSemanticsTagger's options (the simulator's labels)."""

    tagger: Literal["sim"] = "sim"


class _VlmTaggerBase(_TaggerSection):
    """``describer.tagger=vlm``: VLMTagger's options (the navigator's LLM lists objects)."""

    tagger: Literal["vlm"]


class _RamTaggerBase(_TaggerSection):
    """``describer.tagger=ram``: RAMTagger's options (Recognize-Anything)."""

    tagger: Literal["ram"]


class NoTaggerSettings(_TaggerSection):
    """``describer.tagger=none``: candidates without object names."""

    tagger: Literal["none"]


# -- memory: the Localer's and the Globaler's own settings ---------------------------------
def _initial_threshold() -> float:
    return ThresholdSchedule().thresholds[0]


class _LocalerBase(_ComponentSection):
    """``localer``: LocalerConfig (memory/localer.py), its numbers; the schedule and the
    feature space are objects, given here as what the factory builds them from."""

    # the schedule's first threshold; the factory shifts the default schedule to start here
    initial_threshold: float = Field(default_factory=_initial_threshold, gt=0.0, le=1.0)
    # The space the Localer compares views in (centred, reduced): None takes the one the
    # package ships for the encoder, "none" compares raw features, else a .npz written by
    # 'himemvln calibrate-localer --save-feature-space'.
    feature_space: str | None = None


class _GlobalerBase(_ComponentSection):
    """``globaler``: GlobalerConfig (memory/globaler.py)."""

    @model_validator(mode="before")
    @classmethod
    def _resolve_schema_cache(cls, data: Any) -> Any:
        # the LLM's answers are cached in a file named here, so that config.yaml names it
        if not isinstance(data, dict) or data.get("extractor") != "llm":
            return data
        if data.get("schema_cache") is not None:
            return data
        from himemvln.memory.globaler import default_cache_path

        return {**data, "schema_cache": str(default_cache_path())}


# -- navigator: the chosen navigator's own settings ----------------------------------------
class _NavigatorSection(_KindSection):
    _kind_key = "kind"


class _HeuristicNavigatorBase(_NavigatorSection):
    """``navigator.kind=heuristic``: HeuristicConfig (navigator/heuristic.py)."""

    kind: Literal["heuristic"] = "heuristic"


def _default_url() -> str:
    return str(LLMConfig().url)


class _LLMNavigatorBase(_NavigatorSection):
    """``navigator.kind=llm``: LLMConfig (navigator/llm_client.py), with ``url`` one endpoint
    or several (each worker is pinned to one: eval/executors/endpoints.py)."""

    kind: Literal["llm"]
    url: str | list[str] = Field(default_factory=_default_url)

    def endpoints(self) -> list[str]:
        """The run's LLM endpoints, each once."""
        urls = [self.url] if isinstance(self.url, str) else list(dict.fromkeys(self.url))
        if not urls:
            raise ConfigError("navigator.url: an empty list; give at least one endpoint URL")
        return urls

    def llm_config(self, url: str | None = None) -> LLMConfig:
        """The client's configuration for ``url`` (default: the first endpoint)."""
        return LLMConfig(url=url or self.endpoints()[0], **self.options())

    @model_validator(mode="after")
    def _each_endpoint_accepted(self) -> Any:
        for url in self.endpoints():
            self.llm_config(url)
        return self


class _AgentBase(_ComponentSection):
    """``agent``: AgentConfig (agent/agent.py); its decision-step limit is the env's."""


# Set by the run, not by the config: one render thread per worker (the runner parallelises
# episodes); habitat renders semantic cameras exactly when the tagger reads them (VLN-CE's 24).
_RUN_OWNED_ENV_KEYS = ("render_threads",)
# The Localer's schedule and weights are objects: initial_threshold and the code build them.
_LOCALER_OBJECTS = ("schedule", "view_weights", "candidate_weights")

if TYPE_CHECKING:  # mypy sees the bases; the generated models add the components' options
    SimTaggerSettings = _SimTaggerBase
    VlmTaggerSettings = _VlmTaggerBase
    RamTaggerSettings = _RamTaggerBase
    DescriberSettings = _SimTaggerBase | _VlmTaggerBase | _RamTaggerBase | NoTaggerSettings
    DepthWaypointSettings = _DepthWaypointBase
    HouseEnvSettings = _HouseEnvBase
    HabitatEnvSettings = _HabitatEnvBase
    MeshEnvSettings = _MeshEnvBase
    LocalerSettings = _LocalerBase
    GlobalerSettings = _GlobalerBase
    HeuristicNavigatorSettings = _HeuristicNavigatorBase
    LLMNavigatorSettings = _LLMNavigatorBase
    AgentSettings = _AgentBase
    EnvSettings = _HouseEnvBase | _HabitatEnvBase | _MeshEnvBase
    NavigatorSettings = _HeuristicNavigatorBase | _LLMNavigatorBase
    WaypointSettings = _DepthWaypointBase | CwpWaypointSettings
else:
    DepthWaypointSettings = _component_section(
        "DepthWaypointSettings", _DepthWaypointBase, DepthWaypointConfig
    )
    WaypointSettings = Annotated[
        DepthWaypointSettings | CwpWaypointSettings, Field(discriminator="predictor")
    ]
    # the tagger's helper objects are built by the tagger (describer) or the factory (chat)
    SimTaggerSettings = _component_section(
        "SimTaggerSettings", _SimTaggerBase, SimSemanticsTagger, ("describer",)
    )
    VlmTaggerSettings = _component_section(
        "VlmTaggerSettings", _VlmTaggerBase, VLMTagger, ("describer",)
    )
    RamTaggerSettings = _component_section("RamTaggerSettings", _RamTaggerBase, RAMTagger)
    DescriberSettings = Annotated[
        SimTaggerSettings | VlmTaggerSettings | RamTaggerSettings | NoTaggerSettings,
        Field(discriminator="tagger"),
    ]
    HouseEnvSettings = _component_section(
        "HouseEnvSettings", _HouseEnvBase, HouseEnvConfig, _RUN_OWNED_ENV_KEYS
    )
    HabitatEnvSettings = _component_section(
        "HabitatEnvSettings", _HabitatEnvBase, make_habitat_env, ("semantic",)
    )
    MeshEnvSettings = _component_section(
        "MeshEnvSettings", _MeshEnvBase, MeshEnvConfig, _RUN_OWNED_ENV_KEYS
    )
    LocalerSettings = _component_section(
        "LocalerSettings", _LocalerBase, LocalerConfig, _LOCALER_OBJECTS
    )
    GlobalerSettings = _component_section("GlobalerSettings", _GlobalerBase, GlobalerConfig)
    HeuristicNavigatorSettings = _component_section(
        "HeuristicNavigatorSettings", _HeuristicNavigatorBase, HeuristicConfig
    )
    LLMNavigatorSettings = _component_section("LLMNavigatorSettings", _LLMNavigatorBase, LLMConfig)
    AgentSettings = _component_section(
        "AgentSettings", _AgentBase, AgentConfig, ("max_decision_steps",)
    )
    EnvSettings = Annotated[
        HouseEnvSettings | HabitatEnvSettings | MeshEnvSettings, Field(discriminator="kind")
    ]
    NavigatorSettings = Annotated[
        HeuristicNavigatorSettings | LLMNavigatorSettings, Field(discriminator="kind")
    ]
_close_union(DepthWaypointSettings, CwpWaypointSettings)
_close_union(SimTaggerSettings, VlmTaggerSettings, RamTaggerSettings, NoTaggerSettings)
_close_union(HouseEnvSettings, HabitatEnvSettings, MeshEnvSettings)
_close_union(HeuristicNavigatorSettings, LLMNavigatorSettings)
# a union section without its kind key is the default kind's
_DEFAULT_KINDS: dict[str, type[_KindSection]] = {
    "waypoints": DepthWaypointSettings, "encoder": EfficientNetSettings,
    "env": HouseEnvSettings, "navigator": HeuristicNavigatorSettings,
    "describer": SimTaggerSettings,
}  # fmt: skip


class RunSettings(_Section):
    split: str = "house-val"
    episodes: str | None = None  # an R2R-CE file instead of a built-in split
    gt: str | None = None
    limit: int | None = Field(default=None, ge=1)
    workers: int = Field(default=1, ge=1, le=64)
    seed: int = 0
    protocol: Literal["vlnce", "opennav"] = "vlnce"
    # circuit breaker: this many errored episodes in a row stop the run (0: never stop)
    max_consecutive_errors: int = Field(default=3, ge=0)
    retry_errors: bool = True  # a rerun runs the errored episodes again
    # per-step view strips for the viewer and videos (eval/step_images.py): px per view, 0 off
    step_images: int = Field(default=64, ge=0, le=512)


class ExecutorSettings(_Section):
    """Where the episodes run (docs/cluster.md); none of it changes what an episode scores."""

    kind: Literal["local", "ray"] = "local"  # local: run.workers processes on this machine
    # ray: None starts a local Ray instance, "auto" joins the running cluster, or host:port
    ray_address: str | None = None
    workers: int | None = Field(
        default=None, ge=1
    )  # ray actors; None: what the cluster's CPUs offer
    cpus_per_worker: float = Field(default=1.0, gt=0)
    gpus_per_worker: float = Field(default=0.0, ge=0)
    # a worker that dies mid-episode is replaced and the episode retried this many times
    max_retries: int = Field(default=2, ge=0)
    # paths every node must hold (checked at actor start, beside the run's scenes and data)
    required_paths: list[str] = []


# Keys that may change when a run is resumed: they do not change what an episode scores.
RESUMABLE_RUN_KEYS = (
    "limit", "workers", "protocol", "max_consecutive_errors", "retry_errors", "step_images",
)  # fmt: skip
RESUMABLE_NAVIGATOR_KEYS = ("url", "api_key_env")
# Where the schema answers are cached: a cached answer is the same model's answer.
RESUMABLE_GLOBALER_KEYS = ("schema_cache",)


class EvalConfig(_Section):
    run: RunSettings = RunSettings()
    env: EnvSettings = HouseEnvSettings()
    waypoints: WaypointSettings = DepthWaypointSettings()
    encoder: EncoderSettings = EfficientNetSettings()
    describer: DescriberSettings = SimTaggerSettings()
    localer: LocalerSettings = LocalerSettings()
    globaler: GlobalerSettings = GlobalerSettings()
    navigator: NavigatorSettings = HeuristicNavigatorSettings()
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
        return _from_flat_layout(out)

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
            data["navigator"].pop(key, None)  # the heuristic navigator has neither
        for key in RESUMABLE_GLOBALER_KEYS:
            data["globaler"].pop(key)
        data.pop("executor")
        return data

    def fingerprint(self) -> str:
        blob = json.dumps(self.behaviour_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


# The Localer a flat-layout config.yaml ran with (release 0.1.0: the paper's, before the ring):
# keys it could not name, so a reader must not take today's defaults for them.
FLAT_LAYOUT_LOCALER = {"ring_matching": False, "house_centring": 0.0, "depth_weight": 0.0}
# Keys named otherwise before the navigator and env sections were the components' own.
RENAMED_KEYS = {
    "navigator.llm_url": "navigator.url", "navigator.move_length_weight": "navigator.w_distance",
}  # fmt: skip


def _new_name(section: str, key: str) -> str:
    return RENAMED_KEYS.get(f"{section}.{key}", f"{section}.{key}").split(".", 1)[1]


def _from_flat_layout(data: dict[str, Any]) -> dict[str, Any]:
    """A config.yaml written before the navigator and env sections were the chosen kind's own
    (every kind's keys in one flat section; ``navigator.llm_url`` marks it) read as the
    settings it ran with: renamed keys under their new names, nulls (the defaults) and the
    keys the chosen kind ignored (the other kinds') dropped."""
    navigator = data.get("navigator")
    old = {k.split(".")[1] for k in RENAMED_KEYS}
    if not isinstance(navigator, dict) or not old & set(navigator):
        return data
    out = dict(data)
    for section in ("navigator", "env"):
        options = out.get(section)
        if not isinstance(options, dict):
            continue
        renamed = {_new_name(section, str(k)): v for k, v in options.items() if v is not None}
        kind = renamed.get("kind")
        if not isinstance(kind, str):
            continue
        try:
            _, model = _kind_model(section, kind)
        except KeyError:
            continue  # an unknown kind: the validation names it
        out[section] = {k: v for k, v in renamed.items() if k in model.model_fields}
    if isinstance(out.get("localer"), dict):
        out["localer"] = {**FLAT_LAYOUT_LOCALER, **out["localer"]}
    return out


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
            lines.append(
                f"  {origin}: {loc!r} is not an option of {section}.{key}={kind}; "
                f"its options: {options}"
            )
        elif err["type"] == "union_tag_invalid":
            ctx = err.get("ctx", {})
            lines.append(
                f"  {origin}: {loc}.{ctx.get('discriminator', '').strip(chr(39))}: "
                f"{ctx.get('tag')!r} is unknown; expected {ctx.get('expected_tags')}"
            )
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

    if key in RENAMED_KEYS:
        return f"{key!r} is now {RENAMED_KEYS[key]!r}: set that instead"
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
