"""LLMNavigator against a scripted OpenAI-compatible server over real loopback HTTP."""

from __future__ import annotations

import json
import logging
import socket

import numpy as np
import pytest
from navtest_helpers import API_KEY, API_KEY_ENV, EPISODE, candidate, step_context

from himemvln.errors import LLMError, LLMFatalError
from himemvln.navigator import LLMConfig, LLMNavigator, StepContext
from scripted_server import Reply, ScriptedServer, json_answer


def make_nav(srv: ScriptedServer, **overrides: object) -> LLMNavigator:
    """A navigator as an eval worker builds it: the format pinned, so no probe is sent."""
    cfg = {
        "url": srv.url,
        "model": "scripted-model",
        "api_key_env": API_KEY_ENV,
        "timeout_s": 1.0,
        "first_call_timeout_s": 1.0,
        "backoff_s": 0.01,
        "total_retry_s": 10.0,
        "response_format": "json_schema",
        **overrides,
    }
    nav = LLMNavigator(LLMConfig(**cfg))  # type: ignore[arg-type]
    nav.reset(EPISODE)
    return nav


def user_text(body: dict) -> str:
    content = body["messages"][1]["content"]
    if isinstance(content, str):
        return content
    return "".join(p.get("text", "") for p in content)


def test_valid_json_decision_tokens_and_latency(server_factory, api_key):
    srv = server_factory(Reply(json_answer(2, thought="the bed is right")))
    nav = make_nav(srv)
    d = nav.decide(step_context())
    assert d.choice == 2
    assert d.reasoning.thought == "the bed is right"
    assert d.reasoning.subgoals == ("walk ahead", "stop at the target")
    rec = d.record
    assert rec.parse_status == "ok" and rec.fallback_reason is None
    assert rec.llm_calls == 1 and rec.attempts == 1
    assert rec.prompt_tokens > 0 and rec.completion_tokens > 0  # from the usage field
    assert rec.latency_s > 0
    assert nav.stats.ok == 1 and nav.stats.fallbacks == 0
    assert nav.usage.calls == 1 and nav.usage.attempts == 1
    body = srv.chat_requests()[-1].body
    assert body["response_format"]["type"] == "json_schema"
    enum = body["response_format"]["json_schema"]["schema"]["properties"]["decision"]["enum"]
    assert enum == [0, 1, 2, "STOP"]
    assert body["temperature"] == 0.0


def test_stop_decision(server_factory, api_key):
    srv = server_factory(Reply(json_answer("STOP")))
    d = make_nav(srv).decide(step_context())
    assert d.choice is None and d.is_stop and d.record.parse_status == "ok"


def test_wrong_id_is_repaired(server_factory, api_key):
    srv = server_factory(Reply(json_answer(7)), Reply(json_answer(0)))
    nav = make_nav(srv)
    d = nav.decide(step_context())
    assert d.choice == 0
    assert d.record.parse_status == "repaired"
    assert "7" in (d.record.error or "")
    assert d.record.llm_calls == 2
    assert nav.stats.repairs == 1 and nav.stats.repaired == 1 and nav.stats.fallbacks == 0
    assert (nav.usage.repair_attempts, nav.usage.repair_successes, nav.usage.calls) == (1, 1, 2)
    repair_body = srv.chat_requests()[-1].body
    roles = [m["role"] for m in repair_body["messages"]]
    assert roles == ["system", "user", "assistant", "user"]
    assert "not one of the candidate ids" in repair_body["messages"][-1]["content"]


def test_wrong_id_twice_falls_back_to_highest_priority(server_factory, api_key):
    srv = server_factory(Reply(json_answer(7)), Reply(json_answer(9)))
    nav = make_nav(srv)
    d = nav.decide(step_context())
    assert d.choice == 1  # priority 0.9 beats 0.5 and 0.2
    assert d.record.parse_status == "fallback"
    assert "9" in (d.record.fallback_reason or "")
    assert nav.stats.fallbacks == 1 and nav.stats.repairs == 1
    assert (nav.usage.repair_attempts, nav.usage.repair_successes, nav.usage.fallbacks) == (1, 0, 1)


def test_prose_with_decision_is_read(server_factory, api_key):
    srv = server_factory(Reply("The sofa is on the left, so I choose candidate 1."))
    nav = make_nav(srv)
    d = nav.decide(step_context())
    assert d.choice == 1 and d.record.parse_status == "ok"
    assert nav.stats.pattern_parses == 1 and nav.stats.repairs == 0


def test_truncated_output_repair_then_fallback(server_factory, api_key):
    cut = Reply('{"subgoals": ["turn left", "walk past the co', finish_reason="length")
    srv = server_factory(cut, cut)
    nav = make_nav(srv)
    d = nav.decide(step_context())
    assert d.record.parse_status == "fallback" and d.choice == 1
    assert "cut off" in (d.record.fallback_reason or "")
    assert nav.stats.repairs == 1 and nav.stats.fallbacks == 1
    assert d.record.raw_output.startswith('{"subgoals"')
    assert d.record.repair_output is not None


