"""The agent a server serves: the evaluation's agent, made safe for frames without labels.

The default describer tags objects from the simulator's semantic ids (``describer.tagger:
sim``). A robot's frames carry none, so the served agent wraps that tagger in
:class:`SemanticsOptionalTagger`: a panorama with semantic ids is tagged exactly as in
simulation (``himemvln drive`` relies on it to match the in-process run), one without gets
geometry-only candidate descriptions (direction and distance, no objects or room) instead of
an error. For object names on a robot, configure ``describer.tagger: vlm`` with an LLM
navigator serving a vision model.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from himemvln.agent import HiMemVLNAgent
from himemvln.core import Panorama, Waypoint
from himemvln.eval.config import EvalConfig
from himemvln.perception import SimSemanticsTagger, ViewTags, VisibleObject

log = logging.getLogger(__name__)


class SemanticsOptionalTagger:
    """The simulator's tagger where a panorama has semantic ids; nothing where it has none
    (the same descriptions as no tagger at all: geometry only)."""

    def __init__(self, inner: SimSemanticsTagger) -> None:
        self.inner = inner
        self.name = getattr(inner, "name", "sim")
        self._warned = False

    def tag(self, panorama: Panorama, view: int, target: Waypoint | None = None) -> ViewTags:
        if panorama.semantic is None:
            if not self._warned:
                log.info("panorama without semantic ids: geometry-only candidate descriptions")
                self._warned = True
            return ViewTags()
        return self.inner.tag(panorama, view, target)

    def view_objects(self, panorama: Panorama, view: int) -> tuple[VisibleObject, ...]:
        """The inner tagger's per-panorama object lists (the agent's fast surroundings path)."""
        if panorama.semantic is None:
            return ()
        return self.inner.view_objects(panorama, view)


def build_served_agent(config: EvalConfig) -> HiMemVLNAgent:
    """``build_agent(config)`` with the sim tagger made optional (see the module doc)."""
    from himemvln.eval.factory import build_agent

    agent = build_agent(config)
    if isinstance(agent.tagger, SimSemanticsTagger):
        agent.tagger = SemanticsOptionalTagger(agent.tagger)
    return agent


def agent_factory(config: EvalConfig) -> Callable[[], HiMemVLNAgent]:
    return lambda: build_served_agent(config)
