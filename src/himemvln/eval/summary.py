"""``summary.json``: a run's aggregate, computed from its ``episodes.jsonl`` alone.

Everything but ``timing`` depends only on the episodes' results, so a run killed and resumed
has the same summary as one that ran straight through.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from himemvln.agent.records import EpisodeLog, line_log
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.metrics import PROTOCOLS, SuccessProtocol
from himemvln.eval.statistics import bootstrap_settings, metric_intervals
from himemvln.eval.trajectories import ScoreReport, record_from_json, score_run
from himemvln.navigator.llm_client import LLMUsage

AMNESIA_KEYS = ("revisit_rate", "loop_count", "reversal_rate")


def score_lines(
    lines: Sequence[dict[str, Any]], dataset: EvalDataset, protocol: SuccessProtocol
) -> ScoreReport:
    by_id = {e.episode_id: e for e in dataset.episodes}
    records = [record_from_json(line, episodes_by_id=by_id) for line in lines]
    return score_run(records, dataset.episodes, dataset.gt, protocol)


def _logs(lines: Sequence[Mapping[str, Any]]) -> list[EpisodeLog]:
    """The agent's logs of the lines (an episode that failed before it had one has none)."""
    return [log for line in lines if (log := line_log(line)) is not None]


def _per_step(total: float, steps: int) -> float:
    return total / steps if steps else 0.0


def _finite(v: float) -> float | None:
    return None if isinstance(v, float) and math.isnan(v) else v


# Above this share of fallback decisions a run measures the fallback policy more than the
# model: said on the terminal and at the top of report.md (the share is issue #15's).
FALLBACK_WARNING_SHARE = 0.2
USAGE_FLOATS = ("latency_s",)


def llm_usage(lines: Sequence[dict[str, Any]]) -> dict[str, float | int]:
    """Sums of the episodes' ``llm_usage`` counters (schema calls and failed attempts
    included), and per decision step."""
    totals: dict[str, float | int] = LLMUsage().to_json()  # every key, zero without an LLM
    steps = 0
    for log in _logs(lines):
        if log.llm_usage is not None:
            for key, value in log.llm_usage.to_json().items():
                totals[key] += value
        steps += len(log.steps)
    decision_calls = totals.get("calls", 0) - totals.get("schema_calls", 0)
    return {
        **{k: (round(v, 6) if k in USAGE_FLOATS else v) for k, v in sorted(totals.items())},
        "decision_steps": steps,
        "calls_per_step": _per_step(decision_calls, steps),
        "prompt_tokens_per_step": _per_step(totals.get("prompt_tokens", 0), steps),
        "completion_tokens_per_step": _per_step(totals.get("completion_tokens", 0), steps),
        "latency_per_step_s": _per_step(totals.get("latency_s", 0.0), steps),
        "fallback_share": _per_step(totals.get("fallbacks", 0), steps),
    }


def llm_warnings(llm: Mapping[str, Any]) -> list[str]:
    """What a reader must see before trusting the table (one line each)."""
    share = float(llm["fallback_share"])
    if share <= FALLBACK_WARNING_SHARE:
        return []
    return [
        f"{100 * share:.0f} % of the decisions ({llm['fallbacks']} of "
        f"{llm['decision_steps']}) were fallbacks, not the model's: the table measures "
        "the fallback policy; see run.log and the episodes' fallback_reason"
    ]


def fallback_counts(lines: Sequence[dict[str, Any]]) -> dict[str, int]:
    counts = {
        "navigator_fallbacks": 0,
        "navigator_repair_attempts": 0,
        "navigator_repair_successes": 0,
        "schema_fallbacks": 0,
        "dead_ends": 0,
    }
    for log in _logs(lines):
        counts["navigator_fallbacks"] += log.counters.fallbacks
        counts["dead_ends"] += log.counters.dead_ends
        if log.llm_usage is not None:
            counts["navigator_repair_attempts"] += log.llm_usage.repair_attempts
            counts["navigator_repair_successes"] += log.llm_usage.repair_successes
        if log.globaler is not None:
            counts["schema_fallbacks"] += log.globaler.stats.fallbacks
    return counts


def step_timings(lines: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Mean seconds per decision step of each stage (perception, memory, navigator)."""
    sums: dict[str, float] = {}
    count = 0
    for log in _logs(lines):
        for step in log.steps:
            count += 1
            for key, value in step.timings.items():
                sums[key] = sums.get(key, 0.0) + value
    return {key: value / count for key, value in sorted(sums.items())} if count else {}


def error_counts(errored: Mapping[str, dict[str, Any]]) -> dict[str, Any]:
    """Errored episodes (not scored): how many, which, and by cause (type and traceback
    digest), so one failing component shows as one cause."""
    causes: dict[str, dict[str, Any]] = {}
    for eid, line in sorted(errored.items()):
        error = line["error"]
        key = f"{error['type']} {error.get('traceback_digest', '')}".strip()
        cause = causes.setdefault(
            key, {"type": error["type"], "message": error["message"], "episodes": []}
        )
        cause["episodes"].append(eid)
    return {"count": len(errored), "episodes": sorted(errored), "causes": list(causes.values())}


def _intervals(report: ScoreReport) -> dict[str, dict[str, float]]:
    """95 % bootstrap intervals of SR, SPL, nDTW, OSR and NE over the scored episodes."""
    per_episode = {eid: m.as_dict() for eid, m in report.per_episode.items()}
    return {k: v.to_json() for k, v in metric_intervals(per_episode).items()}


def build_summary(
    lines: Sequence[dict[str, Any]],
    dataset: EvalDataset,
    *,
    protocol: SuccessProtocol,
    fingerprint: str,
    selected: int,
    errored: Mapping[str, dict[str, Any]] | None = None,
    stopped_by: str | None = None,
) -> dict[str, Any]:
    """The aggregate of the finished (scored) ``lines``; ``errored`` episodes are counted,
    never scored; the run is ``complete`` when every selected episode finished."""
    errored = errored or {}
    scored = bool(lines) and all(e.goals for e in dataset.episodes)
    reports = {p: score_lines(lines, dataset, p) for p in PROTOCOLS} if scored else {}
    metrics = {p: r.to_json()["metrics"] for p, r in reports.items()} or None
    wall = sum(float(line.get("wall_s", 0.0)) for line in lines)
    return {
        "split": dataset.name,
        "protocol": protocol,
        "episodes": len(lines),
        "episodes_selected": selected,
        "episodes_errored": len(errored),
        "episodes_pending": selected - len(lines) - len(errored),
        "complete": len(lines) >= selected,
        "stopped_by": stopped_by,
        "scored": all(e.goals for e in dataset.episodes),
        "config_fingerprint": fingerprint,
        "metrics": metrics,
        "amnesia": {k: metrics[protocol][k] for k in AMNESIA_KEYS} if metrics else None,
        "intervals": {p: _intervals(r) for p, r in reports.items()} or None,
        "bootstrap": bootstrap_settings(),
        "llm": llm_usage(lines),
        "fallbacks": fallback_counts(lines),
        "warnings": llm_warnings(llm_usage(lines)),
        "errors": error_counts(errored),
        "timing": {
            "episode_wall_s_total": wall,
            "episode_wall_s_mean": wall / len(lines) if lines else 0.0,
            "per_step_s": step_timings(lines),
        },
    }
