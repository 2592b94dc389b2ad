"""``himemvln bench habitat`` runs and reports its figures (the timings are not asserted)."""

from __future__ import annotations

import json

from himemvln.cli.main import main


def test_bench_habitat_prints_the_overhead_and_compares_the_trajectories(capsys):
    argv = [
        "bench",
        "habitat",
        "--steps",
        "3",
        "--rgb-size",
        "32",
        "--depth-size",
        "32",
        "--double-version",
        "0.1.7",
        "--json",
    ]
    assert main(argv) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["identical_trajectories"] is True
    assert figures["double"] == "0.1.7" and figures["target_ms"] == 5.0
    assert figures["panorama_bytes"] == 12 * (32 * 32 * 3 + 32 * 32 * 4)
    for key in ("render_ms", "in_process_step_ms", "sidecar_step_ms", "overhead_ms"):
        assert figures[key] >= 0.0


def test_bench_habitat_names_the_missing_double(tmp_path, capsys):
    assert main(["bench", "habitat", "--double", str(tmp_path), "--steps", "1"]) != 0
    assert "no habitat_sim double in" in capsys.readouterr().err
