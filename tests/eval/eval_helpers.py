"""Shared helpers of the eval tests: the small-image settings and the eval command line."""

from __future__ import annotations

from pathlib import Path

SMALL = [
    "--set", "env.rgb_size=64", "--set", "env.depth_size=64", "--set",
    "env.max_decision_steps=8",
]  # fmt: skip


def eval_argv(split: dict[str, Path], out: Path, *extra: str) -> list[str]:
    return [
        "eval", "--episodes", str(split["episodes"]), "--gt", str(split["gt"]),
        "--scenes-dir", str(split["houses"]), "--out", str(out), "--quiet", *SMALL, *extra,
    ]  # fmt: skip
