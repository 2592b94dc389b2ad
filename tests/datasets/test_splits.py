"""Built-in house splits: names, seed ranges, generation on first use, the cache stamp."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from himemvln.datasets import house_episodes, splits
from himemvln.datasets.r2r import load_episodes, load_ground_truth
from himemvln.datasets.splits import (
    SPLITS,
    SplitDefinition,
    available_splits,
    cache_root,
    resolve_split,
    split_definition,
)
from himemvln.errors import UnknownNameError


def test_unknown_split_lists_the_built_in_ones() -> None:
    with pytest.raises(UnknownNameError, match="Unknown split 'house-nope'. Available: ") as e:
        resolve_split("house-nope")
    assert set(e.value.available) == {"house-train", "house-val", "house-test"}


def test_definitions() -> None:
    assert available_splits() == ("house-train", "house-val", "house-test")
    val = split_definition("house-val")
    assert (val.num_houses, val.per_house, val.num_episodes) == (20, 5, 100)
    ranges = sorted((d.seeds() for d in SPLITS.values()), key=lambda r: r.start)
    for a, b in zip(ranges[:-1], ranges[1:], strict=True):
        assert a.stop <= b.start  # no house in two splits


def test_cache_root_follows_the_environment(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("HIMEMVLN_CACHE", str(tmp_path))
    assert cache_root() == tmp_path
    monkeypatch.delenv("HIMEMVLN_CACHE")
    assert cache_root() == Path.home() / ".cache" / "himemvln"


def test_generated_on_first_use_cached_then_regenerated_on_a_new_stamp(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    tiny = SplitDefinition("house-val", 1_000_000, 2, 2)
    monkeypatch.setitem(SPLITS, "house-val", tiny)
    monkeypatch.setenv("HIMEMVLN_CACHE", str(tmp_path))
    files = resolve_split("house-val")
    assert files.episodes_path == tmp_path / "splits" / "house-val" / "house-val.json.gz"
    episodes = load_episodes(files.episodes_path)
    assert len(episodes) == 4
    assert len(load_ground_truth(files.gt_path, episodes=episodes)) == 4
    houses = {e.scene_id.removeprefix("house/") for e in episodes}
    assert {p.stem for p in files.houses_dir.glob("*.json")} == houses
    stamp = json.loads((files.episodes_path.parent / "stamp.json").read_text())
    assert stamp["stamp"] == house_episodes.generator_stamp()

    def fail(*args: object, **kwargs: object) -> None:
        raise AssertionError("a current cached split must not be generated again")

    real = house_episodes.generate_split
    monkeypatch.setattr(house_episodes, "generate_split", fail)
    assert resolve_split("house-val") == files  # from the cache
    monkeypatch.setattr(house_episodes, "generate_split", real)
    monkeypatch.setattr(house_episodes, "generator_stamp", lambda: "changed-generator")
    again = resolve_split("house-val")
    stamp = json.loads((again.episodes_path.parent / "stamp.json").read_text())
    assert stamp["stamp"] == "changed-generator"
    assert load_episodes(again.episodes_path) == episodes  # same seeds, same episodes
    assert not [p for p in (tmp_path / "splits").iterdir() if p.name.startswith(".")]


def test_explicit_cache_dir(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(SPLITS, "house-test", SplitDefinition("house-test", 2_000_000, 1, 1))
    files = resolve_split("house-test", cache_dir=tmp_path / "c")
    assert (
        files.gt_path.is_file() and files.gt_path.parent == tmp_path / "c" / "splits" / "house-test"
    )
    assert splits.split_definition("house-test").num_episodes == 1
