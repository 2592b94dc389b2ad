"""The hierarchical memory: the Short-Term Localer and the Long-Term Globaler (core only)."""

from himemvln.memory.directions import DeadReckoning, MoveRecord, OriginEstimate
from himemvln.memory.embedding import (
    CANDIDATE_WEIGHTS,
    LOCATION_WEIGHTS,
    ViewWeights,
    fan_embeddings,
    location_embedding,
)
from himemvln.memory.globaler import (
    Globaler,
    GlobalerConfig,
    GlobalerStats,
    SchemaCache,
    SchemaLLM,
    default_cache_path,
    parse_schema_answer,
    schema_messages,
)
from himemvln.memory.graph import VisualGraphMemory
from himemvln.memory.localer import (
    PAPER_SCHEDULE,
    RAW_FEATURE_SCHEDULE,
    CandidateMemory,
    Localer,
    LocalerConfig,
    Localization,
    ThresholdSchedule,
)
from himemvln.memory.schema import NavigationSchema, extract_final_target, rule_schema

__all__ = [
    "CANDIDATE_WEIGHTS",
    "LOCATION_WEIGHTS",
    "PAPER_SCHEDULE",
    "RAW_FEATURE_SCHEDULE",
    "CandidateMemory",
    "DeadReckoning",
    "Globaler",
    "GlobalerConfig",
    "GlobalerStats",
    "Localer",
    "LocalerConfig",
    "Localization",
    "MoveRecord",
    "NavigationSchema",
    "OriginEstimate",
    "SchemaCache",
    "SchemaLLM",
    "ThresholdSchedule",
    "ViewWeights",
    "VisualGraphMemory",
    "default_cache_path",
    "extract_final_target",
    "fan_embeddings",
    "location_embedding",
    "parse_schema_answer",
    "rule_schema",
    "schema_messages",
]
