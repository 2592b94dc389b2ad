"""An OpenAI-compatible chat client: negotiation, failure classes, per-episode counters.

Works against vLLM, LMDeploy, SGLang, Ollama and llama.cpp's servers. The ``openai`` client's
own retries are switched off so that the policy is ours and bounded in total time.

**Negotiation** (:meth:`LLMClient.negotiate`, once per run): ``GET /models`` (the model id the
server reports), then one tiny probe per feature the configuration needs: the OpenAI
``json_schema`` response format first (vLLM, SGLang, LMDeploy, llama-server), else
``{"type": "json_object", "schema": ...}`` (llama-cpp-python's grammar), else plain text; and
an image when ``vision`` is on. A server that cannot take images with vision on is a start-up
error naming ``--vision``.

**Failure classes** of one HTTP attempt:

- a 4xx (or llama-cpp-python's 500) whose message names the response format / schema /
  grammar: that format is dropped for the next one down (counted in ``format_fallbacks``);
- 401/403: :class:`LLMFatalError` -- the key will not get better, the run stops;
- any other 4xx (context length, bad request, unknown model): :class:`LLMError` for this call
  with the server's message, nothing retried and no format changed;
- 429: retried after the server's ``Retry-After`` (at most ``MAX_RETRY_AFTER_S``), else backoff;
- 5xx, connection errors and timeouts: retried with exponential backoff while ``max_retries``
  and ``total_retry_s`` allow; an HTTP 500 answered twice in a row with the same message is a
  deterministic server error and is not retried again (502/503/504 are: a server loading its
  model answers 503 with the same text until it is ready).

**Timeouts**: ``first_call_timeout_s`` bounds each attempt until the client's first answer (a
cold server loads the model and fills its prompt cache: 70 s seen on a CPU llama.cpp server),
``timeout_s`` every attempt after that.

The API key is read from the environment variable the configuration names (one name
everywhere: ``HIMEMVLN_API_KEY``) and only handed to the ``openai`` client, which sends it as
the bearer token. Every error text is passed through :func:`redact` (the key's value and any
``Bearer ...`` token) before it is logged, stored in a record or raised.
"""

from __future__ import annotations

import copy
import dataclasses
import email.utils
import logging
import os
import re
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal
from urllib.parse import urlsplit, urlunsplit

from himemvln.errors import ConfigError, LLMError, LLMFatalError

logger = logging.getLogger(__name__)

NO_KEY_PLACEHOLDER = "sk-no-key-required"  # key-less local servers still need a non-empty key
API_KEY_ENV = "HIMEMVLN_API_KEY"
MAX_BACKOFF_S = 8.0
MAX_RETRY_AFTER_S = 30.0  # a Retry-After beyond this is capped: one call must stay bounded
FormatMode = Literal["json_schema", "json_object", "none"]
FormatSetting = Literal["auto", "json_schema", "json_object", "none"]
FORMAT_LADDER: tuple[FormatMode, ...] = ("json_schema", "json_object", "none")
ERROR_BODY_CHARS = 300

# What a server says when it rejects the requested output format (vLLM, SGLang, llama.cpp,
# LMDeploy, Ollama wordings); any other 4xx is an error of the call, not of the format.
_FORMAT_WORDS = re.compile(
    r"response[_ ]format|json[_ ]schema|json_object|grammar|guided[_ ]?(?:json|decoding)", re.I
)
_BEARER = re.compile(r"(Bearer\s+)(?!\[redacted\])[^\s'\",;}\]]+", re.I)
PROBE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {"ok": {"type": "boolean"}},
    "required": ["ok"],
    "additionalProperties": False,
}
PROBE_MAX_TOKENS = 16


def redact(text: str, secrets: Iterable[str] = ()) -> str:
    """``text`` with every secret value and any ``Bearer <token>`` replaced by ``[redacted]``."""
    for secret in secrets:
        if secret:
            text = text.replace(secret, "[redacted]")
    return _BEARER.sub(r"\1[redacted]", text)


