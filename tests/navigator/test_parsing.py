"""The tolerant answer parser and the decision schema."""

from __future__ import annotations

import json

import pytest

from himemvln.navigator.parsing import (
    AnswerError,
    decision_schema,
    first_json_object,
    parse_answer,
)

IDS = (0, 1, 2, 4)


def test_plain_json():
    a = parse_answer(
        '{"subgoals": ["a", "b"], "current_subgoal": 1, "progress": 0.4, '
        '"thought": "go", "decision": 4}',
        IDS,
    )
    assert a.choice == 4 and a.method == "json"
    assert a.reasoning.subgoals == ("a", "b") and a.reasoning.current_subgoal == 1
    assert a.reasoning.progress == pytest.approx(0.4)


@pytest.mark.parametrize(
    ("text", "choice"),
    [
        ('Sure! ```json\n{"thought": "x", "decision": "2"}\n``` Hope it helps.', 2),
        ('{"decision": "STOP"}', None),
        ('{"decision": "stop."}', None),
        ('{"decision": "candidate 1"}', 1),
        ('{"decision": 2.0}', 2),
        ("{'thought': 'python style', 'decision': 1,}", 1),
        ('{"thought": "a } in a string {", "decision": 0}', 0),
        ('noise {not json} then {"decision": 1}', 1),
    ],
)
def test_tolerant_json(text, choice):
    assert parse_answer(text, IDS).choice == choice


@pytest.mark.parametrize(
    ("text", "choice"),
    [
        ("I choose candidate 2 because the sofa is there.", 2),
        ("Decision: 4", 4),
        ('"decision": "STOP"  (the JSON was cut here', None),
        ("The target is right here, so STOP.", None),
        ("Only candidate 1 shows the hallway.", 1),
        ("My answer is 0.", 0),
    ],
)
def test_decision_from_prose(text, choice):
    a = parse_answer(text, IDS)
    assert a.choice == choice and a.method == "pattern"


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ('{"decision": 3}', "not one of the candidate ids"),
        ('{"decision": null}', "neither a candidate id"),
        ('{"decision": true}', "not a candidate id"),
        ("Candidate 0 has a door and candidate 2 a bed.", "does not say which"),
        ("I am not sure where to go.", "no JSON object"),
        ('{"subgoals": ["walk past the so', "no JSON object"),
    ],
)
def test_unusable_answers_say_why(text, problem):
    with pytest.raises(AnswerError, match=problem):
        parse_answer(text, IDS)


def test_truncation_is_named():
    with pytest.raises(AnswerError, match="cut off"):
        parse_answer('{"subgoals": ["walk', IDS, truncated=True)


def test_malformed_reasoning_fields_get_defaults():
    a = parse_answer(
        '{"subgoals": "one", "current_subgoal": "x", "progress": 7, "decision": 0}', IDS
    )
    assert a.reasoning.subgoals == ("one",)
    assert a.reasoning.current_subgoal == 0 and a.reasoning.progress == 1.0


def test_first_json_object_none_when_unbalanced():
    assert first_json_object('{"a": {"b": 1}') is None
    assert first_json_object('x {"a": {"b": 1}} y') == {"a": {"b": 1}}


def test_schema_restricts_decision_to_this_step():
    schema = decision_schema([3, 5])
    assert schema["properties"]["decision"]["enum"] == [3, 5, "STOP"]
    assert list(schema["properties"])[-1] == "decision"  # think first, decide last
    json.dumps(schema)
