"""The evaluation runner: parallel, resumable, and it records every prompt and answer.

Layout of ``--out DIR``::

    config.yaml        the resolved configuration (resuming compares against it)
    episodes.jsonl     one line per finished episode (see ``results.py``)
    run.log            warnings and per-episode tracebacks
    summary.json       aggregate metrics under both protocols, amnesia, LLM use, errors
    report.md          the paper-style table and the per-episode list
    stats_*.json       VLN-CE-style files, so existing scripts read the results
    plots/             a top-down map per episode

Every episode gets its own seed (from the run seed and its id), so an episode's result does
not depend on which worker ran it or what ran before: a run killed and resumed ends with the
same results as one that was never interrupted.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import time
import zlib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import yaml

from himemvln.core import Episode, TrajectoryRecord
from himemvln.errors import ConfigError
from himemvln.eval.config import EvalConfig, config_differences, dump_config
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.episode_loop import EpisodeOutcome, run_episode
from himemvln.eval.results import ResultWriter, read_result_lines

log = logging.getLogger(__name__)


def episode_seed(run_seed: int, episode_id: str) -> int:
    """Deterministic per-episode seed, independent of order and worker."""
    return (run_seed * 1_000_003 + zlib.crc32(episode_id.encode())) % (2**31)


def outcome_to_line(outcome: EpisodeOutcome, episode: Episode, seed: int) -> dict[str, Any]:
    """The JSON line of a finished (or failed) episode.

    A failed episode still gets a trajectory — what it walked before the failure, or just its
    start — so it counts as a failure in every metric instead of vanishing from the means.
    """
    record = outcome.record or TrajectoryRecord(
        episode_id=episode.episode_id,
        positions=(episode.start_position,),
        geodesic_distances=(episode.geodesic_distance,),
        stopped=False,
        collisions=0,
        steps=0,
        decision_indices=(0,),
    )
    line = record.to_json()
    line.update(
        {
            "seed": seed,
            "wall_s": round(outcome.wall_s, 4),
            "error": outcome.error,
            "log": outcome.log,
        }
    )
    return line


# --- worker process state -------------------------------------------------------------------
# Built once per process by the initializer: building the encoder and the simulator costs
# seconds, an episode costs less.

_WORKER: dict[str, Any] = {}


def _init_worker(
    config_data: dict[str, Any],
    dataset: EvalDataset,
    torch_threads: int,
    blas_threads: int | None = None,
) -> None:
    from himemvln.eval.factory import build_agent, build_env

    try:
        import torch

        torch.set_num_threads(torch_threads)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    if blas_threads is not None:
        # W worker processes on W cores: a BLAS pool per process would put 2W spinning
        # threads on W cores (measured: each worker 25 % slower, W=2 only 1.5x W=1).
        from threadpoolctl import threadpool_limits

        _WORKER["blas_limit"] = threadpool_limits(limits=blas_threads)
    config = EvalConfig.model_validate(config_data)
    _WORKER["env"] = build_env(config, dataset)
    _WORKER["agent"] = build_agent(config)
    _WORKER["episodes"] = {e.episode_id: e for e in dataset.episodes}
    _WORKER["seed"] = config.run.seed


def _run_in_worker(episode_id: str) -> dict[str, Any]:
    episode = _WORKER["episodes"][episode_id]
    seed = episode_seed(_WORKER["seed"], episode_id)
    outcome = run_episode(_WORKER["env"], _WORKER["agent"], episode, seed=seed)
    return outcome_to_line(outcome, episode, seed)


# --- the run ----------------------------------------------------------------------------------

ProgressCallback = Callable[[dict[str, Any]], None]


class EvalRunner:
    """Runs the episodes of a dataset that ``out_dir`` does not hold yet."""

    def __init__(self, config: EvalConfig, dataset: EvalDataset, out_dir: Path) -> None:
        self.config = config
        self.dataset = dataset
        self.out_dir = out_dir
        self.results_path = out_dir / "episodes.jsonl"
        self._by_id = {e.episode_id: e for e in dataset.episodes}

    # resuming
    def prepare(self) -> list[dict[str, Any]]:
        """Create the output folder or check that it belongs to this configuration; return the
        lines already finished."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        config_path = self.out_dir / "config.yaml"
        if config_path.exists():
            old = yaml.safe_load(config_path.read_text(encoding="utf-8")) or {}
            try:
                old_cfg = EvalConfig.model_validate(old)
            except Exception as exc:  # noqa: BLE001 - any invalid old config is a refusal
                raise ConfigError(
                    f"{config_path}: cannot read the previous run's configuration ({exc}). "
                    "Use a new --out directory."
                ) from exc
            diffs = config_differences(old_cfg.behaviour_dict(), self.config.behaviour_dict())
            if diffs:
                raise ConfigError(
                    f"{self.out_dir} holds a run with a different configuration; refusing to mix "
                    "results. Differences (previous -> now):\n  "
                    + "\n  ".join(diffs)
                    + "\nUse another --out directory, or the previous settings to resume."
                )
        dump_config(self.config, config_path)
        return read_result_lines(self.results_path)

    def pending(self, finished: Iterable[dict[str, Any]]) -> list[Episode]:
        done = {str(line["episode_id"]) for line in finished}
        episodes = list(self.dataset.episodes)
        if self.config.run.limit is not None:
            episodes = episodes[: self.config.run.limit]
        return [e for e in episodes if e.episode_id not in done]

    def selected_ids(self) -> list[str]:
        episodes = list(self.dataset.episodes)
        if self.config.run.limit is not None:
            episodes = episodes[: self.config.run.limit]
        return [e.episode_id for e in episodes]

    def run(self, on_result: ProgressCallback | None = None) -> list[dict[str, Any]]:
        """Run what is pending; return every line of the run (old and new)."""
        finished = self.prepare()
        todo = self.pending(finished)
        lines = list(finished)
        if not todo:
            return lines
        _setup_file_log(self.out_dir / "run.log")
        workers = min(self.config.run.workers, len(todo))
        with ResultWriter(self.results_path) as writer:
            for line in self._execute(todo, workers):
                line["metrics"] = self.line_metrics(line)
                writer.write(line)
                lines.append(line)
                if line.get("error"):
                    log.error(
                        "episode %s failed: %s\n%s",
                        line["episode_id"],
                        line["error"]["message"],
                        line["error"]["traceback"],
                    )
                if on_result is not None:
                    on_result(line)
        return lines

    def line_metrics(self, line: dict[str, Any]) -> dict[str, dict[str, float | None]]:
        """The episode's metrics under both protocols (stored in its line for readers)."""
        from himemvln.eval.metrics import episode_metrics
        from himemvln.eval.trajectories import record_from_json

        record = record_from_json(line)
        episode = self._by_id[record.episode_id]
        gt = self.dataset.gt[record.episode_id].locations
        out: dict[str, dict[str, float | None]] = {}
        for protocol in ("vlnce", "opennav"):
            values = episode_metrics(record, episode, gt, protocol).as_dict()
            out[protocol] = {k: (None if v != v else v) for k, v in values.items()}  # NaN->null
        return out

    def _execute(self, todo: list[Episode], workers: int) -> Iterable[dict[str, Any]]:
        config_data = self.config.to_dict()
        # One torch thread per worker: W processes on W cores, and the encoder's numbers do
        # not depend on how many threads ran it.
        if workers <= 1:
            _init_worker(config_data, self.dataset, torch_threads=1)
            for episode in todo:
                yield _run_in_worker(episode.episode_id)
            return
        context = multiprocessing.get_context("spawn")  # no forked torch/embree thread state
        with cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(config_data, self.dataset, 1, 1),
        ) as pool:
            futures = [pool.submit(_run_in_worker, e.episode_id) for e in todo]
            for future in cf.as_completed(futures):
                yield future.result()


def _setup_file_log(path: Path) -> None:
    root = logging.getLogger("himemvln")
    for handler in root.handlers:
        if isinstance(handler, logging.FileHandler) and Path(handler.baseFilename) == path:
            return
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setLevel(logging.INFO)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root.addHandler(handler)
    if root.level == logging.NOTSET or root.level > logging.INFO:
        root.setLevel(logging.INFO)


def wall_clock() -> float:
    return time.perf_counter()


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))
