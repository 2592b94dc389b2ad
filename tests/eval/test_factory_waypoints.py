"""The eval configuration's options of the embedded parts: the depth predictor's forward
bonus and back weight, the heuristic navigator's move-length weight."""

from __future__ import annotations

import pytest

from himemvln.errors import ConfigError
from himemvln.eval.config import load_config
from himemvln.eval.factory import build_agent


def predictor(*overrides: str):  # type: ignore[no-untyped-def]
    return build_agent(load_config(None, ["localer.enabled=false", *overrides])).waypoints


def test_max_candidates_can_be_set() -> None:
    assert predictor("waypoints.max_candidates=3").config.max_candidates == 3


# (setting, the predictor option it sets, that option's default, a value to set, one out of
# range)
DEPTH_SETTINGS = [
    ("forward_bonus", "forward_bonus", 0.0, 0.75, -1),
    ("back_weight", "back_weight", 0.0, 1.0, 2),
]


@pytest.mark.parametrize(("setting", "option", "default", "value", "bad"), DEPTH_SETTINGS)
def test_depth_setting_defaults_to_the_predictors_and_can_be_set(
    setting: str, option: str, default: float, value: float, bad: float
) -> None:
    assert getattr(predictor().config, option) == default
    assert getattr(predictor(f"waypoints.{setting}={value}").config, option) == value


@pytest.mark.parametrize(("setting", "option", "default", "value", "bad"), DEPTH_SETTINGS)
def test_depth_setting_is_refused_where_it_means_nothing_or_out_of_range(
    setting: str, option: str, default: float, value: float, bad: float
) -> None:
    with pytest.raises(ConfigError, match=setting):
        predictor(
            "waypoints.predictor=cwp", "waypoints.checkpoint=x.pth", f"waypoints.{setting}={value}"
        )
    with pytest.raises(ConfigError, match=setting):
        load_config(None, [f"waypoints.{setting}={bad}"])


def test_the_navigator_section_is_the_chosen_navigators_own_config() -> None:
    from himemvln.eval.factory import build_navigator
    from himemvln.navigator import HeuristicConfig, LLMConfig

    # every HeuristicConfig field is a key, with the navigator's default and no other name
    assert build_navigator(load_config(None, [])).config == HeuristicConfig()
    off = build_navigator(load_config(None, ["navigator.w_distance=0", "navigator.w_back=0.1"]))
    assert off.config == HeuristicConfig(w_distance=0.0, w_back=0.1)
    llm = load_config(None, ["navigator.kind=llm", "navigator.max_retries=1"]).navigator
    assert llm.kind == "llm" and llm.llm_config() == LLMConfig(max_retries=1)
    # another kind's key is refused by the section, naming the kind's keys
    with pytest.raises(
        ConfigError,
        match=r"'navigator.w_distance' is not an option of "
        r"navigator.kind=llm; its options: navigator.kind, navigator.url",
    ):
        load_config(None, ["navigator.kind=llm", "navigator.w_distance=0.3"])
    with pytest.raises(
        ConfigError,
        match=r"--set navigator.match_low=0.9: navigator: .*"
        r"HeuristicConfig: need 0 <= match_low < match_high",
    ):
        load_config(None, ["navigator.match_low=0.9"])
    # the key's old name is refused naming the new one
    with pytest.raises(
        ConfigError,
        match=r"'navigator.move_length_weight' is now "
        r"'navigator.w_distance'",
    ):
        load_config(None, ["navigator.move_length_weight=0"])
