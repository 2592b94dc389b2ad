"""The LLM part of a run's start: negotiate with the server once, pin the result for workers.

The driver calls :func:`negotiate_run` before any worker starts and hands the workers
``with_negotiation(config, negotiation)``: their navigators then use the negotiated response
format from their first call instead of each probing the server (W workers, one probe set).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable

from himemvln.errors import ConfigError
from himemvln.eval.config import EvalConfig, NavigatorSettings
from himemvln.navigator.llm_client import LLMConfig, Negotiation, negotiate

log = logging.getLogger(__name__)


def endpoints(nav: NavigatorSettings) -> list[str]:
    """The run's LLM endpoints (``navigator.llm_url``: one URL or a list)."""
    urls = [nav.llm_url] if isinstance(nav.llm_url, str) else list(dict.fromkeys(nav.llm_url))
    if not urls:
        raise ConfigError("navigator.llm_url: an empty list; give at least one endpoint URL")
    return urls


def llm_config(nav: NavigatorSettings, url: str | None = None) -> LLMConfig:
    """The client configuration of the evaluation's navigator settings (one mapping), for
    ``url`` or the first endpoint."""
    return LLMConfig(
        url=url or endpoints(nav)[0],
        model=nav.model,
        api_key_env=nav.api_key_env,
        vision=nav.vision,
        timeout_s=nav.timeout_s,
        first_call_timeout_s=nav.first_call_timeout_s,
        max_tokens=nav.max_tokens,
        temperature=nav.temperature,
        response_format=nav.response_format,
    )


def llm_options(nav: NavigatorSettings) -> dict[str, object]:
    """The same, as the flat options ``make_navigator("llm", ...)`` takes."""
    return dataclasses.asdict(llm_config(nav))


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
    for url in endpoints(config.navigator):
        cfg = llm_config(config.navigator, url)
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
                f"navigator.llm_url: {url} serves model {other.model_id!r} with response "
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