@dataclass(frozen=True)
class LLMConfig:
    """How to reach the model. ``vision`` is chosen here, never guessed from the model name.

    ``url`` is the OpenAI base URL (``http://host:8000/v1``; a URL with no path gets ``/v1``).
    ``timeout_s`` bounds one HTTP attempt once the server has answered; ``first_call_timeout_s``
    bounds the attempts before that (a cold prompt). ``total_retry_s`` bounds the time in which
    retries may start, so one call blocks for at most about ``total_retry_s + timeout_s``.
    ``response_format``: ``auto`` negotiates the best the server takes; a format names where
    negotiation starts (it still steps down when the server names it as unsupported).
    These defaults are the evaluation's defaults too (``eval.config`` reads them from here).
    """

    url: str = "http://127.0.0.1:8000/v1"
    model: str = "Qwen/Qwen2.5-VL-7B-Instruct"  # the README's vLLM example
    api_key_env: str | None = API_KEY_ENV
    vision: bool = False
    image_size: int = 224
    jpeg_quality: int = 85
    temperature: float = 0.0
    max_tokens: int = 512  # the decision JSON with 8 subgoals and a 400-char thought fits
    timeout_s: float = 60.0
    first_call_timeout_s: float = 300.0
    max_retries: int = 4
    total_retry_s: float = 120.0
    backoff_s: float = 0.5
    response_format: FormatSetting = "auto"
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
            "first_call_timeout_s": self.first_call_timeout_s > 0,
            "max_retries": self.max_retries >= 0,
            "total_retry_s": self.total_retry_s >= 0,
            "backoff_s": self.backoff_s >= 0,
            "response_format": self.response_format in ("auto", *FORMAT_LADDER),
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            values = ", ".join(f"{k}={getattr(self, k)!r}" for k in bad)
            raise ConfigError(
                f"LLMConfig: invalid {values} (url must be http(s)://host[:port]/v1; sizes, "
                "tokens and times positive; response_format auto, json_schema, json_object "
                "or none)"
            )

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def base_url(self) -> str:
        parts = urlsplit(self.url)
        path = parts.path.rstrip("/") or "/v1"
        return urlunsplit((parts.scheme, parts.netloc, path, "", ""))


@dataclass(frozen=True)
class Negotiation:
    """What the server takes, found once at the start of a run (``summary.json`` keeps it)."""

    model_id: str | None  # the id the server reports for the configured model
    response_format: FormatMode
    vision: bool
    models: tuple[str, ...] = ()  # every id ``/models`` listed
    probes: int = 0  # HTTP requests the negotiation sent to /chat/completions

    def to_json(self) -> dict[str, Any]:
        return {
            "model_id": self.model_id,
            "response_format": self.response_format,
            "vision": self.vision,
            "models": list(self.models),
            "probes": self.probes,
        }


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
class LLMUsage:
    """The LLM counters of one episode; the agent resets them when an episode starts.

    The client counts every call of every caller (navigator, Globaler, VLM tagger); the
    navigator adds its repairs and fallbacks. ``attempts`` is the number of HTTP requests sent
    to ``/chat/completions``, so it equals what the server saw; ``latency_s`` is the time spent
    in them, failed attempts included (backoff sleeps are not).
    """

    calls: int = 0  # chat calls made, answered or not
    failed_calls: int = 0  # calls that ended in LLMError
    attempts: int = 0
    failed_attempts: int = 0
    repair_attempts: int = 0  # repair calls the navigator made
    repair_successes: int = 0  # decisions that came from a repair call
    fallbacks: int = 0  # decisions taken by the deterministic fallback
    schema_calls: int = 0  # the Globaler's schema calls (part of ``calls``)
    format_fallbacks: int = 0  # response formats dropped because the server rejected them
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0

    def reset(self) -> None:
        for f in dataclasses.fields(self):
            setattr(self, f.name, f.default)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _status(exc: Exception) -> int | None:
    return getattr(exc, "status_code", None)


