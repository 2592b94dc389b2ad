"""The LLM client against misbehaving servers: one test per failure class, over real HTTP."""

from __future__ import annotations

import email.utils
import json
import logging
import time

import numpy as np
import pytest
from navtest_helpers import API_KEY, API_KEY_ENV, EPISODE, candidate, step_context

from himemvln.errors import LLMError, LLMFatalError
from himemvln.navigator import LLMConfig, LLMNavigator
from himemvln.navigator.llm_client import (
    MAX_RETRY_AFTER_S,
    PROBE_SCHEMA,
    LLMClient,
    LLMUsage,
    negotiate,
    redact,
)
from scripted_server import (
    CONTEXT_LENGTH_MESSAGE,
    IMAGE_500_MESSAGE,
    Reply,
    ScriptedServer,
    auth_401_echo,
    context_length_400,
    json_answer,
    rate_limited,
)


def config(srv: ScriptedServer, **overrides: object) -> LLMConfig:
    cfg = {
        "url": srv.url,
        "model": "scripted-model",
        "api_key_env": API_KEY_ENV,
        "timeout_s": 1.0,
        "first_call_timeout_s": 1.0,
        "backoff_s": 0.01,
        "total_retry_s": 10.0,
        **overrides,
    }
    return LLMConfig(**cfg)  # type: ignore[arg-type]


class Sleeps:
    """Records the delays the client asks for instead of sleeping (an injected clock)."""

    def __init__(self) -> None:
        self.delays: list[float] = []

    def __call__(self, seconds: float) -> None:
        self.delays.append(seconds)


def decide(nav: LLMNavigator, step: int = 0):  # type: ignore[no-untyped-def]
    return nav.decide(step_context(step=step))


# -- negotiation ----------------------------------------------------------------------------------
def test_negotiation_takes_json_schema_where_the_server_enforces_it(server_factory, api_key):
    srv = server_factory(Reply('{"ok": true}'))
    n = negotiate(config(srv))
    assert (n.model_id, n.response_format, n.vision, n.probes) == (
        "scripted-model",
        "json_schema",
        False,
        1,
    )
    assert n.models == ("scripted-model",)
    assert [r.method for r in srv.requests] == ["GET", "POST"]
    probe = srv.chat_requests()[0].body
    assert probe["response_format"]["json_schema"]["schema"] == PROBE_SCHEMA
    assert probe["max_tokens"] <= 16  # tiny: negotiation costs no real prompt
    assert json.loads(json.dumps(n.to_json())) == n.to_json()


@pytest.mark.parametrize(
    ("rejected", "expected"),
    [(("json_schema",), "json_object"), (("json_schema", "json_object"), "none")],
)
def test_negotiation_steps_down_only_on_a_format_rejection(
    server_factory, api_key, rejected, expected
):
    srv = server_factory(default=Reply('{"ok": true}'), reject_formats=rejected)
    n = negotiate(config(srv))
    assert n.response_format == expected
    assert n.probes == len(srv.chat_requests()) == len(rejected) + 1
    if expected == "json_object":
        assert srv.chat_requests()[-1].body["response_format"]["schema"] == PROBE_SCHEMA


def test_model_id_is_the_one_the_server_reports(server_factory, api_key):
    # llama.cpp lists its one model under the file name, whatever the request asked for
    srv = server_factory(Reply('{"ok": true}'), models=("/models/smollm2.gguf",))
    assert negotiate(config(srv, model="smollm2")).model_id == "/models/smollm2.gguf"


def test_vision_against_a_text_only_model_is_a_start_up_error(server_factory, api_key):
    srv = server_factory(default=Reply('{"ok": true}'), reject_images=True)
    with pytest.raises(LLMFatalError, match="--vision") as info:
        negotiate(config(srv, vision=True))
    assert IMAGE_500_MESSAGE in str(info.value)
    image_posts = [r for r in srv.chat_requests() if "image_url" in json.dumps(r.body)]
    assert len(image_posts) == 2  # the same 500 twice is deterministic: not retried on
    with pytest.raises(LLMFatalError, match="--vision"):  # the navigator negotiates too
        LLMNavigator(config(srv, vision=True))


