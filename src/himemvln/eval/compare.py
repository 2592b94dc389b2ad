"""Compare finished runs: the paper's Table 2 / ablation figure from several ``--out`` folders."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from himemvln.errors import ConfigError
from himemvln.eval.paired import PairedRow, load_episode_scores, pair_runs, paired_table_md
from himemvln.eval.report import amnesia_table_md, metrics_table_md


@dataclass(frozen=True)
class RunResult:
    path: Path
    name: str
    summary: dict[str, Any]


def run_name(config: dict[str, Any], path: Path) -> str:
    """A readable label: navigator (model) and which memory parts are off."""
    nav = config.get("navigator", {})
    name = nav.get("kind", "?")
    if name == "llm":
        name = f"llm:{nav.get('model', '?')}"
    localer = config.get("localer", {}).get("enabled", True)
    globaler = config.get("globaler", {}).get("enabled", True)
    memory = {
        (True, True): "full",
        (False, True): "no Localer",
        (True, False): "no Globaler",
        (False, False): "no memory",
    }[(bool(localer), bool(globaler))]
    return f"{path.name} ({name}, {memory})"


def load_run(path: Path) -> RunResult:
    summary_path = path / "summary.json"
    if not summary_path.is_file():
        raise ConfigError(
            f"{summary_path}: missing; expected an eval output folder (run 'himemvln eval "
            f"--out {path}' first, or resume it to write the summary)"
        )
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{summary_path}: not valid JSON ({exc.msg})") from exc
    if not summary.get("metrics"):
        raise ConfigError(
            f"{summary_path}: field 'metrics': null; the run has no scored episode (an unscored "
            "split, or none finished yet): nothing to compare. Finish it with the same "
            "'himemvln eval' command, or leave it out"
        )
    config: dict[str, Any] = {}
    config_path = path / "config.yaml"
    if config_path.is_file():
        config = yaml.safe_load(config_path.read_text(encoding="utf-8")) or {}
    return RunResult(path, run_name(config, path), summary)


def _pct(v: Any) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.2f}"


def _num(v: Any) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"


@dataclass(frozen=True)
class Comparison:
    runs: tuple[RunResult, ...]
    protocols: tuple[str, ...]
    paired: tuple[PairedRow, ...] = ()  # each run against the first, same episodes

    def metrics(self, i: int) -> dict[str, Any]:
        return self.runs[i].summary["metrics"][self.protocols[i]]

    @property
    def rows(self) -> list[tuple[str, ...]]:
        rows: list[tuple[str, ...]] = []
        for i, run in enumerate(self.runs):
            m = self.metrics(i)
            rows.append(
                (
                    run.name,
                    str(run.summary["episodes"]),
                    self.protocols[i],
                    _num(m["TL"]),
                    _num(m["NE"]),
                    _pct(m["nDTW"]),
                    _pct(m["OSR"]),
                    _pct(m["SR"]),
                    _pct(m["SPL"]),
                    _pct(m["revisit_rate"]),
                    _num(m["loop_count"]),
                    _pct(m["reversal_rate"]),
                )
            )
        return rows

    def write(self, path: Path) -> Path:
        from himemvln.eval.plots import plot_metric_bars

        named = [(run.name, self.metrics(i)) for i, run in enumerate(self.runs)]
        chart = path.with_suffix(".png")
        plot_metric_bars(chart, named, ["SR", "SPL", "OSR", "nDTW", "revisit_rate"])
        splits = sorted({run.summary["split"] for run in self.runs})
        text = [
            "# Run comparison",
            "",
            f"Splits: {', '.join(splits)}. Protocols: {', '.join(sorted(set(self.protocols)))}.",
            "",
            metrics_table_md(named),
            "",
            "## Navigation amnesia",
            "",
            amnesia_table_md(named),
            "",
            *([paired_table_md(self.paired), ""] if self.paired else []),
            f"![metrics]({chart.name})",
            "",
        ]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("\n".join(text), encoding="utf-8")
        return chart


def compare_runs(
    runs: list[RunResult], protocol: str | None = None, *, paired: bool = True
) -> Comparison:
    """The runs side by side; with ``paired`` (and two runs or more) also each run's paired
    differences against the first, refused (ConfigError) when their episodes differ."""
    protocols = tuple(protocol or run.summary["protocol"] for run in runs)
    rows: tuple[PairedRow, ...] = ()
    if paired and len(runs) > 1:
        pairs = zip(runs, protocols, strict=True)
        scores = [load_episode_scores(r.path, r.name, p) for r, p in pairs]
        rows = tuple(pair_runs(scores))
    return Comparison(tuple(runs), protocols, rows)
