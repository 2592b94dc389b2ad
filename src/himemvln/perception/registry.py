"""Build perception components by name, e.g. from a config file or a CLI flag.

Names resolve to ``"module:Class"`` strings imported only when built (Gymnasium's ``make``
pattern), so choosing the weight-free depth predictor never imports the CWP's torch models,
and a missing optional extra only matters to whoever asks for it.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

from himemvln.errors import ConfigError, UnknownNameError
from himemvln.perception.describe.taggers import Tagger
from himemvln.perception.encoders.base import ImageEncoder
from himemvln.perception.waypoints.base import WaypointPredictor

WAYPOINT_PREDICTORS: dict[str, str] = {
    "depth": "himemvln.perception.waypoints.depth:DepthWaypointPredictor",
    "cwp": "himemvln.perception.waypoints.cwp:CWPWaypointPredictor",
}
ENCODERS: dict[str, str] = {
    "efficientnet-lite0": "himemvln.perception.encoders.efficientnet:EfficientNetLiteEncoder",
    "openclip": "himemvln.perception.encoders.openclip:OpenClipEncoder",
}
TAGGERS: dict[str, str] = {
    "sim": "himemvln.perception.describe.taggers:SimSemanticsTagger",
    "vlm": "himemvln.perception.describe.taggers:VLMTagger",
    "ram": "himemvln.perception.describe.taggers:RAMTagger",
}
DEFAULT_WAYPOINT_PREDICTOR = "depth"
DEFAULT_ENCODER = "efficientnet-lite0"
DEFAULT_TAGGER = "sim"


def _build(kind: str, table: dict[str, str], name: str, cfg: dict[str, Any]) -> Any:
    if name not in table:
        raise UnknownNameError(kind, name, sorted(table))
    module_name, _, attr = table[name].partition(":")
    cls = getattr(importlib.import_module(module_name), attr)
    signature = inspect.signature(cls)
    try:
        signature.bind(**cfg)
    except TypeError as exc:  # a misspelt option: say which component and what it accepts
        accepted = ", ".join(p for p in signature.parameters if p not in ("args", "kwargs"))
        raise ConfigError(f"{kind} {name!r}: {exc}; options: {accepted}") from exc
    return cls(**cfg)


def make_waypoint_predictor(
    name: str = DEFAULT_WAYPOINT_PREDICTOR, **cfg: Any
) -> WaypointPredictor:
    """``depth`` (weight-free, default) or ``cwp`` (needs the published checkpoints)."""
    predictor: WaypointPredictor = _build("waypoint predictor", WAYPOINT_PREDICTORS, name, cfg)
    return predictor


def make_encoder(name: str = DEFAULT_ENCODER, **cfg: Any) -> ImageEncoder:
    """``efficientnet-lite0`` (default; ``backend=`` onnxruntime, openvino or torch) or
    ``openclip`` (extra ``[clip]``, local checkpoint, torch only)."""
    encoder: ImageEncoder = _build("encoder", ENCODERS, name, cfg)
    return encoder


def make_tagger(name: str = DEFAULT_TAGGER, **cfg: Any) -> Tagger:
    """``sim`` (simulator labels, default), ``vlm`` (needs ``chat=``) or ``ram``."""
    tagger: Tagger = _build("tagger", TAGGERS, name, cfg)
    return tagger
