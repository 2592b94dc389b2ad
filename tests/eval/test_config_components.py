"""The eval configuration's component sections are the components' own configs: one key per
field, named and defaulted as the component names and defaults it, other kinds' keys refused,
and a config.yaml of an earlier run read as the settings it ran with."""

from __future__ import annotations

import dataclasses
import inspect
from pathlib import Path
from typing import Any

import pytest

from himemvln.agent import AgentConfig
from himemvln.envs import ENVIRONMENTS, make_env
from himemvln.envs.habitat.adapter import make_habitat_env
from himemvln.envs.house.env import HouseEnv, HouseEnvConfig
from himemvln.envs.mesh.env import MeshEnvConfig
from himemvln.errors import ConfigError, UnknownNameError
from himemvln.eval.config import EvalConfig, component_fields, load_config
from himemvln.memory import GlobalerConfig, LocalerConfig
from himemvln.navigator import NAVIGATORS, HeuristicConfig, LLMConfig
from himemvln.perception.describe.taggers import RAMTagger, SimSemanticsTagger, VLMTagger
from himemvln.perception.waypoints.depth import DepthWaypointConfig

# (overrides that choose the kind, section, component, its fields the run sets itself, the
# section's keys that are not the component's fields)
SECTIONS = [
    ([], "navigator", HeuristicConfig, set(), {"kind"}),
    (["navigator.kind=llm"], "navigator", LLMConfig, set(), {"kind"}),
    ([], "env", HouseEnvConfig, {"render_threads"}, {"kind", "scenes_dir"}),
    (["env.kind=mesh"], "env", MeshEnvConfig, {"render_threads"}, {"kind", "scenes_dir"}),
    ([], "localer", LocalerConfig, {"schedule", "view_weights", "candidate_weights"},
     {"initial_threshold"}),
    ([], "globaler", GlobalerConfig, set(), set()),
    ([], "agent", AgentConfig, {"max_decision_steps"}, set()),
    ([], "waypoints", DepthWaypointConfig, set(), {"predictor"}),
]  # fmt: skip


@pytest.mark.parametrize(("overrides", "section", "component", "run_owned", "own"), SECTIONS)
def test_a_section_is_its_components_config(
    overrides: list[str], section: str, component: Any, run_owned: set[str], own: set[str]
) -> None:
    settings = getattr(load_config(None, overrides), section)
    fields = {f.name for f in dataclasses.fields(component)}
    assert set(type(settings).model_fields) - own == fields - run_owned  # no renames
    assert component(**settings.options()) == component()  # its defaults, unset or not


def test_the_habitat_section_is_make_habitat_envs_options() -> None:
    env = load_config(None, ["env.kind=habitat"]).env
    params = inspect.signature(make_habitat_env).parameters
    keyword = {n: p.default for n, p in params.items() if p.kind is p.KEYWORD_ONLY}
    # semantic cameras follow the tagger (describer.tagger=sim), not a key
    assert env.options() == {k: v for k, v in keyword.items() if k != "semantic"}


@pytest.mark.parametrize(
    ("tagger", "component"), [("sim", SimSemanticsTagger), ("vlm", VLMTagger), ("ram", RAMTagger)]
)
def test_the_describer_section_is_the_taggers_options(tagger: str, component: type) -> None:
    describer = load_config(None, [f"describer.tagger={tagger}"]).describer
    params = inspect.signature(component).parameters
    defaults = {n: p.default for n, p in params.items() if p.default is not p.empty}
    # the spatial describer is an object the tagger builds itself
    assert describer.options() == {k: v for k, v in defaults.items() if k != "describer"}
    assert load_config(None, ["describer.tagger=none"]).describer.options() == {}


def test_defaults_are_read_from_the_component_not_copied() -> None:
    @dataclasses.dataclass(frozen=True)
    class Knobs:
        weight: float = 0.25
        name: str = "a"
        sizes: tuple[int, ...] = dataclasses.field(default_factory=lambda: (1, 2))

    fields = component_fields(Knobs, exclude={"name"})
    assert set(fields) == {"weight", "sizes"}
    assert fields["weight"][1].default == 0.25
    assert fields["sizes"][1].default_factory() == (1, 2)


def test_another_kinds_key_is_refused_naming_the_kinds_keys(tmp_path: Path) -> None:
    with pytest.raises(
        ConfigError,
        match=r"--set env.up_axis=z: 'env.up_axis' is not an option "
        r"of env.kind=house; its options: env.scenes_dir, env.kind, env.rgb_size",
    ):
        load_config(None, ["env.up_axis=z"])
    assert load_config(None, ["env.kind=mesh", "env.up_axis=z"]).env.up_axis == "z"
    path = tmp_path / "c.yaml"
    path.write_text("env:\n  kind: mesh\n  habitat_python: /usr/bin/python3\n")
    with pytest.raises(
        ConfigError,
        match=rf"{path}: 'env.habitat_python' is not an option of "
        r"env.kind=mesh",
    ):
        load_config(path)
    with pytest.raises(
        ConfigError,
        match=r"--set env.kind=moon: env.kind: 'moon' is unknown; "
        r"expected 'house', 'habitat', 'mesh'",
    ):
        load_config(None, ["env.kind=moon"])


