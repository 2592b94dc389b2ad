"""Every registered perception name builds (or fails with its documented error)."""

from __future__ import annotations

import pytest

from himemvln.errors import ConfigError, MissingExtraError, UnknownNameError
from himemvln.perception import (
    ENCODERS,
    TAGGERS,
    WAYPOINT_PREDICTORS,
    make_encoder,
    make_tagger,
    make_waypoint_predictor,
)
from himemvln.perception.describe import Tagger
from himemvln.perception.waypoints import WaypointPredictor

WAYPOINT_CFG = {"depth": {}, "cwp": {"variant": "depth", "require_weights": False}}
TAGGER_CFG = {"sim": {}, "vlm": {"chat": lambda messages: "{}"}}


@pytest.mark.parametrize("name", sorted(WAYPOINT_PREDICTORS))
def test_every_waypoint_predictor_builds(name: str) -> None:
    assert isinstance(make_waypoint_predictor(name, **WAYPOINT_CFG[name]), WaypointPredictor)


@pytest.mark.parametrize("name", sorted(TAGGERS))
def test_every_tagger_builds_or_names_its_extra(name: str) -> None:
    if name == "ram":
        try:
            import ram  # noqa: F401
        except ImportError:
            with pytest.raises(MissingExtraError):
                make_tagger(name, checkpoint="ram_plus_swin_large_14m.pth")
            return
        pytest.skip("recognize-anything is installed; needs its checkpoint")
    assert isinstance(make_tagger(name, **TAGGER_CFG[name]), Tagger)


def test_encoders_registered() -> None:
    assert sorted(ENCODERS) == ["efficientnet-lite0", "openclip"]
    with pytest.raises(ConfigError, match="no local checkpoint"):
        make_encoder("openclip")  # the efficientnet build is covered in test_encoders


def test_unknown_names_list_the_available_ones() -> None:
    with pytest.raises(UnknownNameError, match="Unknown encoder 'clip'. Available: "):
        make_encoder("clip")
    with pytest.raises(UnknownNameError, match="Available: cwp, depth"):
        make_waypoint_predictor("nope")
    with pytest.raises(UnknownNameError, match="Available: ram, sim, vlm"):
        make_tagger("nope")


def test_bad_option_names_the_component() -> None:
    with pytest.raises(ConfigError, match="tagger 'sim'"):
        make_tagger("sim", min_shar=0.1)
    with pytest.raises(ConfigError, match="agent_radiuss"):
        make_waypoint_predictor("depth", agent_radiuss=0.2)
