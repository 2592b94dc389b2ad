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


def test_bench_serve_concurrent_json(capsys: pytest.CaptureFixture[str]) -> None:
    """A ``himemvln serve`` subprocess, 2 episodes alone then at once, and the attacks."""
    argv = [
        "bench",
        "serve",
        "--concurrent",
        "2",
        "--steps",
        "2",
        "--rgb-size",
        "32",
        "--depth-size",
        "32",
        "--set",
        "localer.enabled=false",
        "--json",
    ]
    assert main(argv) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["errors"] == 0, figures["error_messages"]
    assert figures["identical_to_solo"] == figures["episodes"] == 2
    assert figures["server_ms"]["n"] == figures["agent_ms"]["n"] > 0
    # every step's reply carried the Server-Timing header the target is held to
    assert figures["server_work_ms"]["n"] == figures["agent_ms"]["n"]
    assert figures["target_figure"] == "server_work_ms"
    assert figures["peak_rss_mb"] >= figures["rss_after_load_mb"] > 0
    attack = figures["attack"]
    assert attack["statuses"] == [401] and attack["statuses_at_once"] == [401] * 4
    assert attack["idle_closed_after_s"] is not None
    assert attack["half_line_closed_after_s"] is not None
    assert figures["meets_targets"] == (
        figures["server_work_ms"]["p95"] <= figures["targets"]["server_p95_ms"]
        and figures["peak_rss_mb"] <= figures["targets"]["peak_rss_mb"]
    )