def test_the_components_own_checks_run_when_the_config_is_read() -> None:
    with pytest.raises(
        ConfigError,
        match=r"--set localer.novelty_new=0.9: localer: .*"
        r"novelty_new \(0.9\) < novelty_seen",
    ):
        load_config(None, ["localer.novelty_new=0.9"])
    with pytest.raises(
        ConfigError,
        match=r"--set navigator.url=ftp://x: navigator: .*LLMConfig: "
        r"invalid url='ftp://x'",
    ):
        load_config(None, ["navigator.kind=llm", "navigator.url=ftp://x"])
    with pytest.raises(
        ConfigError,
        match=r"env.rgb_size: Input should be greater than or equal "
        r"to 16",
    ):
        load_config(None, ["env.rgb_size=8"])


def test_renamed_keys_are_refused_naming_the_new_one() -> None:
    with pytest.raises(ConfigError, match=r"'navigator.llm_url' is now 'navigator.url'"):
        load_config(None, ["navigator.llm_url=http://127.0.0.1:9/v1"])
    from himemvln.cli.eval import flag_settings
    from himemvln.cli.main import build_parser

    args = build_parser().parse_args(
        ["eval", "--navigator", "llm", "--llm-url", "http://h:1/v1", "--llm-url", "http://g:2/v1"]
    )
    config = load_config(None, flags=flag_settings(args))
    assert config.navigator.url == ["http://h:1/v1", "http://g:2/v1"]


# config.yaml as release 0.1.0 (320ad8f) wrote it: flat navigator and env sections
OLD_CONFIG = """\
run: {split: house-test, episodes: null, gt: null, limit: null, workers: 2, seed: 0,
      protocol: vlnce}
env: {kind: house, rgb_size: 224, depth_size: 256, semantic: true, max_decision_steps: 15,
      allow_sliding: true, scenes_dir: null, up_axis: auto}
waypoints: {predictor: depth, max_candidates: 5, checkpoint: null, forward_bonus: null,
            back_weight: null}
encoder: {name: efficientnet-lite0, checkpoint: null, model: null, projection_dim: null}
describer: {tagger: sim}
localer: {enabled: true, initial_threshold: 0.85, momentum: 0.15, feature_space: null}
globaler: {enabled: true, extractor: rules, last_k: 5}
navigator: {kind: NAV, llm_url: 'http://gpu:8001/v1', model: Qwen/Qwen2.5-VL-7B-Instruct,
            api_key_env: HIMEMVLN_API_KEY, vision: false, timeout_s: 60.0, max_tokens: 512,
            temperature: 0.0, move_length_weight: null}
agent: {stop_protocol: navigator, fixed_steps: 6}
"""


def test_an_earlier_runs_config_yaml_reads_as_the_settings_it_ran_with(tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    path.write_text(OLD_CONFIG.replace("NAV", "heuristic"))
    # the Localer of that release: the paper's (no ring), at its 0.85 schedule
    paper_localer = [
        "localer.initial_threshold=0.85",
        "localer.ring_matching=false",
        "localer.house_centring=0",
        "localer.depth_weight=0",
    ]
    now = load_config(None, ["run.split=house-test", "run.workers=2", *paper_localer])
    assert load_config(path).behaviour_dict() == now.behaviour_dict()
    assert load_config(path).behaviour_dict() != load_config(None).behaviour_dict()
    path.write_text(OLD_CONFIG.replace("NAV", "llm"))
    llm = load_config(path).navigator
    assert llm.kind == "llm" and llm.url == "http://gpu:8001/v1"
    assert llm.llm_config() == LLMConfig(url="http://gpu:8001/v1")
    # a resume compares the old file's settings with the new ones (eval/runner.py)
    old = EvalConfig.model_validate(
        {"navigator": {"kind": "heuristic", "llm_url": "http://x:1/v1", "move_length_weight": 0}}
    )
    assert old.navigator.w_distance == 0.0


def test_every_registered_environment_and_navigator_resolves(mini_split: dict[str, Path]) -> None:
    import importlib

    for table in (ENVIRONMENTS, NAVIGATORS):
        for spec in table.values():
            module, _, attr = spec.partition(":")
            assert callable(getattr(importlib.import_module(module), attr)), spec
    with pytest.raises(
        UnknownNameError, match="Unknown environment 'moon'. Available: habitat, house, mesh"
    ):
        make_env("moon", mini_split["houses"])
    env = make_env("house", mini_split["houses"], rgb_size=32, depth_size=32)
    assert isinstance(env, HouseEnv) and env.config.rgb_size == 32


def test_the_llm_schema_extractor_needs_an_llm_navigator() -> None:
    from himemvln.eval.factory import build_agent

    with pytest.raises(ConfigError, match="globaler.extractor=llm needs navigator.kind=llm"):
        build_agent(load_config(None, ["localer.enabled=false", "globaler.extractor=llm"]))
