"""Bootstrap intervals in summary.json/report.md and paired differences in ``himemvln compare``."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from eval_helpers import eval_argv

from himemvln.cli.main import main
from himemvln.errors import ConfigError
from himemvln.eval.results import read_result_lines
from himemvln.eval.statistics import (
    INTERVAL_METRICS,
    bootstrap_mean,
    check_same_episodes,
    paired_differences,
)


def test_the_interval_is_seeded_and_close_to_the_normal_one_for_a_success_rate() -> None:
    rng = np.random.default_rng(7)
    sr = (rng.random(400) < 0.35).astype(float)
    a, b = bootstrap_mean(sr), bootstrap_mean(sr)
    assert a == b  # fixed seed: the same episodes give the same interval
    assert a.low < a.mean < a.high
    half = 1.96 * math.sqrt(a.mean * (1 - a.mean) / sr.size)  # Wald interval of a proportion
    assert a.high - a.low == pytest.approx(2 * half, rel=0.1)
    assert a.mean - a.low == pytest.approx(half, rel=0.15)
    # a quarter of the episodes: about twice as wide
    quarter = bootstrap_mean(sr[:100])
    assert 1.6 < (quarter.high - quarter.low) / (a.high - a.low) < 2.4


def test_nans_are_dropped_and_no_finite_value_is_an_error() -> None:
    iv = bootstrap_mean([1.0, math.nan, 3.0, 1.0, 3.0])
    assert iv.mean == 2.0 and 1.0 <= iv.low <= iv.high <= 3.0
    with pytest.raises(ValueError, match="no finite"):
        bootstrap_mean([math.nan])


def test_paired_interval_is_narrower_than_the_unpaired_spread() -> None:
    rng = np.random.default_rng(3)
    difficulty = rng.random(200)  # shared by both runs: cancels in the pairs
    base = {str(i): {"SR": float(d > 0.6), "NE": 6 * d} for i, d in enumerate(difficulty)}
    better = {str(i): {"SR": float(d > 0.5), "NE": 6 * d - 0.5} for i, d in enumerate(difficulty)}
    diffs = paired_differences(base, better, metrics=("SR", "NE"))
    assert diffs["SR"].mean == pytest.approx(
        np.mean([better[k]["SR"] - base[k]["SR"] for k in base])
    )
    assert diffs["SR"].excludes_zero and diffs["SR"].low > 0
    assert diffs["NE"].mean == pytest.approx(-0.5) and diffs["NE"].high == pytest.approx(-0.5)
    own = bootstrap_mean([m["SR"] for m in base.values()])
    assert diffs["SR"].high - diffs["SR"].low < own.high - own.low
    same = paired_differences(base, base, metrics=("SR",))["SR"]
    assert (same.mean, same.low, same.high) == (0.0, 0.0, 0.0) and not same.excludes_zero


def test_runs_over_other_episodes_are_not_paired() -> None:
    starts = {"1": [0.0, 0.0, 0.0], "2": [1.0, 0.0, 1.0]}
    check_same_episodes("a", starts, "b", dict(starts))
    with pytest.raises(ConfigError, match=r"not the same episodes \(1 only in the first"):
        check_same_episodes("a", starts, "b", {"1": starts["1"]})
    with pytest.raises(ConfigError, match="start at different places"):
        check_same_episodes("a", starts, "b", {**starts, "2": [3.0, 0.0, 1.0]})


@pytest.fixture(scope="module")
def two_runs(mini_split: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("paired")
    full, amnesic = root / "full", root / "amnesic"
    assert main(eval_argv(mini_split, full, "--no-plots")) == 0
    assert main(eval_argv(mini_split, amnesic, "--no-plots", "--no-localer", "--no-globaler")) == 0
    return [full, amnesic]


def test_summary_and_report_carry_the_intervals(two_runs: list[Path]) -> None:
    summary = json.loads((two_runs[0] / "summary.json").read_text())
    assert summary["bootstrap"]["resamples"] == 2000 and summary["bootstrap"]["seed"] == 0
    lines = read_result_lines(two_runs[0] / "episodes.jsonl")
    for protocol in ("vlnce", "opennav"):
        intervals = summary["intervals"][protocol]
        assert set(intervals) == set(INTERVAL_METRICS)
        for name, iv in intervals.items():
            values = [line["metrics"][protocol][name] for line in lines]
            assert iv["mean"] == pytest.approx(summary["metrics"][protocol][name])
            assert min(values) <= iv["low"] <= iv["mean"] <= iv["high"] <= max(values)
    report = (two_runs[0] / "report.md").read_text()
    assert "95 % intervals (percentile bootstrap over episodes, 2000 resamples, seed 0)" in report
    sr = summary["intervals"]["vlnce"]["SR"]
    assert f"| SR (%) | {100 * sr['mean']:.2f} | {100 * sr['low']:.2f} | " in report


def test_compare_pairs_runs_over_the_same_episodes(
    two_runs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "compare.md"
    assert main(["compare", *map(str, two_runs), "--out", str(out)]) == 0
    text = out.read_text()
    assert "Paired differences against full" in text
    full = {
        ln["episode_id"]: ln["metrics"]["vlnce"]
        for ln in read_result_lines(two_runs[0] / "episodes.jsonl")
    }
    amnesic = {
        ln["episode_id"]: ln["metrics"]["vlnce"]
        for ln in read_result_lines(two_runs[1] / "episodes.jsonl")
    }
    d_ne = np.mean([amnesic[k]["NE"] - full[k]["NE"] for k in full])
    paired = text[text.index("Paired differences") :]
    row = next(line for line in paired.splitlines() if line.startswith("| amnesic"))
    assert f"| {d_ne:+.2f} [" in row
    assert "paired differences against full" in capsys.readouterr().out


def test_compare_refuses_to_pair_runs_over_other_episodes(
    two_runs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fewer = tmp_path / "fewer"
    shutil.copytree(two_runs[1], fewer)
    lines = (fewer / "episodes.jsonl").read_text().splitlines(keepends=True)
    (fewer / "episodes.jsonl").write_text("".join(lines[:2]))
    capsys.readouterr()
    assert main(["compare", str(two_runs[0]), str(fewer)]) == 2
    err = capsys.readouterr().err
    assert "not the same episodes (2 only in the first" in err and "--unpaired" in err
    # side by side stays possible, and says nothing about pairs
    assert main(["compare", str(two_runs[0]), str(fewer), "--unpaired"]) == 0
    assert "paired differences" not in capsys.readouterr().out
