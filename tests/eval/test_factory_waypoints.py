"""The eval configuration's options of the embedded parts: the depth predictor's forward
bonus and back weight, the heuristic navigator's move-length weight."""

from __future__ import annotations

import pytest

from himemvln.errors import ConfigError
from himemvln.eval.config import load_config
from himemvln.eval.factory import build_agent


def predictor(*overrides: str):  # type: ignore[no-untyped-def]
    return build_agent(load_config(None, ["localer.enabled=false", *overrides])).waypoints


def test_forward_bonus_is_off_by_default_and_can_be_set() -> None:
    assert predictor().config.w_forward == 0.0
    assert predictor("waypoints.forward_bonus=0.75").config.w_forward == 0.75
    assert predictor("waypoints.max_candidates=3").config.max_candidates == 3


def test_forward_bonus_is_refused_where_it_means_nothing() -> None:
    with pytest.raises(ConfigError, match="forward_bonus"):
        predictor("waypoints.predictor=cwp", "waypoints.checkpoint=x.pth",
                  "waypoints.forward_bonus=0.5")  # fmt: skip
    with pytest.raises(ConfigError, match="forward_bonus"):
        load_config(None, ["waypoints.forward_bonus=-1"])


def test_back_weight_defaults_to_the_predictors_and_can_be_set() -> None:
    assert predictor().config.w_back == 0.0
    assert predictor("waypoints.back_weight=1").config.w_back == 1.0
    with pytest.raises(ConfigError, match="back_weight"):
        predictor("waypoints.predictor=cwp", "waypoints.checkpoint=x.pth",
                  "waypoints.back_weight=1")  # fmt: skip
    with pytest.raises(ConfigError, match="back_weight"):
        load_config(None, ["waypoints.back_weight=2"])


def test_move_length_weight_sets_the_heuristic_navigators_preference() -> None:
    from himemvln.eval.factory import build_navigator

    assert build_navigator(load_config(None, [])).config.w_distance == 0.3
    off = build_navigator(load_config(None, ["navigator.move_length_weight=0"]))
    assert off.config.w_distance == 0.0
    with pytest.raises(ConfigError, match="move_length_weight"):
        build_navigator(load_config(None, ["navigator.kind=llm",
                                           "navigator.move_length_weight=0.3"]))  # fmt: skip
