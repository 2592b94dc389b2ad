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

import json
import logging
from collections.abc import Callable, Generator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import yaml

from himemvln.core import Episode
from himemvln.errors import ConfigError
from himemvln.eval.config import EvalConfig, config_differences, dump_config
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.executors.local import LocalExecutor
from himemvln.eval.executors.worker import episode_seed, outcome_to_line
from himemvln.eval.results import ResultWriter, RunLines, is_error_line, read_result_lines

__all__ = ["EvalDataset", "EvalRunner", "episode_seed", "outcome_to_line"]

log = logging.getLogger(__name__)

PROVENANCE_FILE = "provenance.json"


# --- the run ----------------------------------------------------------------------------------

ProgressCallback = Callable[[dict[str, Any]], None]


class Executor(Protocol):
    """Runs episodes elsewhere (``eval.executors``) and yields their lines as they end; the
    runner stays the only writer. Closing the iterator stops the workers."""

    def run(self, todo: list[Episode]) -> Generator[dict[str, Any], None, None]: ...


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
        self.executor = executor  # None: local processes (executors/local.py)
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
            log.info(
                "%s: no finished episode yet, the folder takes this configuration", self.out_dir
            )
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
        in_a_row = 0
        executor = self.executor or LocalExecutor(
            self.config, self.dataset, self.out_dir, self.config.run.workers
        )
        stream = executor.run(todo)
        try:
            with ResultWriter(self.results_path) as writer:
                for line in stream:
                    eid = str(line["episode_id"])
                    if is_error_line(line):
                        in_a_row += 1
                        errored[eid] = line
                        error = line["error"]
                        log.error(
                            "episode %s errored: %s: %s", eid, error["type"], error["message"]
                        )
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
            return BreakerTrip(
                f"{in_a_row} errored episodes in a row (the last: {cause})", in_a_row
            )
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
