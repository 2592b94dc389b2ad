"""The human- and script-readable outputs of a run: ``report.md`` and VLN-CE ``stats_*.json``."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from himemvln.eval.trajectories import ScoreReport

if TYPE_CHECKING:
    from himemvln.eval.config import EvalConfig

# VLN-CE's measure names (habitat_extensions/measures.py) for the files its scripts read.
VLNCE_NAMES = {
    "NE": "distance_to_goal",
    "SR": "success",
    "SPL": "spl",
    "nDTW": "ndtw",
    "SDTW": "sdtw",
    "TL": "path_length",
    "OSR": "oracle_success",
    "steps": "steps_taken",
}


def _pct(v: float | None) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.2f}"


def _num(v: float | None, digits: int = 2) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def metrics_table_md(
    rows: Sequence[tuple[str, Mapping[str, float | None]]], first: str = "run"
) -> str:
    """The paper's table as Markdown: one row per (name, metrics); ``first`` heads the names
    (a run, or a protocol)."""
    out = [
        f"| {first} | TL (m) | NE (m) | nDTW (%) | OSR (%) | SR (%) | SPL (%) | SDTW (%) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, m in rows:
        out.append(
            f"| {name} | {_num(m['TL'])} | {_num(m['NE'])} | {_pct(m['nDTW'])} | "
            f"{_pct(m['OSR'])} | {_pct(m['SR'])} | {_pct(m['SPL'])} | {_pct(m.get('SDTW'))} |"
        )
    return "\n".join(out)


def step_limit(config: EvalConfig) -> int:
    """The decision steps an episode may take: the env's limit, or Open-Nav's fixed count."""
    if config.agent.stop_protocol == "fixed":
        return min(config.agent.fixed_steps + 1, config.env.max_decision_steps)
    return config.env.max_decision_steps


def how_it_ended(line: Mapping[str, Any], step_limit: int | None = None) -> str:
    """'STOP' (the agent chose it), 'STOP at step limit' (it stopped on its last allowed
    decision step, which the heuristic navigator does when the budget runs out), 'step
    limit' (the environment truncated), or 'error'."""
    if line.get("status") == "error" or line.get("error"):
        return "error"
    if line.get("truncated"):
        return "step limit"
    if line.get("stopped"):
        at_limit = step_limit is not None and int(line.get("steps") or 0) >= step_limit
        return "STOP at step limit" if at_limit else "STOP"
    return "ended"


def intervals_md(summary: Mapping[str, Any]) -> list[str]:
    """The run protocol's means with their 95 % bootstrap intervals (summary's ``intervals``)."""
    intervals = (summary.get("intervals") or {}).get(summary["protocol"])
    if not intervals:
        return []
    boot = summary["bootstrap"]
    out = [
        f"{100 * boot['confidence']:.0f} % intervals ({boot['method']}, {boot['resamples']} "
        f"resamples, seed {boot['seed']}):",
        "",
        "| metric | mean | low | high |",
        "|---|---:|---:|---:|",
    ]
    for name, iv in intervals.items():
        fmt = _num if name == "NE" else _pct
        out.append(
            f"| {name}{' (m)' if name == 'NE' else ' (%)'} | {fmt(iv['mean'])} | "
            f"{fmt(iv['low'])} | {fmt(iv['high'])} |"
        )
    return [*out, ""]


def amnesia_table_md(
    rows: Sequence[tuple[str, Mapping[str, float | None]]], first: str = "run"
) -> str:
    out = [
        f"| {first} | revisit rate (%) | loops / episode | reversal rate (%) |",
        "|---|---:|---:|---:|",
    ]
    for name, m in rows:
        out.append(
            f"| {name} | {_pct(m['revisit_rate'])} | {_num(m['loop_count'])} | "
            f"{_pct(m['reversal_rate'])} |"
        )
    return "\n".join(out)


def llm_use_md(llm: Mapping[str, Any]) -> str:
    """The LLM counters of a run in one paragraph (all zero for a navigator without one)."""
    return (
        f"{llm['calls']} calls ({llm['calls_per_step']:.2f} per decision step, plus "
        f"{llm['schema_calls']} schema calls; {llm['failed_calls']} failed), "
        f"{llm['attempts']} HTTP attempts ({llm['failed_attempts']} failed), "
        f"{llm['repair_attempts']} repair calls ({llm['repair_successes']} repaired), "
        f"{llm['format_fallbacks']} response-format fallbacks; "
        f"{llm['prompt_tokens_per_step']:.0f} prompt and "
        f"{llm['completion_tokens_per_step']:.0f} completion tokens per step, "
        f"{1000 * llm['latency_per_step_s']:.0f} ms latency per step."
    )


def errored_line(summary: Mapping[str, Any]) -> str | None:
    """'N episodes errored (not scored) ...': the line after the table and atop report.md."""
    count = summary["episodes_errored"]
    pending = summary["episodes_pending"]
    if not count and not summary.get("stopped_by"):
        return None
    text = (
        f"{count} episode{'s' if count != 1 else ''} errored (not scored; rerun the same "
        "command to retry them)"
    )
    if pending:
        text += f", {pending} pending"
    if summary.get("stopped_by"):
        text += f". The circuit breaker stopped the run: {summary['stopped_by']}"
    return text + "."


