"""himemvln.perception: a panorama -> candidate waypoints, view embeddings, candidate text.

Imports only :mod:`himemvln.core` (and numpy) at import time; torch-backed parts (the CWP,
the encoders) load when built, through :func:`make_waypoint_predictor` / :func:`make_encoder`.
"""

from himemvln.perception.describe import (
    CandidateDescription,
    ObjectLister,
    SimSemanticsTagger,
    SpatialDescriber,
    Tagger,
    ViewTags,
    VisibleObject,
    VLMTagger,
    candidates_text,
    describe_candidates,
)
from himemvln.perception.encoders import ImageEncoder
from himemvln.perception.registry import (
    ENCODERS,
    TAGGERS,
    WAYPOINT_PREDICTORS,
    make_encoder,
    make_tagger,
    make_waypoint_predictor,
)
from himemvln.perception.waypoints import DepthWaypointPredictor, WaypointPredictor

__all__ = [
    "ENCODERS",
    "TAGGERS",
    "WAYPOINT_PREDICTORS",
    "CandidateDescription",
    "DepthWaypointPredictor",
    "ImageEncoder",
    "ObjectLister",
    "SimSemanticsTagger",
    "SpatialDescriber",
    "Tagger",
    "VLMTagger",
    "ViewTags",
    "VisibleObject",
    "WaypointPredictor",
    "candidates_text",
    "describe_candidates",
    "make_encoder",
    "make_tagger",
    "make_waypoint_predictor",
]
