"""What runs an episode wherever it runs: a worker's state (env and agent built once), the
episode's seed and the line it yields. The local processes (:mod:`.local`) and the Ray
actors (:mod:`.ray_actors`) both call these, so an episode's line does not depend on where
it ran.
"""

from __future__ import annotations

import traceback
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from himemvln.core import Episode
from himemvln.errors import HiMemVLNError
from himemvln.eval.config import EvalConfig
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.episode_loop import EpisodeOutcome, run_episode

WorkerInit = Callable[..., None]
WorkerRun = Callable[[str], dict[str, Any]]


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
        return {
            "episode_id": episode.episode_id,
            "status": "error",
            "error": outcome.error,
            "walked": walked,
            **common,
        }
    line = outcome.record.to_json()
    if not episode.goals:  # an unscored (leaderboard) episode: no goal to measure from
        line["geodesic_distances"] = None
    line.update(common)
    line["error"] = None
    return line


def worker_died_line(episode: Episode, cause: BaseException | str, seed: int) -> dict[str, Any]:
    """The error line of an episode whose worker died under it."""
    message = (
        f"the worker process running episode {episode.episode_id} died ({cause}); it was "
        "killed (out of memory?) or crashed in native code"
    )
    error = {
        "type": "WorkerDied",
        "message": message,
        "fatal": False,
        "traceback_digest": "worker-died",
        "traceback": "",
    }
    return {
        "episode_id": episode.episode_id,
        "status": "error",
        "error": error,
        "walked": None,
        "seed": seed,
        "wall_s": 0.0,
        "log": {},
    }


# --- a worker's state ----------------------------------------------------------------------
# Built once per process (or actor): building the encoder and the simulator costs seconds,
# an episode costs less.

_WORKER: dict[str, Any] = {}


def init_worker(
    config_data: dict[str, Any],
    dataset: EvalDataset,
    torch_threads: int,
    blas_threads: int | None = None,
    out_dir: str | None = None,
) -> None:
    """Build this process's env and agent from the run's configuration."""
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


def run_in_worker(episode_id: str) -> dict[str, Any]:
    """Run one episode in this process's env and agent; its line."""
    episode = _WORKER["episodes"][episode_id]
    seed = episode_seed(_WORKER["seed"], episode_id)
    outcome = run_episode(
        _WORKER["env"], _WORKER["agent"], episode, seed=seed, observer=_WORKER.get("observer")
    )
    return outcome_to_line(outcome, episode, seed)


def guarded_init(init: WorkerInit, *args: Any) -> None:
    """``init(*args)`` with a start-up error kept and handed to the driver with the first
    episode (:func:`guarded_run`), so it is reported once, as an in-process run reports it
    (an exception in a pool's initializer prints a traceback per worker and breaks it)."""
    _WORKER.pop("start_error", None)
    try:
        init(*args)
    except Exception as exc:  # noqa: BLE001 - re-raised in the driver
        _WORKER["start_error"] = {
            "type": type(exc).__name__,
            "message": str(exc),
            "ours": isinstance(exc, HiMemVLNError),
            "traceback": traceback.format_exc(),
        }


def guarded_run(run: WorkerRun, episode_id: str) -> dict[str, Any]:
    """``run(episode_id)``, or ``{"start_error": ...}`` when the worker failed to start."""
    if "start_error" in _WORKER:
        return {"start_error": _WORKER["start_error"]}
    return run(episode_id)


def raise_start_error(error: dict[str, Any]) -> None:
    """Raise a worker's start-up error in the driver: ours as itself, others with their
    traceback."""
    if error["ours"]:
        raise HiMemVLNError(error["message"])
    raise RuntimeError(f"a worker process failed to start:\n{error['traceback']}")