def _status(summary: Mapping[str, Any]) -> str:
    if summary["complete"]:
        return "complete"
    return "incomplete: resume with the same command"


def write_report(
    path: Path,
    summary: dict[str, Any],
    report: ScoreReport | None,
    lines: Sequence[dict[str, Any]],
    title: str,
    errored: Mapping[str, dict[str, Any]] | None = None,
    step_limit: int | None = None,
) -> None:
    """``report.md``; ``report`` is None when nothing is scored (an unscored split, or no
    episode finished). ``step_limit`` (the run's decision-step limit) tells a STOP on the
    last allowed step from one the agent chose earlier."""
    protocol = summary["protocol"]
    parts = [f"# {title}", ""]
    warning = errored_line(summary)
    if warning:
        parts += [f"**{warning}**", ""]
    for llm_warning in summary["warnings"]:  # the fallback share (summary.llm_warnings)
        parts += [f"**Warning: {llm_warning}.**", ""]
    parts += [
        f"Split `{summary['split']}`, {summary['episodes']} of {summary['episodes_selected']} "
        f"episodes finished ({_status(summary)}), protocol `{protocol}` (SR needs "
        f"{'STOP and ' if protocol == 'vlnce' else ''}NE {'<' if protocol == 'vlnce' else '≤'} "
        "3 m).",
        "",
    ]
    if report is not None and summary["metrics"]:
        parts += _scored_sections(summary, report, lines, step_limit)
    elif not summary.get("scored", True):
        parts += [
            "An unscored (leaderboard) split: no metrics; the predictions file is what "
            "the leaderboard scores.",
            "",
        ]
    parts += _llm_section(summary)
    parts += _errored_section(errored or {})
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")


def _scored_sections(
    summary: Mapping[str, Any],
    report: ScoreReport,
    lines: Sequence[dict[str, Any]] = (),
    step_limit: int | None = None,
) -> list[str]:
    protocol = summary["protocol"]
    other = "opennav" if protocol == "vlnce" else "vlnce"
    metrics = summary["metrics"][protocol]
    parts = [
        metrics_table_md(
            [(protocol, metrics), (other, summary["metrics"][other])], first="protocol"
        ),
        "",
        *intervals_md(summary),
        "## Navigation amnesia",
        "",
        amnesia_table_md([(protocol, metrics)], first="protocol"),
        "",
    ]
    parts += [
        "## Episodes",
        "",
        "| episode | SR | NE (m) | SPL (%) | nDTW (%) | SDTW (%) | TL (m) | steps | ended by |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    ended = {str(line["episode_id"]): how_it_ended(line, step_limit) for line in lines}
    for eid, m in report.per_episode.items():
        parts.append(
            f"| {eid} | {m.SR:.0f} | {m.NE:.2f} | {_pct(m.SPL)} | {_pct(m.nDTW)} | "
            f"{_pct(m.SDTW)} | {m.TL:.2f} | {m.steps} | {ended.get(eid, '-')} |"
        )
    return [*parts, ""]


def _llm_section(summary: Mapping[str, Any]) -> list[str]:
    fallbacks = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in summary["fallbacks"].items())
    return ["## LLM use", "", f"{llm_use_md(summary['llm'])} Fallbacks: {fallbacks}.", ""]


def _errored_section(errored: Mapping[str, dict[str, Any]]) -> list[str]:
    if not errored:
        return []
    parts = [
        "## Errored episodes (not scored)",
        "",
        "| episode | error | digest |",
        "|---|---|---|",
    ]
    for eid, line in errored.items():
        error = line["error"]
        message = " ".join(str(error["message"]).split())[:120].replace("|", "\\|")
        parts.append(
            f"| {eid} | {error['type']}: {message} | {error.get('traceback_digest', '')} |"
        )
    return [*parts, ""]


def write_vlnce_stats(out_dir: Path, split: str, report: ScoreReport) -> tuple[Path, Path]:
    """``stats_ep_{split}.json`` (per episode) and ``stats_{split}.json`` (means), with VLN-CE's
    measure names, as its ``eval`` writes them."""
    per_episode = {
        eid: {VLNCE_NAMES[k]: float(getattr(m, k)) for k in VLNCE_NAMES}
        for eid, m in report.per_episode.items()
    }
    means = {VLNCE_NAMES[k]: float(report.metrics[k]) for k in VLNCE_NAMES}
    means["num_episodes"] = report.episodes
    safe = split.replace("/", "_")
    ep_path = out_dir / f"stats_ep_{safe}.json"
    agg_path = out_dir / f"stats_{safe}.json"
    ep_path.write_text(json.dumps(per_episode, indent=2), encoding="utf-8")
    agg_path.write_text(json.dumps(means, indent=2), encoding="utf-8")
    return ep_path, agg_path
