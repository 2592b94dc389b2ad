"""``evaluate``: run (or resume) an evaluation and write every output of ``--out DIR``."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from himemvln.eval.config import EvalConfig
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.factory import resolve_dataset
from himemvln.eval.plots import house_outline, plot_episode
from himemvln.eval.report import write_report, write_vlnce_stats
from himemvln.eval.runner import EvalRunner, ProgressCallback
from himemvln.eval.summary import build_summary, score_lines
from himemvln.eval.trajectories import ScoreReport

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalOutcome:
    out_dir: Path
    summary: dict[str, Any]
    report: ScoreReport
    new_episodes: int
    wall_s: float


def evaluate(
    config: EvalConfig,
    out_dir: Path,
    *,
    dataset: EvalDataset | None = None,
    on_result: ProgressCallback | None = None,
    on_start: Any = None,
    plots: bool = True,
) -> EvalOutcome:
    """Run the pending episodes of ``config`` into ``out_dir`` and (re)write its outputs."""
    start = time.perf_counter()
    dataset = dataset or resolve_dataset(config.run, config.env.scenes_dir)
    runner = EvalRunner(config, dataset, out_dir)
    finished = runner.prepare()
    pending = runner.pending(finished)
    if on_start is not None:
        on_start(runner, finished, pending)
    lines = runner.run(on_result=on_result)
    selected = set(runner.selected_ids())
    lines = [line for line in lines if str(line["episode_id"]) in selected]
    summary = build_summary(
        lines,
        dataset,
        protocol=config.run.protocol,
        fingerprint=config.fingerprint(),
        selected=len(selected),
    )
    wall = time.perf_counter() - start
    summary["timing"]["invocation_wall_s"] = wall
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    report = score_lines(lines, dataset, config.run.protocol)
    title = (
        f"HiMemVLN on {dataset.name} — navigator {config.navigator.kind}"
        + ("" if config.localer.enabled else ", no Localer")
        + ("" if config.globaler.enabled else ", no Globaler")
    )
    write_report(out_dir / "report.md", summary, report, lines, title)
    write_vlnce_stats(out_dir, dataset.name, report)
    if plots:
        write_episode_plots(out_dir / "plots", lines, dataset, config, report)
    return EvalOutcome(out_dir, summary, report, len(pending), wall)


def write_episode_plots(
    plot_dir: Path,
    lines: list[dict[str, Any]],
    dataset: EvalDataset,
    config: EvalConfig,
    report: ScoreReport,
) -> None:
    """One top-down map per episode; existing maps are kept (a resumed run adds the new)."""
    by_id = {e.episode_id: e for e in dataset.episodes}
    provider = None
    if config.env.kind == "house" and dataset.scenes_dir is not None:
        from himemvln.envs.house.env import house_id_of, house_spec_provider

        provider = house_spec_provider(dataset.scenes_dir)
    for line in lines:
        eid = str(line["episode_id"])
        path = plot_dir / f"episode_{eid}.png"
        if path.exists():
            continue
        episode = by_id[eid]
        outline = None
        if provider is not None:
            try:
                outline = house_outline(provider(house_id_of(episode.scene_id)))
            except Exception as exc:  # noqa: BLE001 - a map without walls beats no map
                log.warning("episode %s: no house outline (%s)", eid, exc)
        metrics = report.per_episode[eid].as_dict() if eid in report.per_episode else None
        plot_episode(path, line, episode, dataset.gt.get(eid), outline, metrics)
