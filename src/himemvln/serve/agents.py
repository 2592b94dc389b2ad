"""The agents a server serves: one set of models per server, one light agent per episode.

**Shared models.** :class:`SharedModels` builds the evaluation's agent once (``build_agent``)
as a template that never acts, and keeps its heavy, stateless parts: the waypoint predictor,
the image encoder, MiniLM's weights (the heuristic navigator's text similarity) and the
tagger's configuration. Every episode gets its own :class:`HiMemVLNAgent` around those parts
with its own Localer graph, Globaler, navigator state, similarity cache and tagger cache, so
16 live episodes cost one encoder and one MiniLM, not 16. Each shared model runs one call at
a time (a lock per model): inference is then thread-safe and an episode's numbers are the ones
it gets when served alone (concurrent calls would also change BLAS/torch thread splits).

**Checkpoints.** :meth:`SharedModels.checkpoint` copies an agent's episode state (the shared
models and pure caches are shared, not copied): the session manager takes one before a step
and puts it back when the step fails, so a retried step is decided on the unchanged memory.

**Frames without labels.** The default describer tags objects from the simulator's semantic
ids (``describer.tagger: sim``). A robot's frames carry none, so the served agent wraps that
tagger in :class:`SemanticsOptionalTagger`: a panorama with semantic ids is tagged exactly as
in simulation (``himemvln drive`` relies on it to match the in-process run), one without gets
geometry-only candidate descriptions (direction and distance, no objects or room) instead of
an error. For object names on a robot, configure ``describer.tagger: vlm`` with an LLM
navigator serving a vision model.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import threading
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from himemvln.agent import HiMemVLNAgent
from himemvln.core import Panorama, Waypoint
from himemvln.eval.config import EvalConfig
from himemvln.memory import Globaler, Localer
from himemvln.navigator import HeuristicNavigator, LLMNavigator
from himemvln.navigator.text_similarity import MiniLMSimilarity
from himemvln.perception import SimSemanticsTagger, ViewTags, VisibleObject, VLMTagger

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


# -- one call at a time per shared model ------------------------------------------------------
class _Serialized:
    """Attribute access passes through; the wrapped model's calls take its lock."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.lock = threading.Lock()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


class SerializedEncoder(_Serialized):
    """An ``ImageEncoder`` (torch) shared by all sessions."""

    def encode(self, images: np.ndarray) -> np.ndarray:
        with self.lock:
            return self.inner.encode(images)


class SerializedTextEncoder(_Serialized):
    """MiniLM's encoder shared by all sessions (each keeps its own similarity cache)."""

    def encode(self, texts: Any, batch_size: int = 64) -> np.ndarray:
        with self.lock:
            return self.inner.encode(texts, batch_size)


class SerializedPredictor(_Serialized):
    """A ``WaypointPredictor`` shared by all sessions."""

    def predict(self, panorama: Panorama, came_from: float | None = None) -> list[Waypoint]:
        with self.lock:
            return self.inner.predict(panorama, came_from=came_from)


# -- the models of one server -----------------------------------------------------------------
class SharedModels:
    """The heavy parts, loaded once; :meth:`new_agent` wraps them for one episode."""

    def __init__(self, template: HiMemVLNAgent) -> None:
        self.template = template
        self.waypoints = SerializedPredictor(template.waypoints)
        self.encoder = SerializedEncoder(template.encoder) if template.encoder else None
        self.text_encoder: SerializedTextEncoder | None = None
        nav = template.navigator
        if isinstance(nav, HeuristicNavigator) and isinstance(nav.similarity, MiniLMSimilarity):
            self.text_encoder = SerializedTextEncoder(nav.similarity.encoder)  # loads it now
        tagger = template.tagger
        if isinstance(tagger, SimSemanticsTagger):
            tagger = SemanticsOptionalTagger(tagger)
        self.tagger = tagger

    @classmethod
    def load(cls, config: EvalConfig) -> SharedModels:
        """Build the configured agent's models (a bad configuration fails here)."""
        from himemvln.eval.factory import build_agent

        return cls(build_agent(config))

    def new_agent(self) -> HiMemVLNAgent:
        """An agent for one episode: the shared models, its own memory and navigator."""
        t = self.template
        localer = Localer(t.localer.config) if t.localer is not None else None
        navigator = self._session_navigator()
        tagger = self._session_tagger(navigator)
        globaler = None
        if t.globaler is not None:  # the schema call counts in this session's LLM counters
            extractor = navigator.llm if t.globaler.extractor is not None else None
            globaler = Globaler(t.globaler.config, extractor=extractor)
        return HiMemVLNAgent(
            self.waypoints, self.encoder, tagger, localer, globaler, navigator, t.config
        )

    def _session_tagger(self, navigator: Any) -> Any:
        """The session's tagger: its own per-panorama cache around the shared parts."""
        tagger = self.tagger
        if isinstance(tagger, SemanticsOptionalTagger):
            return SemanticsOptionalTagger(copy.copy(tagger.inner))
        if isinstance(tagger, VLMTagger):
            # Its calls go through the session's client, so they count in this episode's LLM
            # use (as in an evaluation, where the tagger shares the navigator's client).
            return VLMTagger(
                navigator.llm.complete, max_objects=tagger.max_objects, describer=tagger.describer
            )
        # RAMTagger: the copy shares the model and the lock that runs it one call at a time.
        return copy.copy(tagger) if tagger is not None else None

    def _session_navigator(self) -> Any:
        nav = self.template.navigator
        if isinstance(nav, HeuristicNavigator):
            similarity = nav.similarity
            if self.text_encoder is not None:
                similarity = MiniLMSimilarity(self.text_encoder)  # type: ignore[arg-type]
            return HeuristicNavigator(similarity, nav.config)
        if isinstance(nav, LLMNavigator):
            # One connection pool for all sessions, per-session counters; no server check each
            # time (the template negotiated when the server started).
            config = dataclasses.replace(nav.config, check_on_start=False)
            return LLMNavigator(
                config,
                client=nav.client.fork(),
                repair=nav.repair,
                max_consecutive_failures=nav.max_consecutive_failures,
            )
        return copy.deepcopy(nav)

    def checkpoint(self, agent: Any) -> Any:
        """A copy of ``agent``'s episode state that shares its models and caches."""
        return copy.deepcopy(agent, memo=_shared_memo(self._shared_parts(agent)))

    def _shared_parts(self, agent: Any) -> Iterable[Any]:
        yield from (self.waypoints, self.encoder, self.text_encoder, agent.tagger)
        nav = agent.navigator
        for name in ("similarity", "client", "prompts", "config"):
            yield getattr(nav, name, None)
        if agent.localer is not None:
            yield agent.localer.config  # frozen; holds the feature space
        if agent.globaler is not None:
            yield from (agent.globaler.config, agent.globaler.extractor, agent.globaler.cache)


def _shared_memo(parts: Iterable[Any]) -> dict[int, Any]:
    return {id(p): p for p in parts if p is not None}


def copy_checkpoint(agent: Any) -> Any:
    """The checkpoint of an agent that is not built from :class:`SharedModels` (tests)."""
    return copy.deepcopy(agent)


def build_served_agent(config: EvalConfig) -> HiMemVLNAgent:
    """One agent with its own models (the template of :class:`SharedModels`, made servable)."""
    return SharedModels.load(config).new_agent()


def agent_factory(config: EvalConfig) -> Callable[[], HiMemVLNAgent]:
    return SharedModels.load(config).new_agent