def _has_images(messages: Sequence[Mapping[str, Any]]) -> bool:
    return any(
        isinstance(m.get("content"), list)
        and any(isinstance(p, Mapping) and p.get("type") == "image_url" for p in m["content"])
        for m in messages
    )


def retry_after_s(exc: Exception, now: Callable[[], float] = time.time) -> float | None:
    """Seconds a 429's ``Retry-After`` header asks for (delta-seconds or an HTTP date)."""
    response = getattr(exc, "response", None)
    value = response.headers.get("retry-after") if response is not None else None
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - now())


class _FormatRejected(Exception):
    """The server named the requested response format as unsupported."""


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
        self.usage = LLMUsage()
        start = "json_schema" if config.response_format == "auto" else config.response_format
        self.format_mode: FormatMode = start
        self.base_url = config.base_url()
        self._warm = False  # True once the server has answered: timeout_s from then on
        self._negotiating = False  # a format stepped down while negotiating is expected
        key = os.environ.get(config.api_key_env, "") if config.api_key_env else ""
        self._secrets = (key,) if key else ()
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

    def fork(self) -> LLMClient:
        """A client for one more concurrent episode (a robot server's session): the same
        connection pool, negotiated format and warm state, counters of its own."""
        other = copy.copy(self)
        other.usage = LLMUsage()
        return other

    def close(self) -> None:
        self._client.close()

    def redact(self, text: str) -> str:
        return redact(text, self._secrets)

    # ------------------------------------------------------------------ start-up

    def check_server(self, timeout_s: float = 5.0) -> list[str]:
        """Fail fast, naming the URL, when the server is not there; returns its model ids.

        A server without ``/models`` (404) passes: some OpenAI-compatible servers lack it.
        """
        oa = self._openai
        client = self._client.with_options(
            timeout=min(timeout_s, self.config.first_call_timeout_s), max_retries=0
        )
        try:
            models = [m.id for m in client.models.list()]
        except oa.APIConnectionError as exc:
            raise LLMError(
                f"LLM server at {self.base_url} is unreachable "
                f"({type(exc).__name__}: {self.redact(str(exc))}). "
                "Start the server, or pass the right --llm-url."
            ) from None
        except oa.APIStatusError as exc:
            if _status(exc) == 404:
                return []
            raise self._status_error(exc) from None
        if models and self.config.model not in models:
            logger.warning(
                "model %r is not among the models %s serves: %s",
                self.config.model,
                self.base_url,
                ", ".join(models),
            )
        return models

    def negotiate(self) -> Negotiation:
        """Find the response format (and check images) with one tiny probe per feature.

        Leaves ``format_mode`` at the negotiated format. Raises LLMError when the server is
        unreachable or failing, LLMFatalError when it refuses the key or, with vision on,
        cannot take images.
        """
        models = tuple(self.check_server())
        if self.config.model in models:
            model_id: str | None = self.config.model
        else:  # llama.cpp serves one model under its file name, whatever the request says
            model_id = models[0] if len(models) == 1 else None
        sent_before = self.usage.attempts
        probe = [{"role": "user", "content": 'Answer with the JSON object {"ok": true}.'}]
        self._negotiating = True
        try:
            if self.format_mode == "none":
                self.chat(probe, max_tokens=PROBE_MAX_TOKENS)
            else:
                self.chat(probe, json_schema=PROBE_SCHEMA, max_tokens=PROBE_MAX_TOKENS)
        finally:
            self._negotiating = False
        if self.config.vision:
            self._probe_images()
        return Negotiation(
            model_id=model_id,
            response_format=self.format_mode,
            vision=self.config.vision,
            models=models,
            probes=self.usage.attempts - sent_before,
        )

    def _probe_images(self) -> None:
        import numpy as np

        from himemvln.navigator.prompting import data_url, encode_jpeg

        grey = np.full((64, 64, 3), 128, np.uint8)
        content = [
            {"type": "text", "text": "What colour is this image? One word."},
            {"type": "image_url", "image_url": {"url": data_url(encode_jpeg(grey, 64, 85))}},
        ]
        try:
            self.chat([{"role": "user", "content": content}], max_tokens=PROBE_MAX_TOKENS)
        except LLMFatalError:
            raise
        except LLMError as exc:
            raise LLMFatalError(
                f"--vision is on, but the model {self.config.model!r} at {self.base_url} "
                f"cannot take images: a one-image probe failed ({exc}). Serve a vision "
                "model, or run without --vision (navigator.vision=false)."
            ) from None

    # ------------------------------------------------------------------ chat

    def complete(self, messages: Sequence[Mapping[str, Any]]) -> str:
        """Plain text completion (no response format): the VLM tagger's call."""
        return self.chat(messages).text

    def complete_schema(
        self, messages: Sequence[Mapping[str, Any]], json_schema: Mapping[str, Any]
    ) -> str:
        """The Globaler's schema call: the negotiated format with the answer's JSON schema."""
        self.usage.schema_calls += 1
        return self.chat(messages, json_schema=json_schema, schema_name="navigation_schema").text

    def chat(
        self,
        messages: Sequence[Mapping[str, Any]],
        *,
        json_schema: Mapping[str, Any] | None = None,
        schema_name: str = "navigation_decision",
        max_tokens: int | None = None,
    ) -> Completion:
        """One completion, retried per the policy; raises LLMError when it cannot get one."""
        self.usage.calls += 1
        try:
            return self._chat(messages, json_schema, schema_name, max_tokens)
        except LLMError:
            self.usage.failed_calls += 1
            raise

    def _chat(
        self,
        messages: Sequence[Mapping[str, Any]],
        json_schema: Mapping[str, Any] | None,
        schema_name: str,
        max_tokens: int | None,
    ) -> Completion:
        cfg = self.config
        start = self._clock()
        deadline = start + cfg.total_retry_s
        attempts = retries = 0
        last_500: str | None = None
        while True:
            mode: FormatMode = self.format_mode if json_schema is not None else "none"
            kwargs = self._request(messages, json_schema, schema_name, mode, max_tokens)
            attempts += 1
            self.usage.attempts += 1
            t0 = self._clock()
            try:
                response = self._client.chat.completions.create(**kwargs)
            except Exception as exc:  # classified below; unknown errors re-raise
                self.usage.failed_attempts += 1
                self.usage.latency_s += self._clock() - t0
                if not isinstance(exc, self._openai.APIError):
                    raise
                try:
                    delay, asked = self._classify(exc, mode, messages, last_500, retries)
                except _FormatRejected:
                    self._drop_format(mode, exc)
                    continue
                if _status(exc) == 500:
                    last_500 = self._server_message(exc)
                now = self._clock()
                remaining = deadline - now
                if retries >= cfg.max_retries or remaining <= 0 or (asked and delay > remaining):
                    why = f" (the server asked to retry after {delay:.0f} s)" if asked else ""
                    raise LLMError(
                        f"{self._describe(exc)} (gave up after {attempts} attempts in "
                        f"{now - start:.1f} s{why})"
                    ) from None
                delay = min(delay, remaining)
                retries += 1
                logger.warning(
                    "LLM %s: %s; retry %d/%d in %.1f s",
                    self.base_url,
                    self._describe(exc),
                    retries,
                    cfg.max_retries,
                    delay,
                )
                self._sleep(delay)
                continue
            self._warm = True
            return self._completion(response, t0, start, attempts, mode)

    def _classify(
        self,
        exc: Exception,
        mode: FormatMode,
        messages: Sequence[Mapping[str, Any]],
        last_500: str | None,
        retries: int,
    ) -> tuple[float, bool]:
        """(delay before retrying ``exc``, whether the server asked for it); raises when
        ``exc`` must not be retried."""
        backoff = float(min(self.config.backoff_s * 2**retries, MAX_BACKOFF_S))
        status = _status(exc)
        if isinstance(exc, self._openai.APIConnectionError) or status is None:
            return backoff, False
        if status in (401, 403):  # whatever the body says: the key, not the format
            raise LLMFatalError(self._status_message(exc)) from None
        message = self._server_message(exc)
        # llama-cpp-python answers a response_format it cannot compile with a 500 naming it.
        if mode != "none" and (400 <= status < 500 or status == 500) and status != 429:
            if _FORMAT_WORDS.search(message):
                raise _FormatRejected
        if 400 <= status < 500 and status != 429:
            raise LLMError(self._status_message(exc)) from None
        if status == 429:
            asked = retry_after_s(exc)
            return (backoff, False) if asked is None else (min(asked, MAX_RETRY_AFTER_S), True)
        if status == 500 and last_500 is not None and message == last_500:
            hint = (
                " The request carried images: if the model cannot take them, drop --vision."
                if _has_images(messages)
                else ""
            )
            raise LLMError(
                f"{self._status_message(exc)} -- the same HTTP 500 twice in a row: a "
                f"deterministic server error, not retried.{hint}"
            ) from None
        return backoff, False

    def _drop_format(self, mode: FormatMode, exc: Exception) -> None:
        nxt = FORMAT_LADDER[FORMAT_LADDER.index(mode) + 1]
        self.format_mode = nxt
        self.usage.format_fallbacks += 1
        logger.log(
            logging.INFO if self._negotiating else logging.WARNING,
            "LLM %s rejected response_format %s (HTTP %s: %s); using %s from now on",
            self.base_url,
            mode,
            _status(exc),
            self._server_message(exc)[:ERROR_BODY_CHARS],
            nxt,
        )

    def _request(
        self,
        messages: Sequence[Mapping[str, Any]],
        json_schema: Mapping[str, Any] | None,
        schema_name: str,
        mode: FormatMode,
        max_tokens: int | None,
    ) -> dict[str, Any]:
        cfg = self.config
        kwargs: dict[str, Any] = {
            "model": cfg.model,
            "messages": list(messages),
            "temperature": cfg.temperature,
            "max_tokens": max_tokens or cfg.max_tokens,
            "timeout": cfg.timeout_s if self._warm else cfg.first_call_timeout_s,
        }
        if cfg.seed is not None:
            kwargs["seed"] = cfg.seed
        if json_schema is not None and mode == "json_schema":
            kwargs["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": schema_name, "schema": dict(json_schema), "strict": True},
            }
        elif json_schema is not None and mode == "json_object":
            kwargs["response_format"] = {"type": "json_object", "schema": dict(json_schema)}
        return kwargs

    # ------------------------------------------------------------------ error texts

    def _server_message(self, exc: Exception) -> str:
        """The server's own error text, redacted (an echoed Authorization header included)."""
        body = getattr(exc, "body", None)
        if isinstance(body, Mapping) and isinstance(body.get("message"), str):
            text = body["message"]
        else:
            text = str(getattr(exc, "message", exc))
        return self.redact(text)

    def _describe(self, exc: Exception) -> str:
        if isinstance(exc, self._openai.APIStatusError):
            return self._status_message(exc)
        return f"LLM server at {self.base_url}: {type(exc).__name__}: {self.redact(str(exc))}"

    def _status_message(self, exc: Exception) -> str:
        status = _status(exc)
        hint = {
            401: f"the server rejected the API key (read from ${self.config.api_key_env})",
            403: f"the server refused access (API key from ${self.config.api_key_env})",
            404: f"no such endpoint or model {self.config.model!r}",
        }.get(status or 0, "")
        body = self._server_message(exc)[:ERROR_BODY_CHARS]
        return self.redact(
            f"LLM server at {self.base_url}: HTTP {status}"
            + (f": {hint}" if hint else "")
            + (f" ({body})" if body else "")
        )

    def _status_error(self, exc: Exception) -> LLMError:
        status = _status(exc)
        cls = LLMFatalError if status in (401, 403) else LLMError
        return cls(self._status_message(exc))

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


def negotiate(config: LLMConfig) -> Negotiation:
    """Negotiate with the server ``config`` names, on a client of its own (closed after)."""
    client = LLMClient(config)
    try:
        return client.negotiate()
    finally:
        client.close()