def test_http_500_then_success(server_factory, api_key):
    srv = server_factory(Reply(status=500), Reply(status=503), Reply(json_answer(0)))
    nav = make_nav(srv)
    d = nav.decide(step_context())
    assert d.choice == 0 and d.record.parse_status == "ok"
    assert d.record.attempts == 3 and d.record.llm_calls == 1
    assert nav.stats.llm_errors == 0
    assert (nav.usage.calls, nav.usage.attempts, nav.usage.failed_attempts) == (1, 3, 2)


def test_429_is_retried(server_factory, api_key):
    srv = server_factory(Reply(status=429), Reply(json_answer(2)))
    d = make_nav(srv).decide(step_context())
    assert d.choice == 2 and d.record.attempts == 2


def test_stall_past_timeout_is_retried(server_factory, api_key):
    srv = server_factory(Reply(json_answer(2), delay_s=2.0), Reply(json_answer(0)))
    nav = make_nav(srv, timeout_s=0.3)
    d = nav.decide(step_context())
    assert d.choice == 0  # the stalled answer was abandoned, the retry's answer used
    assert d.record.attempts == 2


def test_server_failing_falls_back_then_gives_up(server_factory, api_key):
    srv = server_factory(default=Reply(status=503))
    nav = make_nav(srv, max_retries=1)
    nav.max_consecutive_failures = 2
    d = nav.decide(step_context())
    assert d.record.parse_status == "fallback" and d.choice == 1
    assert "HTTP 503" in (d.record.fallback_reason or "")
    assert d.record.attempts == 2 and d.record.llm_calls == 0  # the failed tries are recorded
    assert srv.url in (d.record.fallback_reason or "")
    with pytest.raises(LLMError, match="in a row"):
        nav.decide(step_context(step=1))
    assert nav.stats.llm_errors == 2
    # every POST the server got is counted, the failed ones too
    assert nav.usage.attempts == nav.usage.failed_attempts == len(srv.chat_requests()) == 4
    assert nav.usage.calls == nav.usage.failed_calls == 2 and nav.usage.latency_s > 0


def test_refused_key_stops_at_once(server_factory, api_key):
    srv = server_factory(Reply(status=401))
    nav = make_nav(srv, response_format="none")
    with pytest.raises(LLMFatalError, match="API key") as info:
        nav.decide(step_context())
    assert info.value.fatal  # the runner stops the run on it
    assert len(srv.chat_requests()) == 1


def test_response_format_is_negotiated_down(server_factory, api_key):
    # llama-cpp-python's server takes {"type": "json_object", "schema": ...} only.
    srv = server_factory(
        Reply(json_answer(1)), Reply(json_answer(2)), reject_formats=("json_schema",)
    )
    nav = make_nav(srv)
    assert nav.decide(step_context()).choice == 1
    assert nav.decide(step_context(step=1)).choice == 2
    kinds = [r.body["response_format"]["type"] for r in srv.chat_requests()]
    assert kinds == ["json_schema", "json_object", "json_object"]
    assert "schema" in srv.chat_requests()[-1].body["response_format"]


def test_no_candidates_stops_without_a_call(server_factory, api_key):
    srv = server_factory()
    nav = make_nav(srv)
    d = nav.decide(step_context(candidates=()))
    assert d.choice is None and d.record.parse_status == "fallback"
    assert srv.chat_requests() == []


def test_memory_texts_are_in_the_prompt_and_prefix_is_stable(server_factory, api_key):
    srv = server_factory(default=Reply(json_answer(0)))
    nav = make_nav(srv)
    for k in range(3):
        nav.decide(
            step_context(
                step=k,
                localer_text=f"LOCALER-{k}: place {k} is new",
                globaler_text=f"GLOBALER-{k}: origin {k + 1} m behind",
                last_moves=tuple(f"front {i}.00 m" for i in range(k)),
                came_from="back",
            )
        )
    bodies = [r.body for r in srv.chat_requests()]
    for k, body in enumerate(bodies):
        text = user_text(body)
        assert f"LOCALER-{k}: place {k} is new" in text
        assert f"GLOBALER-{k}: origin {k + 1} m behind" in text
        assert "[1] left" in text
    systems = {b["messages"][0]["content"] for b in bodies}
    assert len(systems) == 1
    # The user message starts with the episode block (instruction + schema), byte-identical.
    episode_block = nav.prompts.episode_text(EPISODE)
    assert EPISODE.instruction in episode_block and "FinalTarget: lamp" in episode_block
    for body in bodies:
        assert user_text(body).startswith(episode_block + "\n\n")
    # And nothing of the per-step part sneaks before it.
    assert all(user_text(b).index("LOCALER") > len(episode_block) for b in bodies)


