"""The Ray executor: workers are Ray actors, the driver stays the only writer of the run.

Each actor builds its environment and agent once (models loaded once per actor) and takes
episodes one at a time from the driver, through the same functions as a local worker process
(:mod:`.worker`), so an episode's line is the same wherever it ran.

Faults: an actor that dies mid-episode is replaced and its episode retried up to
``executor.max_retries`` times, then yielded as a ``WorkerDied`` error line. With several LLM
endpoints each actor is pinned to one (:mod:`.endpoints`); an episode that errored because its
endpoint went down is retried on another (within the same retry budget), and the actor is
re-pinned. A killed driver leaves nothing half-written: the rerun resumes from episodes.jsonl.
"""

from __future__ import annotations

import collections
import importlib.util
import logging
import socket
from collections.abc import Generator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from himemvln.core import Episode
from himemvln.errors import ConfigError
from himemvln.eval.config import CwpWaypointSettings, EvalConfig, OpenClipSettings
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.executors.endpoints import EndpointPool
from himemvln.eval.executors.worker import (
    episode_seed,
    guarded_init,
    guarded_run,
    init_worker,
    raise_start_error,
    run_in_worker,
    worker_died_line,
)
from himemvln.eval.llm_start import endpoints
from himemvln.eval.results import is_error_line

log = logging.getLogger(__name__)

# Two episodes queued per actor: the next one starts while the driver handles the last line
# (bench executor: one in flight leaves each actor idle for the driver's round trip).
EPISODES_IN_FLIGHT_PER_WORKER = 2
INSTALL_HINT = "--executor ray needs Ray: pip install -e '.[ray]' (on every node)"


class EpisodeWorker:
    """A Ray actor's body: one environment and agent, episodes one at a time."""

    def __init__(
        self,
        config_data: dict[str, Any],
        dataset: EvalDataset,
        required: list[str],
        threads: int,
    ) -> None:
        self.node = socket.gethostname()
        self.start_error: dict[str, Any] | None = None
        missing = [path for path in required if not Path(path).exists()]
        if missing:
            self.start_error = {
                "type": "ConfigError",
                "ours": True,
                "traceback": "",
                "message": (
                    f"node {self.node}: {', '.join(missing)} does not exist there. Every Ray "
                    "node needs the scenes, the data and the checkpoints at the same paths as "
                    "the driver (copy or mount them; docs/cluster.md)"
                ),
            }
            return
        guarded_init(init_worker, config_data, dataset, threads, threads)

    def run(self, episode_id: str) -> tuple[str, dict[str, Any]]:
        if self.start_error is not None:
            return self.node, {"start_error": self.start_error}
        return self.node, guarded_run(run_in_worker, episode_id)


def required_paths(config: EvalConfig, dataset: EvalDataset) -> list[str]:
    """The paths an actor reads: scenes, checkpoints, the Localer's space, and the
    configured extras (the episodes themselves travel from the driver)."""
    candidates = [
        str(dataset.scenes_dir) if dataset.scenes_dir is not None else None,
        config.env.scenes_dir,
        config.env.options().get("scene_dataset_config"),
        config.waypoints.checkpoint if isinstance(config.waypoints, CwpWaypointSettings) else None,
        config.encoder.checkpoint if isinstance(config.encoder, OpenClipSettings) else None,
        config.localer.feature_space if config.localer.feature_space != "none" else None,
        *config.executor.required_paths,
    ]
    paths = [str(Path(p).expanduser().resolve()) for p in candidates if p]
    return list(dict.fromkeys(paths))


@dataclass
class _Slot:
    actor: Any
    endpoint: str | None


