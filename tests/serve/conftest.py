"""Fixtures of the server tests: a real uvicorn server on loopback and test panoramas.

The agent is the real one with the heuristic navigator (no LLM) and the Localer off, so no
image encoder is loaded and a step takes a fraction of a second.
"""

from __future__ import annotations

import contextlib
import threading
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
def shared_agents(agent_config: EvalConfig) -> Callable[[], Any]:
    """An agent factory that reuses built agents across servers (building one takes seconds)."""
    from himemvln.serve.agents import build_served_agent

    built: list[Any] = []
    lock = threading.Lock()
    handed = [0]

    def factory() -> Any:
        with lock:
            i = handed[0]
            handed[0] += 1
            if i < len(built):
                return built[i]
        agent = build_served_agent(agent_config)
        with lock:
            built.append(agent)
        return agent

    def reset() -> None:
        handed[0] = 0

    factory.reset = reset  # type: ignore[attr-defined]
    return factory


@pytest.fixture
def serve(
    tmp_path: Path, agent_config: EvalConfig, shared_agents: Any
) -> Callable[..., contextlib.AbstractContextManager[str]]:
    """``with serve(**settings) as url:`` runs a server (logs under tmp_path/logs)."""
    from himemvln.serve.app import create_app
    from himemvln.serve.settings import ServeSettings
    from himemvln.serve.testing import running_server

    @contextlib.contextmanager
    def run(agent_factory: Any = None, **overrides: Any) -> Iterator[str]:
        shared_agents.reset()
        options: dict[str, Any] = {"log_dir": tmp_path / "logs", "agent": agent_config}
        options.update(overrides)
        app = create_app(ServeSettings(**options), agent_factory=agent_factory or shared_agents)
        with running_server(app) as url:
            yield url

    return run