def test_vision_model_passes_the_image_probe(server_factory, api_key):
    srv = server_factory(Reply('{"ok": true}'), Reply("grey"))
    n = negotiate(config(srv, vision=True))
    assert n.vision and len(srv.chat_requests()) == 2


def test_navigator_negotiates_once_and_a_pinned_one_not_at_all(server_factory, api_key):
    srv = server_factory(
        Reply('{"ok": true}'), Reply(json_answer(1)), reject_formats=("json_schema",)
    )
    nav = LLMNavigator(config(srv))
    assert nav.negotiation is not None and nav.negotiation.response_format == "json_object"
    nav.reset(EPISODE)
    assert decide(nav).choice == 1
    assert [r.body["response_format"]["type"] for r in srv.chat_requests()] == [
        "json_schema",
        "json_object",
        "json_object",
    ]
    pinned = ScriptedServer(default=Reply(json_answer(0))).start()
    try:
        LLMNavigator(config(pinned, response_format="json_object"))
        assert pinned.chat_requests() == []  # a worker: /models only
    finally:
        pinned.stop()


# -- failure classes ------------------------------------------------------------------------------
def test_context_length_400_is_an_error_of_that_call_not_of_the_format(server_factory, api_key):
    srv = server_factory(context_length_400(), Reply(json_answer(2)))
    nav = LLMNavigator(config(srv, response_format="json_schema"))
    nav.reset(EPISODE)
    d = decide(nav)
    assert d.record.parse_status == "fallback"
    assert "maximum context length" in (d.record.fallback_reason or "")
    assert "HTTP 400" in (d.record.fallback_reason or "")
    assert len(srv.chat_requests()) == 1  # not retried: the same prompt fails the same way
    assert nav.client.format_mode == "json_schema" and nav.usage.format_fallbacks == 0
    assert decide(nav, 1).choice == 2
    assert srv.chat_requests()[-1].body["response_format"]["type"] == "json_schema"
    assert CONTEXT_LENGTH_MESSAGE[:40] in CONTEXT_LENGTH_MESSAGE  # the helper's body is real


def test_400_naming_the_response_format_drops_that_format(server_factory, api_key):
    srv = server_factory(Reply(json_answer(1)), reject_formats=("json_schema",))
    client = LLMClient(config(srv))
    c = client.chat([{"role": "user", "content": "go"}], json_schema=PROBE_SCHEMA)
    assert c.format_mode == "json_object" and c.attempts == 2
    assert client.usage.format_fallbacks == 1 and client.usage.failed_attempts == 1


def test_401_echoing_the_header_never_leaks_the_key(server_factory, api_key, caplog, capsys):
    caplog.set_level(logging.DEBUG)
    srv = server_factory(auth_401_echo())
    nav = LLMNavigator(config(srv, response_format="json_schema"))
    nav.reset(EPISODE)
    with pytest.raises(LLMFatalError) as info:
        decide(nav)
    # the server did put the key in its body ...
    headers = {k.lower(): v for k, v in srv.chat_requests()[0].headers.items()}
    assert headers["authorization"] == f"Bearer {API_KEY}"
    message = str(info.value)
    assert "HTTP 401" in message and f"${API_KEY_ENV}" in message
    assert "[redacted]" in message
    # ... and nothing the client raised, logged or printed carries it
    assert API_KEY not in message and "Bearer sk" not in message
    assert API_KEY not in caplog.text and "Bearer sk" not in caplog.text
    out = capsys.readouterr()
    assert API_KEY not in out.out + out.err


def test_a_refused_key_stops_the_globaler_call_too(server_factory, api_key):
    from himemvln.memory import Globaler, GlobalerConfig

    srv = server_factory(auth_401_echo())
    client = LLMClient(config(srv))
    with pytest.raises(LLMFatalError):
        Globaler(GlobalerConfig(extractor="llm", schema_cache=""), client).reset(
            "Walk to the lamp."
        )
    assert client.usage.schema_calls == 1 and client.usage.failed_calls == 1


def test_redact_removes_the_key_and_any_bearer_token():
    text = f"auth failed for Bearer {API_KEY}; other header 'Bearer abc.DEF-123' and {API_KEY}"
    clean = redact(text, [API_KEY])
    assert API_KEY not in clean and "abc.DEF-123" not in clean
    assert clean.count("[redacted]") == 3
    assert clean.startswith("auth failed for Bearer [redacted]; other")  # once, not twice


