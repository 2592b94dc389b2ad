"""The LLM part of a run's start: negotiate with the server once, pin the result for workers.

The driver calls :func:`negotiate_run` before any worker starts and hands the workers
``with_negotiation(config, negotiation)``: their navigators then use the negotiated response
format from their first call instead of each probing the server (W workers, one probe set).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable

from himemvln.eval.config import EvalConfig, NavigatorSettings
from himemvln.navigator.llm_client import LLMConfig, Negotiation, negotiate

log = logging.getLogger(__name__)


def llm_config(nav: NavigatorSettings) -> LLMConfig:
    """The client configuration of the evaluation's navigator settings (one mapping)."""
    return LLMConfig(
        url=nav.llm_url,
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
    cfg = llm_config(config.navigator)
    negotiation = negotiate(cfg)
    line = describe(negotiation, cfg.base_url())
    log.info("%s", line)
    if echo is None:
        from rich.console import Console

        Console(stderr=True, highlight=False).print(line)
    else:
        echo(line)
    return negotiation


def with_negotiation(config: EvalConfig, negotiation: Negotiation | None) -> EvalConfig:
    """``config`` with the negotiated response format pinned, so workers do not probe again."""
    if negotiation is None:
        return config
    nav = config.navigator.model_copy(update={"response_format": negotiation.response_format})
    return config.model_copy(update={"navigator": nav})
