"""Fixtures of the server tests: a real uvicorn server on loopback and test panoramas.

The agent is the real one with the heuristic navigator (no LLM) and the Localer off, so no
image encoder is loaded and a step takes a fraction of a second.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("fastapi", reason="the [serve] extra (fastapi) is not installed")
pytest.importorskip("uvicorn", reason="the [serve] extra (uvicorn) is not installed")
pytest.importorskip("python_multipart", reason="the [serve] extra (python-multipart) is missing")

from himemvln.core import Panorama  # noqa: E402
from himemvln.eval.config import EvalConfig, load_config  # noqa: E402

FAST_AGENT = ["localer.enabled=false"]


@pytest.fixture(scope="session")
def agent_config() -> EvalConfig:
    return load_config(None, FAST_AGENT)


@pytest.fixture(scope="session")
def panorama() -> Panorama:
    from himemvln.perception.synthetic import demo_scene, render_panorama

    return render_panorama(demo_scene(), (0.0, 0.0), 0.0, rgb_size=64, depth_size=64)


@pytest.fixture(scope="session")
def shared_models(agent_config: EvalConfig) -> Any:
    """One set of models for every server of the run (loading MiniLM takes seconds)."""
    from himemvln.serve.agents import SharedModels

    return SharedModels.load(agent_config)


@pytest.fixture
def serve(
    tmp_path: Path, agent_config: EvalConfig, shared_models: Any
) -> Callable[..., contextlib.AbstractContextManager[str]]:
    """``with serve(**settings) as url:`` runs a server (logs under tmp_path/logs)."""
    from himemvln.serve.app import create_app
    from himemvln.serve.settings import ServeSettings
    from himemvln.serve.testing import running_server

    @contextlib.contextmanager
    def run(agents: Any = None, agent_factory: Any = None, **overrides: Any) -> Iterator[str]:
        options: dict[str, Any] = {"log_dir": tmp_path / "logs", "agent": agent_config}
        options.update(overrides)
        if agents is None and agent_factory is None:
            agents = shared_models
        app = create_app(ServeSettings(**options), agents=agents, agent_factory=agent_factory)
        with running_server(app) as url:
            yield url

    return run