class RayExecutor:
    """Episodes on Ray actors (``executor.*`` in the config; docs/cluster.md)."""

    def __init__(
        self, config: EvalConfig, dataset: EvalDataset, worker_body: type = EpisodeWorker
    ) -> None:
        self.config = config
        self.dataset = dataset
        self.worker_body = worker_body  # bench executor's stand-in replaces it
        if importlib.util.find_spec("ray") is None:  # before the run folder is touched
            raise ConfigError(INSTALL_HINT)
        self.node_counts: collections.Counter[str] = collections.Counter()
        self.retried: collections.Counter[str] = collections.Counter()
        urls = endpoints(config.navigator)
        self.endpoints = EndpointPool(urls) if urls else None

    def run(self, todo: list[Episode]) -> Generator[dict[str, Any], None, None]:
        try:
            import ray
        except ImportError:
            raise ConfigError(INSTALL_HINT) from None
        started = self._connect(ray)
        slots: list[_Slot] = []
        try:
            yield from self._schedule(ray, todo, slots)
        finally:
            for slot in slots:
                ray.kill(slot.actor, no_restart=True)
            if started:
                ray.shutdown()

    def _connect(self, ray: Any) -> bool:
        """Join or start Ray; True when this run started the connection (and ends it)."""
        if ray.is_initialized():
            return False
        address = self.config.executor.ray_address
        options: dict[str, Any] = {"include_dashboard": False} if address is None else {}
        ray.init(address=address, **options)
        return True

    def worker_count(self, ray: Any, todo: int) -> int:
        ex = self.config.executor
        if ex.workers is not None:
            return min(ex.workers, todo)
        resources = ray.cluster_resources()
        count = int(resources.get("CPU", 1) // ex.cpus_per_worker)
        if ex.gpus_per_worker > 0:
            count = min(count, int(resources.get("GPU", 0) // ex.gpus_per_worker))
        if count < 1:
            raise ConfigError(
                f"the Ray cluster offers {resources.get('CPU', 0)} CPUs and "
                f"{resources.get('GPU', 0)} GPUs: not one worker of executor.cpus_per_worker="
                f"{ex.cpus_per_worker}, executor.gpus_per_worker={ex.gpus_per_worker}"
            )
        return min(count, todo)

    def _new_slot(self, ray: Any, remote_cls: Any, dataset_ref: Any, required: list[str]) -> _Slot:
        ex = self.config.executor
        endpoint = self.endpoints.assign() if self.endpoints is not None else None
        config = self.config
        if endpoint is not None:
            nav = config.navigator.model_copy(update={"url": endpoint})
            config = config.model_copy(update={"navigator": nav})
        threads = max(1, int(ex.cpus_per_worker))
        actor = remote_cls.options(num_cpus=ex.cpus_per_worker, num_gpus=ex.gpus_per_worker).remote(
            config.to_dict(), dataset_ref, required, threads
        )
        return _Slot(actor, endpoint)

    def _replace(self, ray: Any, slot: _Slot, make: Any) -> _Slot:
        ray.kill(slot.actor, no_restart=True)
        if slot.endpoint is not None and self.endpoints is not None:
            self.endpoints.release(slot.endpoint)
        new = make()
        return new

    def _schedule(
        self, ray: Any, todo: list[Episode], slots: list[_Slot]
    ) -> Iterator[dict[str, Any]]:
        from ray.exceptions import ActorUnavailableError, RayActorError

        remote_cls = ray.remote(self.worker_body)
        dataset_ref = ray.put(self.dataset)
        required = required_paths(self.config, self.dataset)

        def make() -> _Slot:
            return self._new_slot(ray, remote_cls, dataset_ref, required)

        slots.extend(make() for _ in range(self.worker_count(ray, len(todo))))
        queue = collections.deque(todo)
        inflight: dict[Any, tuple[int, Any, Episode]] = {}  # ref -> slot, its actor, episode
        busy = [0] * len(slots)
        retired: set[Any] = set()  # actors this driver replaced: their queued episodes requeue
        max_retries = self.config.executor.max_retries
        while queue or inflight:
            for index in sorted(range(len(slots)), key=busy.__getitem__):
                if not queue or busy[index] >= EPISODES_IN_FLIGHT_PER_WORKER:
                    continue
                episode = queue.popleft()
                actor = slots[index].actor
                inflight[actor.run.remote(episode.episode_id)] = (index, actor, episode)
                busy[index] += 1
            ready, _ = ray.wait(list(inflight), num_returns=1)
            index, actor, episode = inflight.pop(ready[0])
            busy[index] -= actor is slots[index].actor
            eid = episode.episode_id
            try:
                node, line = ray.get(ready[0])
            except (RayActorError, ActorUnavailableError) as exc:
                if actor in retired:  # queued on an actor re-pinned away from a dead endpoint
                    queue.appendleft(episode)
                    continue
                retired.add(actor)
                slots[index] = self._replace(ray, slots[index], make)
                busy[index] = 0
                reason = f"Ray actor: {type(exc).__name__}: {str(exc).splitlines()[0]}"
                if self.retried[eid] < max_retries:
                    self.retried[eid] += 1
                    log.warning(
                        "episode %s: its actor died (%s); retry %d of %d on a new actor",
                        eid,
                        reason,
                        self.retried[eid],
                        max_retries,
                    )
                    queue.appendleft(episode)
                    continue
                seed = episode_seed(self.config.run.seed, eid)
                yield worker_died_line(episode, f"{reason}; retried {max_retries} times", seed)
                continue
            if "start_error" in line:
                raise_start_error(line["start_error"])
            endpoint = slots[index].endpoint if actor is slots[index].actor else None
            if self._endpoint_down(line, endpoint):
                retired.add(actor)
                slots[index] = self._replace(ray, slots[index], make)
                busy[index] = 0
                if is_error_line(line) and self.retried[eid] < max_retries:
                    self.retried[eid] += 1
                    log.warning(
                        "episode %s: LLM endpoint %s is down; retry %d of %d on %s",
                        eid,
                        endpoint,
                        self.retried[eid],
                        max_retries,
                        slots[index].endpoint,
                    )
                    queue.appendleft(episode)
                    continue
            self.node_counts[node] += 1
            yield line

    def _endpoint_down(self, line: dict[str, Any], endpoint: str | None) -> bool:
        """True when ``line`` came from an endpoint that is down (or went down under it) and
        another endpoint is left to move to."""
        if self.endpoints is None or endpoint is None:
            return False
        if endpoint not in self.endpoints.dead:
            if not (is_error_line(line) and line["error"]["type"] == "LLMError"):
                return False
            if not self.endpoints.check_dead(endpoint):
                return False
        return bool(self.endpoints.live())
