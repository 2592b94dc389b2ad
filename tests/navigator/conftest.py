"""Fixtures for the navigator tests: scripted servers, contexts, the shared MiniLM."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from navtest_helpers import API_KEY, API_KEY_ENV

from himemvln.navigator.text_similarity import MiniLMSimilarity
from scripted_server import Reply, ScriptedServer


@pytest.fixture(scope="session")
def minilm() -> MiniLMSimilarity:
    """One MiniLM for the session (loading is ~1 s; the embedding cache is shared)."""
    return MiniLMSimilarity()


@pytest.fixture
def server_factory() -> Iterator[Callable[..., ScriptedServer]]:
    started: list[ScriptedServer] = []

    def make(*replies: Reply, **kwargs: object) -> ScriptedServer:
        srv = ScriptedServer(list(replies), **kwargs).start()  # type: ignore[arg-type]
        started.append(srv)
        return srv

    yield make
    for srv in started:
        srv.stop()


@pytest.fixture
def api_key(monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv(API_KEY_ENV, API_KEY)
    return API_KEY
