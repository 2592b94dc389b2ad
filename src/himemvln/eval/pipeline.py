"""``evaluate``: run (or resume) an evaluation and write every output of ``--out DIR``."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from himemvln.errors import ConfigError
from himemvln.eval.config import EvalConfig
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.factory import resolve_dataset
from himemvln.eval.plots import house_outline, image_outline, plot_episode
from himemvln.eval.predictions import write_predictions
from himemvln.eval.provenance import build_provenance
from himemvln.eval.report import step_limit, write_report, write_vlnce_stats
from himemvln.eval.runner import EvalRunner, Executor, ProgressCallback
from himemvln.eval.summary import build_summary, score_lines
from himemvln.eval.trajectories import ScoreReport

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalOutcome:
    """What an ``evaluate`` call left in ``out_dir``. ``report`` is None when nothing is
    scored (an unscored leaderboard split, or no episode finished yet)."""

    out_dir: Path
    summary: dict[str, Any]
    report: ScoreReport | None
    new_episodes: int
    wall_s: float
    stopped_by: str | None = None  # the circuit breaker's reason, when it stopped the run
    predictions: Path | None = None  # the leaderboard file of an unscored split

    @property
    def complete(self) -> bool:
        return bool(self.summary["complete"])


PREDICTIONS_FILE = "predictions.json"


def evaluate(
    config: EvalConfig,
    out_dir: Path,
    *,
    dataset: EvalDataset | None = None,
    on_result: ProgressCallback | None = None,
    on_start: Any = None,
    plots: bool = True,
    video: bool = False,
) -> EvalOutcome:
    """Run the pending episodes of ``config`` into ``out_dir`` and (re)write its outputs.

    Start-up (dataset, LLM negotiation, provenance) happens before the folder is touched, so
    a failed start leaves nothing behind that would refuse the fixed command.
    """
    start = time.perf_counter()
    if video:
        _check_video(config)
    dataset = dataset or resolve_dataset(config.run, config.env.scenes_dir)
    _check_endpoints(config)
    config, negotiation = _negotiate(config)
    model_id = negotiation.model_id if negotiation is not None else None
    provenance = build_provenance(config, dataset, model_id)
    runner = EvalRunner(config, dataset, out_dir, provenance, executor=_executor(config, dataset))
    state = runner.prepare()
    todo = runner.pending(state)
    if on_start is not None:
        on_start(runner, list(state.finished.values()), todo)
    state = runner.run(state, todo, on_result=on_result)
    selected = runner.selected_ids()
    state = state.select(selected)
    lines = [state.finished[eid] for eid in selected if eid in state.finished]
    stopped_by = runner.tripped.reason if runner.tripped is not None else None
    summary = build_summary(
        lines,
        dataset,
        protocol=config.run.protocol,
        fingerprint=config.fingerprint(),
        selected=len(selected),
        errored=state.errored,
        stopped_by=stopped_by,
    )
    if negotiation is not None:
        summary["llm"]["negotiated"] = negotiation.to_json()
    wall = time.perf_counter() - start
    summary["timing"]["invocation_wall_s"] = wall
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    report = score_lines(lines, dataset, config.run.protocol) if summary["metrics"] else None
    title = (
        f"HiMemVLN on {dataset.name} — navigator {config.navigator.kind}"
        + ("" if config.localer.enabled else ", no Localer")
        + ("" if config.globaler.enabled else ", no Globaler")
    )
    write_report(
        out_dir / "report.md",
        summary,
        report,
        lines,
        title,
        errored=state.errored,
        step_limit=step_limit(config),
    )
    predictions = None
    if report is not None:
        write_vlnce_stats(out_dir, dataset.name, report)
        if plots:
            write_episode_plots(out_dir / "plots", lines, dataset, config, report)
    if video:  # one MP4 per finished episode (eval/video.py), scored or not
        from himemvln.eval.viewer.site import write_run_videos

        write_run_videos(out_dir, lines, dataset, config)
    elif not summary["scored"] and summary["complete"]:
        predictions = write_predictions(out_dir / PREDICTIONS_FILE, lines, dataset.episodes)
    return EvalOutcome(out_dir, summary, report, runner.ran, wall, stopped_by, predictions)


def _check_endpoints(config: EvalConfig) -> None:
    from himemvln.eval.llm_start import endpoints

    if config.navigator.kind != "llm" or config.executor.kind == "ray":
        return
    if len(endpoints(config.navigator)) > 1:
        raise ConfigError(
            "navigator.url: several endpoints need --executor ray, which pins each worker "
            "to one; with --executor local give one --llm-url"
        )


def _executor(config: EvalConfig, dataset: EvalDataset) -> Executor | None:
    """The executor of ``executor.kind`` (None: the runner's own local processes)."""
    if config.executor.kind == "local":
        return None
    from himemvln.eval.executors.ray_actors import RayExecutor

    return RayExecutor(config, dataset)


def _check_video(config: EvalConfig) -> None:
    """--video fails before any episode runs, not after: the encoder and the images."""
    from himemvln.eval.video import ffmpeg_module

    ffmpeg_module()
    if config.run.step_images == 0:
        raise ConfigError(
            "--video needs the per-step images: run.step_images is 0; leave it at its default "
            "(64) or set it to the px per view you want"
        )


def _negotiate(config: EvalConfig) -> tuple[EvalConfig, Any]:
    """Ask the LLM server once what it can do, before any worker starts (issue 15's
    ``llm_start``); workers get the pinned result and do not probe again."""
    if config.navigator.kind != "llm":
        return config, None
    from himemvln.eval.llm_start import negotiate_run, with_negotiation

    negotiation = negotiate_run(config)
    if negotiation is None:
        return config, None
    return with_negotiation(config, negotiation), negotiation


def _mesh_map_env(config: EvalConfig, dataset: EvalDataset) -> Any:
    """A MeshEnv that only loads scenes (their floor maps) for the plots of a mesh run."""
    if config.env.kind != "mesh":
        return None
    from himemvln.envs.mesh import MeshEnv, MeshEnvConfig

    where = config.env.scenes_dir or dataset.scenes_dir
    if where is None or not Path(where).exists():
        return None
    cfg = MeshEnvConfig(rgb_size=16, depth_size=16, semantic=False, up_axis=config.env.up_axis)
    return MeshEnv(where, cfg)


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
    mesh_env = _mesh_map_env(config, dataset)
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
        if mesh_env is not None:
            from himemvln.envs.mesh.topdown import episode_floor_map

            try:
                outline = image_outline(*episode_floor_map(mesh_env, episode))
            except Exception as exc:  # noqa: BLE001 - a map without a floor beats no map
                log.warning("episode %s: no floor map (%s)", eid, exc)
        metrics = report.per_episode[eid].as_dict() if eid in report.per_episode else None
        plot_episode(path, line, episode, dataset.gt.get(eid), outline, metrics)
    if mesh_env is not None:
        mesh_env.close()
