"""An OpenAI-compatible chat client with bounded retries and token accounting.

Works against vLLM, LMDeploy, SGLang, Ollama and llama.cpp's servers. The ``openai`` client's
own retries are switched off so that the policy is ours and bounded in total time:
connection errors, timeouts, 429 and 5xx are retried with exponential backoff, and no new
attempt starts once ``total_retry_s`` has passed. ``response_format`` is negotiated: the
OpenAI ``json_schema`` form first (vLLM, SGLang, LMDeploy, llama-server), then
``{"type": "json_object", "schema": ...}`` (llama-cpp-python's server), then none; a server
that rejects a form with 400/422 is not asked with it again.

The API key is read from the environment variable the configuration names and is only ever
handed to the ``openai`` client (which sends it as the bearer token); it is never logged,
stored in a record or put in an error message.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal
from urllib.parse import urlsplit, urlunsplit

from himemvln.errors import ConfigError, LLMError

logger = logging.getLogger(__name__)

NO_KEY_PLACEHOLDER = "sk-no-key-required"  # key-less local servers still need a non-empty key
DEFAULT_API_KEY_ENV = "HIMEMVLN_LLM_API_KEY"
MAX_BACKOFF_S = 8.0
FormatMode = Literal["json_schema", "json_object", "none"]


@dataclass(frozen=True)
class LLMConfig:
    """How to reach the model. ``vision`` is chosen here, never guessed from the model name.

    ``url`` is the OpenAI base URL (``http://host:8000/v1``; a URL with no path gets ``/v1``).
    ``timeout_s`` bounds one HTTP attempt; ``total_retry_s`` bounds the time in which retries
    may start, so one call blocks for at most about ``total_retry_s + timeout_s``.
    """

    url: str = "http://127.0.0.1:8000/v1"
    model: str = "default"
    api_key_env: str | None = DEFAULT_API_KEY_ENV
    vision: bool = False
    image_size: int = 224
    jpeg_quality: int = 85
    temperature: float = 0.0
    max_tokens: int = 384
    timeout_s: float = 60.0
    max_retries: int = 4
    total_retry_s: float = 120.0
    backoff_s: float = 0.5
    use_json_schema: bool = True
    seed: int | None = 0
    check_on_start: bool = True

    def __post_init__(self) -> None:
        checks = {
            "url": urlsplit(self.url).scheme in ("http", "https")
            and bool(urlsplit(self.url).netloc),
            "model": bool(self.model),
            "image_size": 16 <= self.image_size <= 4096,
            "jpeg_quality": 1 <= self.jpeg_quality <= 100,
            "temperature": 0.0 <= self.temperature <= 2.0,
            "max_tokens": self.max_tokens > 0,
            "timeout_s": self.timeout_s > 0,
            "max_retries": self.max_retries >= 0,
            "total_retry_s": self.total_retry_s >= 0,
            "backoff_s": self.backoff_s >= 0,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            values = ", ".join(f"{k}={getattr(self, k)!r}" for k in bad)
            raise ConfigError(
                f"LLMConfig: invalid {values} (url must be http(s)://host[:port]"
                "/v1; sizes, tokens and times positive)"
            )

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def base_url(self) -> str:
        parts = urlsplit(self.url)
        path = parts.path.rstrip("/") or "/v1"
        return urlunsplit((parts.scheme, parts.netloc, path, "", ""))


@dataclass(frozen=True)
class Completion:
    """One chat completion that came back."""

    text: str
    prompt_tokens: int
    completion_tokens: int
    latency_s: float  # of the attempt that succeeded
    elapsed_s: float  # including failed attempts and backoff
    attempts: int
    finish_reason: str | None
    format_mode: FormatMode


@dataclass
class TokenUsage:
    """Running totals over the client's life (all callers: navigator and Globaler)."""

    calls: int = 0
    attempts: int = 0
    failures: int = 0  # calls that ended in LLMError
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _status(exc: Exception) -> int | None:
    return getattr(exc, "status_code", None)


class LLMClient:
    """Chat completions with our retry policy; also the ``ChatModel`` the Globaler uses."""

    def __init__(
        self,
        config: LLMConfig,
        *,
        sleep: Callable[[float], None] = time.sleep,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        import openai

        self.config = config
        self._openai = openai
        self._sleep, self._clock = sleep, clock
        self.usage = TokenUsage()
        self.format_mode: FormatMode = "json_schema" if config.use_json_schema else "none"
        self.base_url = config.base_url()
        key = os.environ.get(config.api_key_env, "") if config.api_key_env else ""
        self._client = openai.OpenAI(
            base_url=self.base_url,
            api_key=key or NO_KEY_PLACEHOLDER,
            timeout=config.timeout_s,
            max_retries=0,
        )
        logger.info(
            "LLM client for %s model %s (API key %s)",
            self.base_url,
            config.model,
            f"from ${config.api_key_env}" if key else "not set",
        )

    @property
    def model_name(self) -> str:
        return self.config.model

    def close(self) -> None:
        self._client.close()

    # ------------------------------------------------------------------ server check

    def check_server(self, timeout_s: float = 5.0) -> list[str]:
        """Fail fast, naming the URL, when the server is not there; returns its model ids.

        A server without ``/models`` (404) passes: some OpenAI-compatible servers lack it.
        """
        oa = self._openai
        client = self._client.with_options(
            timeout=min(timeout_s, self.config.timeout_s), max_retries=0
        )
        try:
            models = [m.id for m in client.models.list()]
        except oa.APIConnectionError as exc:
            raise LLMError(
                f"LLM server at {self.base_url} is unreachable ({type(exc).__name__}: {exc}). "
                "Start the server, or pass the right --llm-url."
            ) from None
        except oa.APIStatusError as exc:
            if _status(exc) == 404:
                return []
            raise LLMError(self._status_message(exc)) from None
        if models and self.config.model not in models:
            logger.warning(
                "model %r is not among the models %s serves: %s",
                self.config.model,
                self.base_url,
                ", ".join(models),
            )
        return models

    # ------------------------------------------------------------------ chat

    def complete(self, messages: Sequence[Mapping[str, Any]]) -> str:
        """Plain text completion (no response format): the Globaler's schema call."""
        return self.chat(messages, json_schema=None).text

    def chat(
        self,
        messages: Sequence[Mapping[str, Any]],
        *,
        json_schema: Mapping[str, Any] | None = None,
        max_tokens: int | None = None,
    ) -> Completion:
        """One completion, retried per the policy; raises LLMError when it cannot get one."""
        cfg = self.config
        start = self._clock()
        deadline = start + cfg.total_retry_s
        attempts = 0
        retries = 0
        while True:
            mode: FormatMode = self.format_mode if json_schema is not None else "none"
            kwargs = self._request(messages, json_schema, mode, max_tokens)
            attempts += 1
            t0 = self._clock()
            try:
                response = self._client.chat.completions.create(**kwargs)
            except Exception as exc:  # classified below; unknown errors re-raise
                retry = self._on_error(exc, mode, retries, deadline, attempts, start)
                if retry == "format":
                    continue
                retries += 1
                delay = min(cfg.backoff_s * 2 ** (retries - 1), MAX_BACKOFF_S)
                delay = max(0.0, min(delay, deadline - self._clock()))
                logger.warning(
                    "LLM %s: %s; retry %d/%d in %.1f s",
                    self.base_url,
                    type(exc).__name__,
                    retries,
                    cfg.max_retries,
                    delay,
                )
                self._sleep(delay)
                continue
            return self._completion(response, t0, start, attempts, mode)

    def _request(
        self,
        messages: Sequence[Mapping[str, Any]],
        json_schema: Mapping[str, Any] | None,
        mode: FormatMode,
        max_tokens: int | None,
    ) -> dict[str, Any]:
        cfg = self.config
        kwargs: dict[str, Any] = {
            "model": cfg.model,
            "messages": list(messages),
            "temperature": cfg.temperature,
            "max_tokens": max_tokens or cfg.max_tokens,
        }
        if cfg.seed is not None:
            kwargs["seed"] = cfg.seed
        if json_schema is not None and mode == "json_schema":
            kwargs["response_format"] = {
                "type": "json_schema",
                "json_schema": {
                    "name": "navigation_decision",
                    "schema": dict(json_schema),
                    "strict": True,
                },
            }
        elif json_schema is not None and mode == "json_object":
            kwargs["response_format"] = {"type": "json_object", "schema": dict(json_schema)}
        return kwargs

    def _on_error(
        self,
        exc: Exception,
        mode: FormatMode,
        retries: int,
        deadline: float,
        attempts: int,
        start: float,
    ) -> Literal["format", "retry"]:
        """Decide what an exception means: downgrade the format, retry, or give up."""
        oa = self._openai
        status = _status(exc)
        # 400/422 is how servers reject a response_format they lack; llama-cpp-python's
        # validation answers 500 naming the field, which retrying would never fix.
        rejected = status in (400, 422) or "response_format" in str(exc)
        if isinstance(exc, oa.APIStatusError) and rejected and mode != "none":
            self.format_mode = "json_object" if mode == "json_schema" else "none"
            logger.warning(
                "LLM %s rejected response_format %s (HTTP %s); using %s from now on",
                self.base_url,
                mode,
                status,
                self.format_mode,
            )
            return "format"
        retryable = isinstance(exc, oa.APIConnectionError) or (
            isinstance(exc, oa.APIStatusError)
            and status is not None
            and (status == 429 or status >= 500)
        )
        if not isinstance(exc, oa.APIError):
            raise exc
        elapsed = self._clock() - start
        if not retryable or retries >= self.config.max_retries or self._clock() >= deadline:
            self.usage.failures += 1
            self.usage.attempts += attempts
            why = (
                self._status_message(exc)
                if isinstance(exc, oa.APIStatusError)
                else (f"LLM server at {self.base_url}: {type(exc).__name__}: {exc}")
            )
            if retryable:
                why += f" (gave up after {attempts} attempts in {elapsed:.1f} s)"
            raise LLMError(why) from None
        return "retry"

    def _status_message(self, exc: Exception) -> str:
        status = _status(exc)
        hint = {
            401: f"the server rejected the API key (read from ${self.config.api_key_env})",
            403: f"the server refused access (API key from ${self.config.api_key_env})",
            404: f"no such endpoint or model {self.config.model!r}",
        }.get(status or 0, "")
        body = str(getattr(exc, "message", exc))[:300]
        return (
            f"LLM server at {self.base_url}: HTTP {status}"
            + (f": {hint}" if hint else "")
            + (f" ({body})" if body else "")
        )

    def _completion(
        self, response: Any, t0: float, start: float, attempts: int, mode: FormatMode
    ) -> Completion:
        now = self._clock()
        choice = response.choices[0] if getattr(response, "choices", None) else None
        text = (choice.message.content or "") if choice is not None else ""
        usage = getattr(response, "usage", None)
        prompt_tokens = int(getattr(usage, "prompt_tokens", 0) or 0)
        completion_tokens = int(getattr(usage, "completion_tokens", 0) or 0)
        u = self.usage
        u.calls += 1
        u.attempts += attempts
        u.prompt_tokens += prompt_tokens
        u.completion_tokens += completion_tokens
        u.latency_s += now - t0
        return Completion(
            text=text,
            prompt_tokens=prompt_tokens,
            completion_tokens=completion_tokens,
            latency_s=now - t0,
            elapsed_s=now - start,
            attempts=attempts,
            finish_reason=getattr(choice, "finish_reason", None),
            format_mode=mode,
        )
