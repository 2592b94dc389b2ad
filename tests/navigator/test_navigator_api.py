"""The navigator contract: registry, fallback rule, records."""

from __future__ import annotations

import json

import numpy as np
import pytest
from navtest_helpers import API_KEY_ENV, EPISODE, candidate, step_context

from himemvln.errors import ConfigError, UnknownNameError
from himemvln.navigator import (
    NAVIGATORS,
    Decision,
    Navigator,
    Reasoning,
    StepRecord,
    available_navigators,
    fallback_choice,
    make_navigator,
)
from himemvln.navigator.base import CandidateInfo
from scripted_server import Reply, json_answer


def test_unknown_navigator_lists_the_available_ones():
    with pytest.raises(UnknownNameError) as info:
        make_navigator("x")
    assert str(info.value) == "Unknown navigator 'x'. Available: heuristic, llm"


def test_every_registered_name_builds(server_factory, api_key):
    srv = server_factory(Reply(json_answer(1)))
    options = {
        "heuristic": {"similarity": "lexical"},
        "llm": {"url": srv.url, "model": "scripted-model", "api_key_env": API_KEY_ENV},
    }
    assert set(options) == set(NAVIGATORS) == set(available_navigators())
    for name in available_navigators():
        nav = make_navigator(name, **options[name])
        assert isinstance(nav, Navigator) and nav.name == name
        nav.reset(EPISODE)
        d = nav.decide(step_context())
        assert d.choice in (None, 0, 1, 2)
        json.dumps(d.to_json())
    assert make_navigator("heuristic", similarity="lexical").llm is None


@pytest.mark.parametrize("name", ["heuristic", "llm"])
def test_unknown_option_names_the_allowed_ones(name):
    with pytest.raises(ConfigError, match="allowed:.*"):
        make_navigator(name, no_such_option=1)


def test_fallback_is_highest_priority_ties_by_id():
    cands = (
        candidate(3, 0, priority=0.5),
        candidate(1, 90, priority=0.9),
        candidate(0, 180, priority=0.9),
    )
    assert fallback_choice(step_context(candidates=cands)) == 0
    words = (
        CandidateInfo(5, 0.0, 1.0, "front", priority_word="low"),
        CandidateInfo(7, 1.0, 1.0, "front-left", priority_word="high"),
    )
    assert fallback_choice(step_context(candidates=words)) == 7
    plain = (candidate(4, 0), candidate(2, 90))
    assert fallback_choice(step_context(candidates=plain)) == 2
    assert fallback_choice(step_context(candidates=())) is None


def test_candidate_with_image_compares_without_it():
    a = candidate(0, 0, image=np.zeros((4, 4, 3), np.uint8))
    b = candidate(0, 0, image=np.ones((4, 4, 3), np.uint8))
    assert a == b  # images are not part of equality (arrays have no truth value)


def test_decision_json_round_trip():
    rec = StepRecord(
        messages=({"role": "user", "content": "hi"},),
        raw_output="{}",
        parse_status="ok",
        latency_s=0.5,
        prompt_tokens=10,
        llm_calls=1,
    )
    d = Decision(None, Reasoning(("a",), 0, 1.0, "done"), rec)
    data = json.loads(json.dumps(d.to_json()))
    assert data["decision"] == "STOP"
    assert data["reasoning"]["subgoals"] == ["a"]
    assert data["record"]["prompt_tokens"] == 10
    assert data["record"]["messages"] == [{"role": "user", "content": "hi"}]
