"""Candidate descriptions: objects, distances and rooms per candidate, and their text."""

from himemvln.perception.describe.candidates import (
    CandidateDescription,
    candidates_text,
    describe_candidates,
)
from himemvln.perception.describe.spatial import SpatialDescriber, SpatialFact
from himemvln.perception.describe.taggers import (
    ObjectLister,
    RAMTagger,
    SimSemanticsTagger,
    Tagger,
    ViewTags,
    VisibleObject,
    VLMTagger,
)

__all__ = [
    "CandidateDescription",
    "ObjectLister",
    "RAMTagger",
    "SimSemanticsTagger",
    "SpatialDescriber",
    "SpatialFact",
    "Tagger",
    "VLMTagger",
    "ViewTags",
    "VisibleObject",
    "candidates_text",
    "describe_candidates",
]
