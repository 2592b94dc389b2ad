"""Navigators: choose a candidate waypoint or STOP at each decision step.

``make_navigator("heuristic")`` is the embedded default (no LLM);
``make_navigator("llm", url=..., model=...)`` talks to an OpenAI-compatible server.
Nothing heavy is imported here: ``openai`` is imported when an LLM client is built, MiniLM
weights are read on the first similarity query.
"""

from __future__ import annotations

import importlib
from typing import Any

from himemvln.errors import UnknownNameError
from himemvln.navigator.base import (
    CandidateInfo,
    ChatModel,
    Decision,
    EpisodeContext,
    Navigator,
    Reasoning,
    StepContext,
    StepRecord,
    fallback_choice,
)
from himemvln.navigator.heuristic import HeuristicConfig, HeuristicNavigator
from himemvln.navigator.llm import LLMNavigator, NavigatorStats
from himemvln.navigator.llm_client import LLMClient, LLMConfig

# name -> "module:Class", imported when built (as perception.registry and envs.ENVIRONMENTS);
# the class's ``from_options`` takes its config's fields as flat options.
NAVIGATORS: dict[str, str] = {
    "heuristic": "himemvln.navigator.heuristic:HeuristicNavigator",
    "llm": "himemvln.navigator.llm:LLMNavigator",
}


def available_navigators() -> tuple[str, ...]:
    return tuple(sorted(NAVIGATORS))


def make_navigator(name: str, **options: Any) -> Navigator:
    """Build a registered navigator; unknown options raise ConfigError naming the allowed ones."""
    if name not in NAVIGATORS:
        raise UnknownNameError("navigator", name, available_navigators())
    module_name, _, attr = NAVIGATORS[name].partition(":")
    navigator: Navigator = getattr(importlib.import_module(module_name), attr).from_options(
        **options
    )
    return navigator


__all__ = [
    "NAVIGATORS",
    "CandidateInfo",
    "ChatModel",
    "Decision",
    "EpisodeContext",
    "HeuristicConfig",
    "HeuristicNavigator",
    "LLMClient",
    "LLMConfig",
    "LLMNavigator",
    "Navigator",
    "NavigatorStats",
    "Reasoning",
    "StepContext",
    "StepRecord",
    "available_navigators",
    "fallback_choice",
    "make_navigator",
]
