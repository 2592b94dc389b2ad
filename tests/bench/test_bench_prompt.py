"""``himemvln bench prompt``: the figures come out, and the prompt design holds its targets."""

from __future__ import annotations

import json

from himemvln.bench.prompt import (
    MAX_GROWTH,
    TARGET_PREFIX_SHARE,
    measure_prompt,
    synthetic_episode,
)
from himemvln.cli.main import main


def test_synthetic_memory_texts_are_windowed():
    steps = synthetic_episode(40)
    assert len(steps) == 40
    assert len(steps[39].last_moves) == 5
    # Window full: the Localer text stops growing (only numbers change).
    assert abs(len(steps[39].localer_text) - len(steps[9].localer_text)) < 60


def test_prompt_is_bounded_and_mostly_a_cached_prefix():
    r = measure_prompt(40)
    tokens = {int(k): v for k, v in r["tokens"].items()}
    assert set(tokens) == {1, 10, 40}
    assert tokens[40] <= tokens[10] * MAX_GROWTH
    assert r["prefix_tokens"] < min(tokens.values())
    assert r["prefix_share_min"] >= TARGET_PREFIX_SHARE


def test_cli_json(capsys):
    assert main(["bench", "prompt", "--json", "--similarity", "lexical", "--repeats", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["bench"] == "prompt"
    assert set(out["meets_targets"]) == {"prefix_share", "step_ms", "bounded"}
    for key in ("heuristic_decide", "llm_prompt_build_text", "llm_prompt_build_vision_5_jpeg"):
        assert out["time"][key]["median_ms"] > 0
