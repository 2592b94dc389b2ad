"""``himemvln bench serve`` measures every wire form, over real HTTP too."""

from __future__ import annotations

import json

import pytest

from himemvln.bench.serve import FORMS
from himemvln.cli import bench
from himemvln.cli.main import main


def test_registered() -> None:
    assert "himemvln.bench.serve" in bench.BENCH_MODULES


def test_bench_serve_json(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "serve", "--rgb-size", "32", "--depth-size", "32", "--repeats", "2", "--json"]
    assert main(argv) == 0
    figures = json.loads(capsys.readouterr().out)
    assert [row["form"] for row in figures["forms"]] == list(FORMS)
    for row in figures["forms"]:
        assert row["bytes"] > 0 and row["decode"]["median_ms"] > 0
        assert row["http"]["server_ms"] > 0 and row["http"]["round_trip_ms"] > 0
        assert row["overhead_ms"] == pytest.approx(
            row["http"]["server_ms"] + figures["reply"]["median_ms"]
        )
        assert row["meets_target"] == (row["overhead_ms"] <= figures["target_ms"])