def test_images_only_for_vision(server_factory, api_key):
    img = np.full((64, 48, 3), 128, np.uint8)
    cands = (candidate(0, 0, image=img, priority=0.1), candidate(1, 90, image=img))
    srv = server_factory(default=Reply(json_answer(0)))
    text_nav = make_nav(srv, vision=False)
    text_nav.decide(step_context(candidates=cands))
    vision_nav = make_nav(srv, vision=True, image_size=32)
    d = vision_nav.decide(step_context(candidates=cands))
    text_body, vision_body = (r.body for r in srv.chat_requests())
    assert isinstance(text_body["messages"][1]["content"], str)
    assert "data:image" not in json.dumps(text_body)
    parts = vision_body["messages"][1]["content"]
    urls = [p["image_url"]["url"] for p in parts if p["type"] == "image_url"]
    assert len(urls) == 2 and all(u.startswith("data:image/jpeg;base64,") for u in urls)
    # The record keeps a placeholder with the size, never the bytes.
    record = json.dumps(d.to_json())
    assert "base64" not in record
    assert "24x32 image/jpeg" in record  # width x height after scaling the longer side to 32


def test_api_key_sent_as_bearer_but_never_recorded_or_logged(server_factory, api_key, caplog):
    caplog.set_level(logging.DEBUG)
    srv = server_factory(Reply(json_answer(9)), Reply(status=500), Reply(json_answer(1)))
    nav = make_nav(srv)
    d = nav.decide(step_context())
    assert d.choice == 1
    auth = {k.lower(): v for k, v in srv.chat_requests()[0].headers.items()}["authorization"]
    assert auth == f"Bearer {API_KEY}"
    assert API_KEY not in json.dumps(d.to_json())
    assert API_KEY not in caplog.text
    assert all(API_KEY not in str(r.args) for r in caplog.records)
    assert API_KEY not in repr(nav.config)


def test_keyless_server_gets_a_placeholder(server_factory, monkeypatch):
    monkeypatch.delenv(API_KEY_ENV, raising=False)
    srv = server_factory(Reply(json_answer(0)))
    make_nav(srv).decide(step_context())
    headers = {k.lower(): v for k, v in srv.chat_requests()[0].headers.items()}
    assert headers["authorization"].startswith("Bearer ") and len(headers["authorization"]) > 8


def test_unreachable_server_is_reported_with_its_url():
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/v1"
    with pytest.raises(LLMError, match="unreachable") as info:
        LLMNavigator(LLMConfig(url=url, model="m", timeout_s=2.0))
    assert url in str(info.value)


def test_globaler_call_goes_through_the_same_client(server_factory, api_key):
    from himemvln.memory.globaler import ANSWER_SCHEMA

    answer = '{"PrimaryDir": "left", "FinalTarget": "lamp", "NavPattern": "lamp"}'
    srv = server_factory(Reply(answer), Reply("a kitchen"), reject_formats=("json_schema",))
    nav = make_nav(srv)
    assert nav.llm.model_name == "scripted-model"
    text = nav.llm.complete_schema([{"role": "user", "content": "Extract."}], ANSWER_SCHEMA)
    assert text == answer
    # the negotiated format (here json_object, after the server refused json_schema)
    formats = [r.body["response_format"] for r in srv.chat_requests()]
    assert [f["type"] for f in formats] == ["json_schema", "json_object"]
    assert formats[-1]["schema"] == ANSWER_SCHEMA
    assert nav.llm.complete([{"role": "user", "content": "Name a room."}]) == "a kitchen"
    assert "response_format" not in srv.chat_requests()[-1].body  # plain text (VLM tagger)
    assert (nav.usage.calls, nav.usage.schema_calls, nav.usage.attempts) == (2, 1, 3)
    assert nav.usage.format_fallbacks == 1


def test_record_is_json_and_replayable(server_factory, api_key):
    srv = server_factory(Reply(json_answer(1)))
    nav = make_nav(srv)
    step: StepContext = step_context(localer_text="L", globaler_text="G")
    d = nav.decide(step)
    data = json.loads(json.dumps(d.to_json()))
    assert data["decision"] == 1
    assert data["record"]["messages"][0]["role"] == "system"
    # Replaying the recorded prompt reproduces the request the server got, byte for byte.
    assert data["record"]["messages"] == srv.chat_requests()[0].body["messages"]
    assert data["record"]["messages"] == nav.build_messages(step)


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match="max_tokens"):
        LLMConfig(max_tokens=0)
    with pytest.raises(ValueError, match="url"):
        LLMConfig(url="localhost:8000")
    assert LLMConfig(url="http://h:1").base_url() == "http://h:1/v1"
