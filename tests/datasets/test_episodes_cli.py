"""``himemvln episodes generate``: files written, summary printed, bad sizes refused.

The command is driven through a parser holding only this command, so these tests do not
depend on the other commands' modules.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import pytest

from himemvln.cli import episodes as episodes_cli
from himemvln.cli import main as cli_main
from himemvln.datasets.r2r import load_episodes, load_ground_truth
from himemvln.errors import ConfigError


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="himemvln")
    episodes_cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(list(argv))
    return int(args.func(args))


def test_registered_in_the_himemvln_command() -> None:
    assert "himemvln.cli.episodes" in cli_main.COMMAND_MODULES


def test_generate_writes_files_and_a_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "eps"
    argv = [
        "episodes",
        "generate",
        "--houses",
        "2",
        "--per-house",
        "2",
        "--seed",
        "7",
        "--out",
        str(out),
        "--name",
        "mini",
        "--json",
    ]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    episodes = load_episodes(out / "mini.json.gz")
    gt = load_ground_truth(out / "mini_gt.json.gz", episodes=episodes)
    assert summary["episodes"] == len(episodes) == len(gt) == 4
    assert summary["houses"] == len(list((out / "houses").glob("*.json"))) == 2
    geo = [e.geodesic_distance for e in episodes]
    assert summary["geodesic_distance_m"]["min"] == pytest.approx(min(geo))
    assert summary["geodesic_distance_m"]["max"] == pytest.approx(max(geo))
    assert 5.0 <= min(geo) and max(geo) <= 20.0
    words = [len(e.instruction.text.split()) for e in episodes]
    assert summary["instruction_words"]["mean"] == pytest.approx(sum(words) / len(words))


def test_table_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["episodes", "generate", "--houses", "1", "--per-house", "1", "--out", str(tmp_path)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "geodesic distance" in printed and "instruction words" in printed
    assert (tmp_path / "episodes.json.gz").is_file()


@pytest.mark.parametrize("flag", ["--houses", "--per-house"])
def test_sizes_must_be_positive(flag: str, tmp_path: Path) -> None:
    argv = ["episodes", "generate", "--houses", "1", "--out", str(tmp_path), flag, "0"]
    with pytest.raises(ConfigError, match=f"{flag} must be at least 1"):
        main(argv)