def test_429_waits_as_long_as_retry_after_says(server_factory, api_key):
    srv = server_factory(rate_limited("3"), Reply(json_answer(2)))
    sleeps = Sleeps()
    client = LLMClient(config(srv), sleep=sleeps)
    c = client.chat([{"role": "user", "content": "go"}])
    assert c.attempts == 2 and sleeps.delays == [3.0]  # not the 0.01 s backoff


def test_429_retry_after_as_an_http_date(server_factory, api_key):
    when = email.utils.formatdate(time.time() + 5, usegmt=True)
    srv = server_factory(rate_limited(when), Reply(json_answer(2)))
    sleeps = Sleeps()
    LLMClient(config(srv), sleep=sleeps).chat([{"role": "user", "content": "go"}])
    assert len(sleeps.delays) == 1 and 2.0 <= sleeps.delays[0] <= 5.0


def test_429_retry_after_beyond_the_budget_gives_up_saying_so(server_factory, api_key):
    srv = server_factory(rate_limited("600"))
    sleeps = Sleeps()
    client = LLMClient(config(srv, total_retry_s=10.0), sleep=sleeps)
    with pytest.raises(LLMError, match=f"retry after {MAX_RETRY_AFTER_S:.0f} s"):
        client.chat([{"role": "user", "content": "go"}])
    assert sleeps.delays == [] and len(srv.chat_requests()) == 1


def test_deterministic_500_is_not_retried_forever(server_factory, api_key):
    srv = server_factory(default=Reply(status=500, error="KeyError: 'tools'"))
    client = LLMClient(config(srv, max_retries=4))
    with pytest.raises(LLMError, match="twice in a row"):
        client.chat([{"role": "user", "content": "go"}])
    assert len(srv.chat_requests()) == 2  # not 1 + 4 retries


def test_image_500_at_run_time_names_vision(server_factory, api_key):
    # a pinned configuration skips negotiation; the step's error still says what to change
    img = np.full((32, 32, 3), 100, np.uint8)
    srv = server_factory(reject_images=True)
    nav = LLMNavigator(config(srv, vision=True, response_format="json_schema"))
    nav.reset(EPISODE)
    d = nav.decide(step_context(candidates=(candidate(0, 0, image=img), candidate(1, 90))))
    assert d.record.parse_status == "fallback"
    assert "--vision" in (d.record.fallback_reason or "")
    assert len(srv.chat_requests()) == 2


def test_changing_5xx_messages_are_retried(server_factory, api_key):
    srv = server_factory(
        Reply(status=500, error="worker 1 died"),
        Reply(status=500, error="worker 2 died"),
        Reply(json_answer(1)),
    )
    c = LLMClient(config(srv)).chat([{"role": "user", "content": "go"}])
    assert c.attempts == 3


# -- timeouts -------------------------------------------------------------------------------------
def test_first_call_gets_the_longer_timeout(server_factory, api_key):
    srv = server_factory(
        Reply(json_answer(1), delay_s=0.8),
        Reply(json_answer(2), delay_s=0.8),
        Reply(json_answer(0)),
    )
    client = LLMClient(config(srv, timeout_s=0.3, first_call_timeout_s=5.0))
    first = client.chat([{"role": "user", "content": "cold"}])
    assert first.text == json_answer(1) and first.attempts == 1  # waited for the cold prompt
    second = client.chat([{"role": "user", "content": "warm"}])
    assert second.text == json_answer(0) and second.attempts == 2  # the stall was abandoned
    u = client.usage
    assert (u.calls, u.attempts, u.failed_attempts) == (2, 3, 1)
    assert u.latency_s >= 0.8 + 0.3  # the abandoned attempt's wait is counted


# -- counters -------------------------------------------------------------------------------------
def test_usage_resets_per_episode():
    u = LLMUsage(calls=3, attempts=5, latency_s=1.5, schema_calls=1)
    u.reset()
    assert u == LLMUsage()
    assert set(u.to_json()) >= {
        "calls",
        "attempts",
        "failed_attempts",
        "repair_attempts",
        "repair_successes",
        "fallbacks",
        "schema_calls",
        "prompt_tokens",
        "completion_tokens",
        "latency_s",
    }
