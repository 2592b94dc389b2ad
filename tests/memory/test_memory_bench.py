"""``himemvln bench memory`` runs and reports the figures it claims (no timing asserted)."""

from __future__ import annotations

import json

import pytest

from himemvln.bench.memory import measure_localer
from himemvln.cli.main import main


def test_measure_localer_reports_one_row() -> None:
    row = measure_localer(50, dim=32, repeats=10)
    assert row["nodes"] == 50 and row["repeats"] == 10 and row["dim"] == 32
    assert 0.0 < row["median_ms"] <= row["p90_ms"]
    assert row["revisits"] >= 5  # half the timed panoramas look like stored places


def test_bench_memory_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(
            ["bench", "memory", "--sizes", "20", "1000", "--dim", "16", "--repeats", "5", "--json"]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert [r["nodes"] for r in out["results"]] == [20, 1000]
    assert out["results"][0]["meets_target"] is None
    assert out["results"][1]["target_ms"] == 2.0
    assert isinstance(out["results"][1]["meets_target"], bool)


def test_bench_memory_rejects_bad_sizes(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "memory", "--sizes", "0"]) == 2
    assert "--sizes" in capsys.readouterr().err
