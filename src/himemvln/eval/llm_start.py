"""The LLM part of a run's start: negotiate with the server once, pin the result for workers.

The driver calls :func:`negotiate_run` before any worker starts and hands the workers
``with_negotiation(config, negotiation)``: their navigators then use the negotiated response
format from their first call instead of each probing the server (W workers, one probe set).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from himemvln.errors import ConfigError
from himemvln.eval.config import EvalConfig, NavigatorSettings
from himemvln.navigator.llm_client import Negotiation, negotiate

log = logging.getLogger(__name__)


def endpoints(nav: NavigatorSettings) -> list[str]:
    """The run's LLM endpoints (``navigator.url``: one URL or a list); none without an LLM."""
    return nav.endpoints() if nav.kind == "llm" else []


def describe(negotiation: Negotiation, url: str) -> str:
    """One line for the terminal: what the server takes."""
    model = negotiation.model_id or "(not listed by /models)"
    fmt = {
        "json_schema": "json_schema (guided decoding)",
        "json_object": "json_object + schema (grammar)",
        "none": "none: answers are parsed from free text",
    }[negotiation.response_format]
    images = "images on" if negotiation.vision else "text only"
    return f"LLM {url}: model {model}, response format {fmt}, {images}"


def negotiate_run(
    config: EvalConfig, *, echo: Callable[[str], None] | None = None
) -> Negotiation | None:
    """Negotiate with the run's LLM server (None for a navigator without one) and say so once.

    Raises LLMError (unreachable, failing) or LLMFatalError (key refused; ``--vision`` with a
    model that cannot take images) -- start-up errors, before any episode runs.
    """
    if config.navigator.kind != "llm":
        return None
    if echo is None:
        from rich.console import Console

        echo = Console(stderr=True, highlight=False).print
    found: list[tuple[str, Negotiation]] = []
    nav = config.navigator
    for url in nav.endpoints():
        cfg = nav.llm_config(url)
        negotiation = negotiate(cfg)
        line = describe(negotiation, cfg.base_url())
        log.info("%s", line)
        echo(line)
        found.append((url, negotiation))
    _check_same_server(found)
    return found[0][1]


def _check_same_server(found: list[tuple[str, Negotiation]]) -> None:
    """Several endpoints must serve one model the same way, or a result would depend on
    which worker ran the episode."""
    first_url, first = found[0]
    for url, other in found[1:]:
        if (other.model_id, other.response_format) != (first.model_id, first.response_format):
            raise ConfigError(
                f"navigator.url: {url} serves model {other.model_id!r} with response "
                f"format {other.response_format}, {first_url} {first.model_id!r} with "
                f"{first.response_format}; every endpoint must serve the same model the same "
                "way (drop one --llm-url, or start them alike)"
            )


def with_negotiation(config: EvalConfig, negotiation: Negotiation | None) -> EvalConfig:
    """``config`` with the negotiated response format pinned, so workers do not probe again."""
    if negotiation is None:
        return config
    nav = config.navigator.model_copy(update={"response_format": negotiation.response_format})
    return config.model_copy(update={"navigator": nav})
