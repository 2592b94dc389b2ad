"""Shared helpers of the eval tests: the small-image settings, the eval command line and the
run folder's summary and lines."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from himemvln.eval.results import RunLines, read_result_lines

LATENCY_KEYS = ("latency_s", "latency_per_step_s")

SMALL = [
    "--set",
    "env.rgb_size=64",
    "--set",
    "env.depth_size=64",
    "--set",
    "env.max_decision_steps=8",
]


def eval_argv(split: dict[str, Path], out: Path, *extra: str) -> list[str]:
    return [
        "eval",
        "--episodes",
        str(split["episodes"]),
        "--gt",
        str(split["gt"]),
        "--scenes-dir",
        str(split["houses"]),
        "--out",
        str(out),
        "--quiet",
        *SMALL,
        *extra,
    ]


def llm_eval_argv(split: dict[str, Path], out: Path, url: str, *extra: str) -> list[str]:
    """``eval_argv`` with the LLM navigator on the scripted server at ``url``."""
    return eval_argv(
        split,
        out,
        "--navigator",
        "llm",
        "--llm-url",
        url,
        "--model",
        "scripted-model",
        "--no-plots",
        *extra,
    )


def read_summary(out: Path) -> dict[str, Any]:
    return json.loads((out / "summary.json").read_text())


def deterministic_summary(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary without its wall-clock parts (the only ones a rerun may change)."""
    out = {k: v for k, v in summary.items() if k != "timing"}
    out["llm"] = {k: v for k, v in summary["llm"].items() if k not in LATENCY_KEYS}
    return out


def run_state(out: Path) -> RunLines:
    return RunLines.of(read_result_lines(out / "episodes.jsonl"))
