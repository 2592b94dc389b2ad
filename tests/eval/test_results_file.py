"""``episodes.jsonl`` writes: each append is durable, and a failed one leaves nothing behind."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from himemvln.eval.results import ResultWriter, append_durably, read_result_lines


def test_lines_are_compact_and_numpy_values_become_json(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    with ResultWriter(path) as writer:
        writer.write({"episode_id": "1", "similarity": np.float32(0.5), "pos": np.zeros(2)})
        writer.write({"episode_id": "2", "room": "café"})
    text = path.read_text(encoding="utf-8")
    assert text.splitlines()[0] == '{"episode_id":"1","similarity":0.5,"pos":[0.0,0.0]}'
    assert "caf\\u00e9" in text  # compact lines escape non-ASCII
    assert [line["episode_id"] for line in read_result_lines(path)] == ["1", "2"]


def test_an_append_that_fails_to_reach_the_disk_is_cut_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "log.jsonl"
    append_durably(path, [{"event": "start"}], compact=False)
    before = path.read_bytes()

    def no_disk(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", no_disk)
    with pytest.raises(OSError, match="No space"):
        append_durably(path, [{"event": "step", "step": 0}, {"event": "end"}], compact=False)
    assert path.read_bytes() == before
    assert json.loads(before) == {"event": "start"}


def test_a_torn_last_line_is_removed_before_appending(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    path.write_text('{"episode_id":"1"}\n{"episode_id":"2","pos', encoding="utf-8")
    with ResultWriter(path) as writer:
        writer.write({"episode_id": "3"})
    assert [line["episode_id"] for line in read_result_lines(path)] == ["1", "3"]
