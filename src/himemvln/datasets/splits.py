"""Built-in house splits, generated on first use and cached.

Each split draws its houses from its own range of seeds, so no house is in two splits:
``house-train`` from seed 0, ``house-val`` from 1,000,000 and ``house-test`` from 2,000,000
(a house that cannot give the split's episodes per house is skipped and the next seed taken).
The files live in ``$HIMEMVLN_CACHE/splits/<name>/`` (``~/.cache/himemvln`` by default) next to
a ``stamp.json``; when the generator's stamp (:func:`house_episodes.generator_stamp`, which
follows the source of every module the files depend on) differs, the split is generated
again, so a cached split is always what this code would write.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from himemvln.errors import UnknownNameError

log = logging.getLogger(__name__)

CACHE_ENV = "HIMEMVLN_CACHE"
STAMP_FILE = "stamp.json"


@dataclass(frozen=True)
class SplitDefinition:
    """Which houses and how many episodes a built-in split has."""

    name: str
    first_seed: int
    num_houses: int
    per_house: int
    seed_range: int = 1_000_000
    description: str = ""

    @property
    def num_episodes(self) -> int:
        return self.num_houses * self.per_house

    def seeds(self) -> range:
        return range(self.first_seed, self.first_seed + self.seed_range)


SPLITS: dict[str, SplitDefinition] = {
    d.name: d
    for d in (
        SplitDefinition("house-train", 0, 100, 10, description="1000 episodes, 100 houses"),
        SplitDefinition(
            "house-val",
            1_000_000,
            20,
            5,
            description="100 episodes, 20 houses (the size of Open-Nav's subset)",
        ),
        SplitDefinition("house-test", 2_000_000, 40, 5, description="200 episodes, 40 houses"),
    )
}


@dataclass(frozen=True)
class SplitFiles:
    """Where a split's files are: R2R-CE episodes and gt, and the house specs."""

    episodes_path: Path
    gt_path: Path
    houses_dir: Path


def available_splits() -> tuple[str, ...]:
    return tuple(SPLITS)


def cache_root() -> Path:
    """``$HIMEMVLN_CACHE`` or ``~/.cache/himemvln``."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "himemvln"


def split_definition(name: str) -> SplitDefinition:
    try:
        return SPLITS[name]
    except KeyError:
        raise UnknownNameError("split", name, available_splits()) from None


def _files(directory: Path, name: str) -> SplitFiles:
    return SplitFiles(
        directory / f"{name}.json.gz", directory / f"{name}_gt.json.gz", directory / "houses"
    )


def _is_current(directory: Path, name: str, stamp: str) -> bool:
    files = _files(directory, name)
    if not (files.episodes_path.is_file() and files.gt_path.is_file()):
        return False
    try:
        data = json.loads((directory / STAMP_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("stamp") == stamp


def _progress_generate(definition: SplitDefinition) -> Callable[[Path], None]:
    """A function writing the split into a folder, with a rich progress bar on stderr."""

    def run(directory: Path) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

        from himemvln.datasets.house_episodes import generate_split, write_split

        columns = (
            "[progress.description]{task.description}",
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
        )
        with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
            task = bar.add_task(f"generating {definition.name}", total=definition.num_houses)
            split = generate_split(
                definition.seeds(),
                definition.num_houses,
                definition.per_house,
                progress=lambda n: bar.update(task, completed=n),
            )
        write_split(split, directory, definition.name)

    return run


def resolve_split(
    name: str, *, cache_dir: str | Path | None = None, regenerate: bool = False
) -> SplitFiles:
    """The files of a built-in split, generating them first if missing or stale.

    Unknown names raise :class:`UnknownNameError` listing the built-in splits.
    """
    from himemvln.datasets.house_episodes import generator_stamp

    definition = split_definition(name)
    root = Path(cache_dir) if cache_dir is not None else cache_root()
    directory = root / "splits" / name
    stamp = generator_stamp()
    if not regenerate and _is_current(directory, name, stamp):
        return _files(directory, name)
    log.info("generating split %s into %s (%s)", name, directory, stamp)
    directory.parent.mkdir(parents=True, exist_ok=True)
    # Write beside the cache and move into place, so a crash never leaves a half split.
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=directory.parent))
    try:
        _progress_generate(definition)(tmp)
        stamp_data = {
            "stamp": stamp,
            "split": name,
            "houses": definition.num_houses,
            "per_house": definition.per_house,
            "first_seed": definition.first_seed,
        }
        (tmp / STAMP_FILE).write_text(json.dumps(stamp_data, indent=2) + "\n", encoding="utf-8")
        if directory.exists():
            shutil.rmtree(directory)
        os.replace(tmp, directory)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return _files(directory, name)
