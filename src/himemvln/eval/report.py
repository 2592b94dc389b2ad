"""The human- and script-readable outputs of a run: ``report.md`` and VLN-CE ``stats_*.json``."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from himemvln.eval.trajectories import ScoreReport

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


def metrics_table_md(rows: Sequence[tuple[str, Mapping[str, float | None]]]) -> str:
    """The paper's table as Markdown: one row per (name, metrics)."""
    out = [
        "| run | TL (m) | NE (m) | nDTW (%) | OSR (%) | SR (%) | SPL (%) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, m in rows:
        out.append(
            f"| {name} | {_num(m['TL'])} | {_num(m['NE'])} | {_pct(m['nDTW'])} | "
            f"{_pct(m['OSR'])} | {_pct(m['SR'])} | {_pct(m['SPL'])} |"
        )
    return "\n".join(out)


def amnesia_table_md(rows: Sequence[tuple[str, Mapping[str, float | None]]]) -> str:
    out = [
        "| run | revisit rate (%) | loops / episode | reversal rate (%) |",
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
    get = llm.get
    return (
        f"{get('calls', 0)} calls ({get('calls_per_step', 0.0):.2f} per decision step, plus "
        f"{get('schema_calls', 0)} schema calls; {get('failed_calls', 0)} failed), "
        f"{get('attempts', 0)} HTTP attempts ({get('failed_attempts', 0)} failed), "
        f"{get('repair_attempts', 0)} repair calls ({get('repair_successes', 0)} repaired), "
        f"{get('format_fallbacks', 0)} response-format fallbacks; "
        f"{get('prompt_tokens_per_step', 0.0):.0f} prompt and "
        f"{get('completion_tokens_per_step', 0.0):.0f} completion tokens per step, "
        f"{1000 * get('latency_per_step_s', 0.0):.0f} ms latency per step."
    )


def write_report(
    path: Path,
    summary: dict[str, Any],
    report: ScoreReport,
    lines: Sequence[dict[str, Any]],
    title: str,
) -> None:
    protocol = summary["protocol"]
    metrics = summary["metrics"][protocol]
    other = "opennav" if protocol == "vlnce" else "vlnce"
    llm = summary["llm"]
    errors = {str(line["episode_id"]): line["error"] for line in lines if line.get("error")}
    parts = [
        f"# {title}",
        "",
        *[f"**Warning: {w}.**\n" for w in summary["warnings"]],
        f"Split `{summary['split']}`, {summary['episodes']} episodes "
        f"({'complete' if summary['complete'] else 'incomplete: resume with the same command'}), "
        f"protocol `{protocol}` (SR needs {'STOP and ' if protocol == 'vlnce' else ''}"
        f"NE {'<' if protocol == 'vlnce' else '≤'} 3 m).",
        "",
        metrics_table_md([(protocol, metrics), (other, summary["metrics"][other])]),
        "",
        "## Navigation amnesia",
        "",
        amnesia_table_md([(protocol, metrics)]),
        "",
        "## LLM use",
        "",
        llm_use_md(llm) + " Fallbacks: "
        + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in summary["fallbacks"].items())
        + f". Errors: {summary['errors']['count']}.",
        "",
        "## Episodes",
        "",
        "| episode | SR | NE (m) | SPL (%) | nDTW (%) | TL (m) | steps | note |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for eid, m in report.per_episode.items():
        note = ""
        if eid in errors:
            note = f"error: {errors[eid]['type']}: {errors[eid]['message'][:80]}"
        parts.append(
            f"| {eid} | {m.SR:.0f} | {m.NE:.2f} | {_pct(m.SPL)} | {_pct(m.nDTW)} | {m.TL:.2f} | "
            f"{m.steps} | {note} |"
        )
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")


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
