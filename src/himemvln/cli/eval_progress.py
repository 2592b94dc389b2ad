"""The eval command's terminal output: a progress bar with the running SR and SPL, then the
paper's table."""

from __future__ import annotations

import sys
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


class EvalProgress:
    def __init__(self, *, enabled: bool = True) -> None:
        self.console = Console(stderr=True)
        self.out = Console()
        self.enabled = enabled
        # A bar on a terminal; in a log (CI, nohup) one line per episode instead.
        self.bar = enabled and (sys.stderr.isatty() or _forced())
        self._progress: Progress | None = None
        self._task: Any = None
        self._protocol = "vlnce"
        self._sr: list[float] = []
        self._spl: list[float] = []
        self._errors = 0
        self._nodes: Any = None  # the Ray executor's episodes per node

    def __enter__(self) -> EvalProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()

    def start(self, runner: Any, finished: list[dict[str, Any]], pending: list[Any]) -> None:
        self._protocol = runner.config.run.protocol
        self._nodes = getattr(runner.executor, "node_counts", None)
        total = len(runner.selected_ids())
        done = total - len(pending)
        if done:
            retried = sum(1 for e in pending if e.episode_id in runner.errored_before)
            self.console.print(
                f"resuming {runner.out_dir}: {len(finished)} of {total} episodes already "
                f"finished"
                + (f"; retrying {retried} errored" if retried else "")
                + (
                    f"; {done - len(finished)} errored kept (--no-retry-errors)"
                    if done > len(finished)
                    else ""
                ),
                soft_wrap=True,
            )
        for line in finished:
            self._account(line)
        if not self.bar or not pending:
            return
        self._progress = Progress(
            TextColumn("[bold]eval[/bold]"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[stats]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=self.console,
        )
        self._progress.start()
        self._task = self._progress.add_task(
            "eval", total=total, completed=done, stats=self._stats()
        )

    def _account(self, line: dict[str, Any]) -> None:
        metrics = (line.get("metrics") or {}).get(self._protocol) or {}
        if "SR" in metrics:
            self._sr.append(float(metrics["SR"]))
            self._spl.append(float(metrics["SPL"]))
        self._errors += int(bool(line.get("error")))

    def _stats(self) -> str:
        if not self._sr:
            return "SR -  SPL -"
        n = len(self._sr)
        text = f"SR {100 * sum(self._sr) / n:5.1f}%  SPL {100 * sum(self._spl) / n:5.1f}%"
        text += f"  errors {self._errors}" if self._errors else ""
        if self._nodes:
            text += "  nodes " + " ".join(f"{host}:{c}" for host, c in sorted(self._nodes.items()))
        return text

    def update(self, line: dict[str, Any]) -> None:
        self._account(line)
        if self._progress is not None:
            self._progress.update(self._task, advance=1, stats=self._stats())
        elif self.enabled:
            ended = "errored" if line.get("error") else "done"
            self.console.print(f"episode {line['episode_id']} {ended}: running {self._stats()}")

    def print_result(self, outcome: Any) -> None:
        from himemvln.eval.report import errored_line
        from himemvln.eval.trajectories import score_tables

        summary = outcome.summary
        if outcome.report is not None:
            main, amnesia = score_tables(
                outcome.report,
                title=f"{summary['split']}: {summary['episodes']} episodes, "
                f"protocol {summary['protocol']}",
            )
            self.out.print(main)
            self.out.print(amnesia)
        elif not summary["scored"]:
            self.out.print(
                f"{summary['split']}: {summary['episodes']} of "
                f"{summary['episodes_selected']} episodes finished (an unscored "
                "split: no metrics)"
            )
        if outcome.predictions is not None:
            self.out.print(f"leaderboard predictions: {outcome.predictions}", soft_wrap=True)
        errored = errored_line(summary)
        if errored:
            self.out.print(
                f"[bold red]{errored}[/bold red] See {outcome.out_dir}/run.log",
                highlight=False,
                soft_wrap=True,
            )
        for warning in summary["warnings"]:  # after the table, where the eye lands
            self.out.print(f"[bold yellow]warning:[/bold yellow] {warning}", highlight=False)
        self.out.print(
            f"results in {outcome.out_dir}/ (report.md, summary.json, episodes.jsonl, plots/); "
            f"{outcome.new_episodes} new episode(s) in {outcome.wall_s:.1f} s"
        )


def _forced() -> bool:
    import os

    return os.environ.get("HIMEMVLN_PROGRESS") == "1"
