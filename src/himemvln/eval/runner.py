"""The evaluation runner: parallel, resumable, and it records every prompt and answer.

Layout of ``--out DIR``::

    config.yaml        the resolved configuration (resuming compares against it)
    provenance.json    package version, content hashes of the data files, the LLM's model id
    episodes.jsonl     one line per episode that ended: finished or errored (``results.py``)
    run.log            warnings and per-episode tracebacks
    summary.json       aggregate metrics under both protocols, amnesia, LLM use, errors
    report.md          the paper-style table and the per-episode list
    stats_*.json       VLN-CE-style files, so existing scripts read the results
    plots/             a top-down map per episode
    frames/            what the agent saw at each decision step (eval/step_images.py)
    videos/            with --video: one MP4 per episode (eval/video.py)

Every episode gets its own seed (from the run seed and its id), so an episode's result does
not depend on which worker ran it or what ran before: a run killed and resumed ends with the
same results as one that was never interrupted.

An episode ended by an exception (the LLM server down, the simulator crashing, a worker
killed) is an error line, not a result: it is not scored, a rerun retries it, and
``run.max_consecutive_errors`` of them in a row (or one exception marked ``fatal``, such as
a refused API key) stop the run with the rest left pending (the circuit breaker).
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import json
import logging
import multiprocessing
import traceback
import zlib
from collections.abc import Callable, Iterator
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import yaml

from himemvln.core import Episode
from himemvln.errors import ConfigError, HiMemVLNError
from himemvln.eval.config import EvalConfig, config_differences, dump_config
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.episode_loop import EpisodeOutcome, run_episode
from himemvln.eval.results import ResultWriter, RunLines, is_error_line, read_result_lines

__all__ = ["EvalDataset", "EvalRunner", "episode_seed", "outcome_to_line"]

log = logging.getLogger(__name__)

PROVENANCE_FILE = "provenance.json"


def episode_seed(run_seed: int, episode_id: str) -> int:
    """Deterministic per-episode seed, independent of order and worker."""
    return (run_seed * 1_000_003 + zlib.crc32(episode_id.encode())) % (2**31)


def outcome_to_line(outcome: EpisodeOutcome, episode: Episode, seed: int) -> dict[str, Any]:
    """The JSON line of an episode that ended: its record (finished), or an error line.

    An error line has no top-level record, so no reader scores it; what the episode walked
    before the exception is kept under ``walked``.
    """
    log = outcome.log.to_json() if outcome.log is not None else {}
    common = {"seed": seed, "wall_s": round(outcome.wall_s, 4), "log": log}
    if outcome.record is None:
        walked = outcome.walked.to_json() if outcome.walked is not None else None
        return {"episode_id": episode.episode_id, "status": "error", "error": outcome.error,
                "walked": walked, **common}  # fmt: skip
    line = outcome.record.to_json()
    if not episode.goals:  # an unscored (leaderboard) episode: no goal to measure from
        line["geodesic_distances"] = None
    line.update(common)
    line["error"] = None
    return line


def _worker_died_line(episode: Episode, exc: BaseException, seed: int) -> dict[str, Any]:
    message = (
        f"the worker process running episode {episode.episode_id} died ({exc}); it was killed "
        "(out of memory?) or crashed in native code"
    )
    error = {"type": "WorkerDied", "message": message, "fatal": False,
             "traceback_digest": "worker-died", "traceback": ""}  # fmt: skip
    return {"episode_id": episode.episode_id, "status": "error", "error": error, "walked": None,
            "seed": seed, "wall_s": 0.0, "log": {}}  # fmt: skip


# --- worker process state -------------------------------------------------------------------
# Built once per process by the initializer: building the encoder and the simulator costs
# seconds, an episode costs less.

_WORKER: dict[str, Any] = {}


def _init_worker(
    config_data: dict[str, Any],
    dataset: EvalDataset,
    torch_threads: int,
    blas_threads: int | None = None,
    out_dir: str | None = None,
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
    _WORKER["observer"] = None
    if out_dir is not None and config.run.step_images > 0:
        from himemvln.eval.step_images import StepImageRecorder

        _WORKER["observer"] = StepImageRecorder(Path(out_dir), config.run.step_images)


def _init_pool_worker(*args: Any) -> None:
    """The pool's initializer: a start-up error is kept and handed to the driver with the
    first episode, so it is reported once, as ``--workers 1`` reports it (an exception in
    the initializer would print a traceback per worker and break the pool)."""
    try:
        _init_worker(*args)
    except Exception as exc:  # noqa: BLE001 - re-raised in the driver
        _WORKER["start_error"] = {
            "type": type(exc).__name__,
            "message": str(exc),
            "ours": isinstance(exc, HiMemVLNError),
            "traceback": traceback.format_exc(),
        }


def _run_in_worker(episode_id: str) -> dict[str, Any]:
    if "start_error" in _WORKER:
        return {"start_error": _WORKER["start_error"]}
    episode = _WORKER["episodes"][episode_id]
    seed = episode_seed(_WORKER["seed"], episode_id)
    outcome = run_episode(_WORKER["env"], _WORKER["agent"], episode, seed=seed,
                          observer=_WORKER.get("observer"))  # fmt: skip
    return outcome_to_line(outcome, episode, seed)


def _raise_start_error(error: dict[str, Any]) -> None:
    if error["ours"]:
        raise HiMemVLNError(error["message"])
    raise RuntimeError(f"a worker process failed to start:\n{error['traceback']}")


# --- the run ----------------------------------------------------------------------------------

ProgressCallback = Callable[[dict[str, Any]], None]


class Executor(Protocol):
    """Runs episodes elsewhere (``eval.executors``) and yields their lines as they end; the
    runner stays the only writer. Closing the iterator stops the workers."""

    def run(self, todo: list[Episode]) -> Iterator[dict[str, Any]]: ...


@dataclass(frozen=True)
class BreakerTrip:
    """Why the circuit breaker stopped a run (one line for the terminal and the summary)."""

    reason: str
    errors_in_a_row: int


class EvalRunner:
    """Runs the episodes of a dataset that ``out_dir`` does not hold yet."""

    def __init__(
        self,
        config: EvalConfig,
        dataset: EvalDataset,
        out_dir: Path,
        provenance: dict[str, Any] | None = None,
        executor: Executor | None = None,
    ) -> None:
        self.config = config
        self.executor = executor  # None: this module's local processes
        self.dataset = dataset
        self.out_dir = out_dir
        self.provenance = provenance
        self.results_path = out_dir / "episodes.jsonl"
        self.tripped: BreakerTrip | None = None
        self.ran = 0  # episodes that ended in this invocation (finished or errored)
        self.errored_before: set[str] = set()  # errored episodes the folder held at start
        self._by_id = {e.episode_id: e for e in dataset.episodes}

    # resuming
    def prepare(self) -> RunLines:
        """Create the output folder or check that it belongs to this configuration and
        provenance; return its episodes. A folder without a finished episode takes the new
        configuration (a failed start must not block its fix)."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        state = RunLines.of(read_result_lines(self.results_path))
        self.errored_before = set(state.errored)
        config_path = self.out_dir / "config.yaml"
        if state.finished:
            diffs = self._config_differences(config_path) + self._provenance_differences()
            if diffs:
                raise ConfigError(
                    f"{self.out_dir} holds a run with a different configuration; refusing to mix "
                    "results. Differences (previous -> now):\n  "
                    + "\n  ".join(diffs)
                    + "\nUse another --out directory, or the previous settings to resume."
                )
        elif config_path.exists():
            log.info("%s: no finished episode yet, the folder takes this configuration",
                     self.out_dir)  # fmt: skip
        dump_config(self.config, config_path)
        if self.provenance is not None:
            (self.out_dir / PROVENANCE_FILE).write_text(
                json.dumps(self.provenance, indent=2) + "\n", encoding="utf-8"
            )
        return state

    def _config_differences(self, config_path: Path) -> list[str]:
        if not config_path.exists():
            return [f"config.yaml: missing -> {config_path}"]
        old = yaml.safe_load(config_path.read_text(encoding="utf-8")) or {}
        try:
            old_cfg = EvalConfig.model_validate(old)
        except Exception as exc:  # noqa: BLE001 - any invalid old config is a refusal
            raise ConfigError(
                f"{config_path}: cannot read the previous run's configuration ({exc}). "
                "Use a new --out directory."
            ) from exc
        return config_differences(old_cfg.behaviour_dict(), self.config.behaviour_dict())

    def _provenance_differences(self) -> list[str]:
        from himemvln.eval.provenance import provenance_differences

        if self.provenance is None:
            return []
        path = self.out_dir / PROVENANCE_FILE
        if not path.exists():
            return [f"{PROVENANCE_FILE}: missing (a run from before provenance was recorded)"]
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(
                f"{path}: unreadable ({exc}); it records what the finished episodes ran with. "
                "Use a new --out directory."
            ) from None
        return provenance_differences(old, self.provenance)

    def selected_ids(self) -> list[str]:
        episodes = list(self.dataset.episodes)
        if self.config.run.limit is not None:
            episodes = episodes[: self.config.run.limit]
        return [e.episode_id for e in episodes]

    def pending(self, state: RunLines) -> list[Episode]:
        """The selected episodes to run: not finished, and not errored unless retried."""
        skip = set(state.finished)
        if not self.config.run.retry_errors:
            skip |= set(state.errored)
        return [self._by_id[eid] for eid in self.selected_ids() if eid not in skip]

    def run(
        self, state: RunLines, todo: list[Episode], on_result: ProgressCallback | None = None
    ) -> RunLines:
        """Run ``todo`` (until the circuit breaker trips); return the folder's new state."""
        finished, errored = dict(state.finished), dict(state.errored)
        if not todo:
            return state
        _setup_file_log(self.out_dir / "run.log")
        workers = min(self.config.run.workers, len(todo))
        in_a_row = 0
        stream = self.executor.run(todo) if self.executor else self._execute(todo, workers)
        try:
            with ResultWriter(self.results_path) as writer:
                for line in stream:
                    eid = str(line["episode_id"])
                    if is_error_line(line):
                        in_a_row += 1
                        errored[eid] = line
                        error = line["error"]
                        log.error("episode %s errored: %s: %s", eid, error["type"],
                                  error["message"])  # fmt: skip
                        # the traceback goes to run.log only (INFO): one line on the terminal
                        log.info("episode %s traceback:\n%s", eid, error["traceback"])
                    else:
                        in_a_row = 0
                        line["metrics"] = self.line_metrics(line)
                        finished[eid] = line
                        errored.pop(eid, None)
                    writer.write(line)
                    self.ran += 1
                    if on_result is not None:
                        on_result(line)
                    self.tripped = self._breaker(line, in_a_row)
                    if self.tripped is not None:
                        log.error("circuit breaker: %s", self.tripped.reason)
                        break
        finally:
            stream.close()
        return RunLines(finished, errored)

    def _breaker(self, line: dict[str, Any], in_a_row: int) -> BreakerTrip | None:
        if not is_error_line(line):
            return None
        error = line["error"]
        cause = f"{error['type']}: {error['message']}"
        if error.get("fatal"):
            return BreakerTrip(f"{cause} (retrying cannot fix this)", in_a_row)
        limit = self.config.run.max_consecutive_errors
        if limit and in_a_row >= limit:
            return BreakerTrip(f"{in_a_row} errored episodes in a row (the last: {cause})",
                               in_a_row)  # fmt: skip
        return None

    def line_metrics(self, line: dict[str, Any]) -> dict[str, dict[str, float | None]] | None:
        """The episode's metrics under both protocols (stored in its line for readers);
        None for an unscored (leaderboard) episode."""
        from himemvln.eval.metrics import episode_metrics
        from himemvln.eval.trajectories import record_from_json

        episode = self._by_id[str(line["episode_id"])]
        if not episode.goals:
            return None
        record = record_from_json(line)
        gt = self.dataset.gt[record.episode_id].locations
        out: dict[str, dict[str, float | None]] = {}
        for protocol in ("vlnce", "opennav"):
            values = episode_metrics(record, episode, gt, protocol).as_dict()
            out[protocol] = {k: (None if v != v else v) for k, v in values.items()}  # NaN->null
        return out

    def _execute(self, todo: list[Episode], workers: int) -> Iterator[dict[str, Any]]:
        config_data = self.config.to_dict()
        # One torch thread per worker: W processes on W cores, and the encoder's numbers do
        # not depend on how many threads ran it.
        if workers <= 1:
            _init_worker(config_data, self.dataset, torch_threads=1, out_dir=str(self.out_dir))
            for episode in todo:
                yield _run_in_worker(episode.episode_id)
            return
        queue = collections.deque(todo)
        while queue:  # a new pool after a worker died; its episodes became error lines
            yield from self._pool_pass(queue, workers, config_data)

    def _pool_pass(
        self, queue: collections.deque[Episode], workers: int, config_data: dict[str, Any]
    ) -> Iterator[dict[str, Any]]:
        """Run from ``queue`` with at most ``workers`` episodes in flight (so a breaker trip
        or a dead worker leaves the rest pending, not half-submitted)."""
        context = multiprocessing.get_context("spawn")  # no forked torch/embree thread state
        pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=_init_pool_worker,
            initargs=(config_data, self.dataset, 1, 1, str(self.out_dir)),
        )
        inflight: dict[cf.Future[dict[str, Any]], Episode] = {}
        try:
            while queue or inflight:
                while queue and len(inflight) < workers:
                    episode = queue.popleft()
                    inflight[pool.submit(_run_in_worker, episode.episode_id)] = episode
                done, _ = cf.wait(inflight, return_when=cf.FIRST_COMPLETED)
                for future in done:
                    episode = inflight.pop(future)
                    try:
                        line = future.result()
                    except BrokenProcessPool as exc:
                        lost = [episode, *inflight.values()]
                        inflight.clear()
                        for ep in lost:
                            seed = episode_seed(self.config.run.seed, ep.episode_id)
                            yield _worker_died_line(ep, exc, seed)
                        return
                    if "start_error" in line:
                        _raise_start_error(line["start_error"])
                    yield line
        finally:
            _stop_pool(pool)


def _stop_pool(pool: cf.ProcessPoolExecutor) -> None:
    """Stop now: a broken run must not wait for episodes still in flight (stuck in LLM
    retries, minutes); they stay pending."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=10)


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
