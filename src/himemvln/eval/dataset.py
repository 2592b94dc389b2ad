"""The episodes of a run and where their scenes are: what the factory builds, the runner runs
and the summary scores, in a module of its own so none of them imports another for it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from himemvln.core import Episode, GroundTruthPath


@dataclass(frozen=True)
class EvalDataset:
    """The episodes of a run and where their scenes are."""

    name: str
    episodes: tuple[Episode, ...]
    gt: dict[str, GroundTruthPath]
    episodes_path: Path
    gt_path: Path
    scenes_dir: Path | None
