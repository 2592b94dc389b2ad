"""The local executor: ``run.workers`` processes on this machine (or the driver's own
process for one worker), each building its env and agent once (:mod:`.worker`)."""

from __future__ import annotations

import collections
import concurrent.futures as cf
import multiprocessing
from collections.abc import Generator, Iterator
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from himemvln.core import Episode
from himemvln.eval.config import EvalConfig
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.executors.worker import (
    WorkerInit,
    WorkerRun,
    episode_seed,
    guarded_init,
    guarded_run,
    init_worker,
    raise_start_error,
    run_in_worker,
    worker_died_line,
)


class LocalExecutor:
    """Episodes in ``workers`` local processes; ``init``/``run`` are the worker functions
    (module-level, for spawned processes; bench executor passes stand-ins)."""

    def __init__(
        self,
        config: EvalConfig,
        dataset: EvalDataset,
        out_dir: Path,
        workers: int,
        init: WorkerInit = init_worker,
        run: WorkerRun = run_in_worker,
    ) -> None:
        self.config = config
        self.dataset = dataset
        self.out_dir = out_dir
        self.workers = workers
        self.init, self.run_episode = init, run

    def run(self, todo: list[Episode]) -> Generator[dict[str, Any], None, None]:
        config_data = self.config.to_dict()
        # One torch thread per worker: W processes on W cores, and the encoder's numbers do
        # not depend on how many threads ran it.
        if min(self.workers, len(todo)) <= 1:
            self.init(config_data, self.dataset, 1, None, str(self.out_dir))
            for episode in todo:
                yield self.run_episode(episode.episode_id)
            return
        queue = collections.deque(todo)
        while queue:  # a new pool after a worker died; its episodes became error lines
            yield from self._pool_pass(queue, min(self.workers, len(todo)), config_data)

    def _pool_pass(
        self, queue: collections.deque[Episode], workers: int, config_data: dict[str, Any]
    ) -> Iterator[dict[str, Any]]:
        """Run from ``queue`` with at most ``workers`` episodes in flight (so a breaker trip
        or a dead worker leaves the rest pending, not half-submitted)."""
        context = multiprocessing.get_context("spawn")  # no forked torch/embree thread state
        pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=guarded_init,
            initargs=(self.init, config_data, self.dataset, 1, 1, str(self.out_dir)),
        )
        inflight: dict[cf.Future[dict[str, Any]], Episode] = {}
        try:
            while queue or inflight:
                while queue and len(inflight) < workers:
                    episode = queue.popleft()
                    future = pool.submit(guarded_run, self.run_episode, episode.episode_id)
                    inflight[future] = episode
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
                            yield worker_died_line(ep, exc, seed)
                        return
                    if "start_error" in line:
                        raise_start_error(line["start_error"])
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
