"""Robot-server sessions over one LLM client: one connection pool, counters per session."""

from __future__ import annotations

from himemvln.eval.config import load_config
from himemvln.serve.agents import SharedModels
from scripted_server import Reply, ScriptedServer, json_answer


def test_each_session_counts_its_own_llm_use_and_its_own_schema_call() -> None:
    schema = '{"PrimaryDir": "left", "FinalTarget": "the lamp", "NavPattern": "lamp"}'
    with ScriptedServer(default=Reply(json_answer(0))) as server:
        server.push(Reply('{"ok": true}'))  # the template's negotiation probe, at load
        config = load_config(
            None,
            [
                "localer.enabled=false",
                "navigator.kind=llm",
                f"navigator.url={server.url}",
                "globaler.extractor=llm",
                "globaler.schema_cache=''",  # every call reaches the server
            ],
        )
        models = SharedModels.load(config)
        a, b = models.new_agent(), models.new_agent()
        assert a.navigator.llm is not b.navigator.llm  # counters of their own ...
        assert a.navigator.llm.format_mode == b.navigator.llm.format_mode == "json_schema"
        assert a.globaler.extractor is a.navigator.llm  # ... the schema call's included
        server.push(Reply(schema))
        a.start("ep-a", "Turn left and stop at the lamp.")
        b.start("ep-b", "Walk to the sofa.")  # a concurrent session's reset leaves a's alone
    usage_a, usage_b = a.episode_log().llm_usage, b.episode_log().llm_usage
    assert usage_a is not None and usage_b is not None
    assert usage_a.schema_calls == 1
    assert usage_a.attempts == 1
    assert usage_b.schema_calls == 1
