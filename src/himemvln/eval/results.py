"""``episodes.jsonl``: one line per episode that ended, appended and flushed as each ends.

A *finished* line is the ``TrajectoryRecord`` fields (what ``himemvln score`` reads) plus
``metrics``, ``log`` (decision-step records, memory state), ``seed``, ``wall_s`` and
``"error": null``. An *error* line (the episode ended by an exception: LLM server down, env
crash, a dead worker) has ``"status": "error"``, ``error`` (type, message, traceback and its
digest), ``walked`` (the record of what it walked so far, or null) and no top-level record,
so nothing scores it. A retried episode appends a new line; a finished line wins over any
error line of the same episode. A last line cut off by a kill is dropped and rewritten.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from himemvln.core.jsonable import json_default
from himemvln.errors import TrajectoryError

log = logging.getLogger(__name__)


def read_result_lines(path: Path) -> list[dict[str, Any]]:
    """Every complete line of an ``episodes.jsonl`` (a torn final line is ignored)."""
    if not path.exists():
        return []
    lines = []
    with path.open("r", encoding="utf-8") as handle:
        for number, text in enumerate(handle, start=1):
            if not text.endswith("\n"):
                log.warning("%s:%d: ignoring an incomplete last line (killed run?)", path, number)
                break
            if not text.strip():
                continue
            try:
                lines.append(json.loads(text))
            except json.JSONDecodeError as exc:
                raise TrajectoryError(
                    f"{path}:{number}: not valid JSON ({exc.msg}); the results file is corrupt. "
                    "Move it away to start the run afresh."
                ) from exc
    return lines


def repair_torn_tail(path: Path) -> None:
    """Cut a final line without its newline (a write killed half-way) so appends stay valid."""
    if not path.exists():
        return
    with path.open("rb+") as handle:
        data = handle.read()
        if not data or data.endswith(b"\n"):
            return
        cut = data.rfind(b"\n") + 1
        handle.truncate(cut)
        log.warning("%s: removed an incomplete last line of %d bytes", path, len(data) - cut)


def append_durably(
    path: Path, records: Iterable[Mapping[str, Any]], *, compact: bool = True
) -> None:
    """Append ``records`` as JSON lines in one write, flushed and fsynced before returning.

    On failure the file is cut back to its length before, so it holds all of them or none.
    ``compact`` drops the spaces after separators and escapes non-ASCII (``episodes.jsonl``);
    otherwise the text stays as written (the robot server's episode logs).
    """
    if compact:
        text = "".join(
            json.dumps(r, separators=(",", ":"), default=json_default) + "\n" for r in records
        )
    else:
        text = "".join(
            json.dumps(r, default=json_default, ensure_ascii=False) + "\n" for r in records
        )
    size = path.stat().st_size if path.is_file() else 0
    try:
        with path.open("a", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            if path.is_file() and path.stat().st_size > size:
                os.truncate(path, size)
        raise


class ResultWriter:
    """Appends one JSON line per episode and makes it durable before returning."""

    def __init__(self, path: Path) -> None:
        repair_torn_tail(path)
        self.path = path

    def write(self, line: dict[str, Any]) -> None:
        append_durably(self.path, [line])

    def close(self) -> None:
        """Nothing stays open between lines (each write opens, fsyncs and closes)."""

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_error_line(line: dict[str, Any]) -> bool:
    """An episode that ended by an exception (not scored), in this format or the old one."""
    return line.get("status") == "error" or bool(line.get("error"))


@dataclass(frozen=True)
class RunLines:
    """The episodes of a results file by state: ``finished`` (scored) and ``errored`` (the
    latest error line of an episode that has no finished line)."""

    finished: dict[str, dict[str, Any]]
    errored: dict[str, dict[str, Any]]

    @classmethod
    def of(cls, lines: Iterable[dict[str, Any]]) -> RunLines:
        finished: dict[str, dict[str, Any]] = {}
        errored: dict[str, dict[str, Any]] = {}
        for line in lines:
            eid = str(line["episode_id"])
            if is_error_line(line):
                errored[eid] = line
            else:
                finished.setdefault(eid, line)
        return cls(finished, {k: v for k, v in errored.items() if k not in finished})

    def select(self, ids: Iterable[str]) -> RunLines:
        wanted = set(ids)
        return RunLines(
            {k: v for k, v in self.finished.items() if k in wanted},
            {k: v for k, v in self.errored.items() if k in wanted},
        )
