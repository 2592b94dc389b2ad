"""bench eval: the per-episode metric comparison between two runs, and its argument errors."""

from __future__ import annotations

import math

from himemvln.bench.eval import metric_differences
from himemvln.cli.main import main


def test_metric_differences_lists_each_changed_value_and_unscored_episode() -> None:
    base = {"a": {"sr": 1.0, "ne": 2.5, "ndtw": math.nan}, "b": {"sr": 0.0, "ne": 4.0}}
    same = {"a": {"sr": 1.0, "ne": 2.5, "ndtw": math.nan}, "b": {"sr": 0.0, "ne": 4.0}}
    assert metric_differences(base, same) == []  # NaN equals NaN: an unmeasured metric
    other = {"a": {"sr": 1.0, "ne": 2.5000001, "ndtw": math.nan}, "c": {"sr": 1.0}}
    assert metric_differences(base, other) == [
        {"episode": "a", "metric": "ne", "a": 2.5, "b": 2.5000001},
        {"episode": "b", "metric": "scored", "a": True, "b": False},
        {"episode": "c", "metric": "scored", "a": False, "b": True},
    ]


def test_bench_eval_refuses_an_unknown_backend(capsys) -> None:
    assert main(["bench", "eval", "--limit", "1", "--backends", "torch,tflite"]) == 2
    assert "tflite" in capsys.readouterr().err
