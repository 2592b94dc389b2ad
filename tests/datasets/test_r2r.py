"""R2R-CE episode and ground-truth files: the real shared files, round trips, validation."""

from __future__ import annotations

import copy
import gzip
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from himemvln.core.types import Episode, GroundTruthPath
from himemvln.datasets.r2r import (
    EpisodeFile,
    dataset_statistics,
    is_scored,
    load_episode_file,
    load_episodes,
    load_ground_truth,
    save_episode_file,
    save_episodes,
    save_ground_truth,
)
from himemvln.errors import DatasetError


def _read_gz_json(path: Path) -> Any:
    with gzip.open(path, "rt", encoding="utf-8") as f:
        return json.load(f)


def _write_gz_json(path: Path, obj: Any) -> Path:
    path.write_bytes(gzip.compress(json.dumps(obj).encode(), compresslevel=1))  # fast: a test
    return path


@pytest.fixture(scope="session")
def raw_episodes(r2r_episodes_path: Path) -> dict[str, Any]:
    return _read_gz_json(r2r_episodes_path)


@pytest.fixture(scope="session")
def raw_gt(r2r_gt_path: Path) -> dict[str, Any]:
    return _read_gz_json(r2r_gt_path)


@pytest.fixture(scope="session")
def episode_file(r2r_episodes_path: Path) -> EpisodeFile:
    return load_episode_file(r2r_episodes_path)


# --- the real files -------------------------------------------------------------------------


def test_loads_the_real_episode_file(episode_file: EpisodeFile) -> None:
    episodes = episode_file.episodes
    assert len(episodes) == 100
    first = episodes[0]
    assert isinstance(first, Episode)
    assert first.episode_id == "7" and first.id_is_int
    assert first.trajectory_id == 42
    assert first.scene_id == "mp3d/x8F5xyUWy9e/x8F5xyUWy9e.glb"
    assert len(first.start_position) == 3 and len(first.start_rotation) == 4
    assert first.goals[0].radius == 3.0
    assert first.geodesic_distance == pytest.approx(10.452263832092285)
    assert first.info == {"geodesic_distance": first.geodesic_distance}
    assert first.instruction.text.startswith("Go straight past the pool.")
    # this file has the BERT form: 80 ids, [CLS] = 101 first
    assert all(len(e.instruction.tokens) == 80 for e in episodes)
    assert first.instruction.tokens[0] == 101
    assert first.reference_path[0] == first.start_position
    assert first.reference_path[-1] == first.goal_position
    assert all(4 <= len(e.reference_path) <= 7 for e in episodes)
    vocab = episode_file.instruction_vocab
    assert vocab is not None and vocab["num_vocab"] == 30522
    assert load_episodes(episode_file.path or "") == list(episodes)


def test_loads_the_real_ground_truth(
    r2r_gt_path: Path, episode_file: EpisodeFile, raw_gt: dict[str, Any]
) -> None:
    gt = load_ground_truth(r2r_gt_path, episodes=episode_file.episodes)
    assert len(gt) == 100
    assert set(gt) == {e.episode_id for e in episode_file.episodes}
    path = gt["7"]
    assert isinstance(path, GroundTruthPath)
    assert path.episode_id == "7"
    assert len(path.locations) == path.forward_steps + 1
    assert path.actions[-1] == 0  # ends with STOP
    assert path.locations[0] == episode_file.by_id()["7"].start_position
    assert list(path.actions) == raw_gt["7"]["actions"]


def test_statistics_of_the_real_file(episode_file: EpisodeFile, r2r_gt_path: Path) -> None:
    gt = load_ground_truth(r2r_gt_path)
    stats = dataset_statistics(episode_file.episodes, gt)
    assert stats.episodes == 100
    assert stats.scenes == 10
    assert f"{stats.geodesic_distance.mean:.2f}" == "8.99"  # type: ignore[union-attr]
    assert stats.geodesic_distance.min > 0  # type: ignore[union-attr]
    assert stats.trajectories == len({e.trajectory_id for e in episode_file.episodes})
    assert stats.reference_path_nodes.min == 4 and stats.reference_path_nodes.max == 7  # type: ignore[union-attr]
    assert stats.token_lengths == {80: 100}
    assert stats.token_form() == "80 BERT ids"
    assert stats.gt_episodes == 100 and stats.gt_coverage == 1.0
    assert sum(stats.episodes_per_scene.values()) == 100
    data = stats.to_json()
    json.dumps(data, allow_nan=False)
    assert data["scenes"] == 10 and data["gt_coverage"] == 1.0


def test_statistics_without_gt_and_of_no_episodes() -> None:
    stats = dataset_statistics([])
    assert stats.episodes == 0 and stats.geodesic_distance is None
    assert stats.gt_coverage is None
    assert stats.to_json()["geodesic_distance"] is None


def test_partial_gt_coverage(episode_file: EpisodeFile, r2r_gt_path: Path) -> None:
    gt = load_ground_truth(r2r_gt_path)
    half = dict(list(gt.items())[:50])
    assert dataset_statistics(episode_file.episodes, half).gt_coverage == 0.5


# --- round trips ----------------------------------------------------------------------------


def test_round_trip_of_the_real_files(
    tmp_path: Path,
    episode_file: EpisodeFile,
    r2r_episodes_path: Path,
    r2r_gt_path: Path,
    raw_episodes: dict[str, Any],
    raw_gt: dict[str, Any],
) -> None:
    out = tmp_path / "copy.json.gz"
    save_episode_file(out, episode_file)
    again = load_episode_file(out)
    assert again == episode_file
    assert _read_gz_json(out) == raw_episodes
    # same key order and numbers as read: the JSON text itself comes back
    with gzip.open(out, "rb") as a, gzip.open(r2r_episodes_path, "rb") as b:
        assert a.read() == b.read()

    gt = load_ground_truth(r2r_gt_path)
    gt_out = tmp_path / "copy_gt.json.gz"
    save_ground_truth(gt_out, gt)
    assert load_ground_truth(gt_out) == gt
    assert _read_gz_json(gt_out) == raw_gt
    with gzip.open(gt_out, "rb") as a, gzip.open(r2r_gt_path, "rb") as b:
        assert a.read() == b.read()


def test_plain_json_and_save_episodes(tmp_path: Path, episode_file: EpisodeFile) -> None:
    out = tmp_path / "plain.json"
    save_episodes(out, episode_file.episodes[:3], instruction_vocab={"num_vocab": 30522})
    assert not out.read_bytes().startswith(b"\x1f\x8b")
    again = load_episode_file(out)
    assert again.episodes == episode_file.episodes[:3]
    assert again.instruction_vocab == {"num_vocab": 30522}
    save_episodes(tmp_path / "novocab.json.gz", episode_file.episodes[:2])
    assert load_episode_file(tmp_path / "novocab.json.gz").extras == {}


def test_writing_is_deterministic(tmp_path: Path, episode_file: EpisodeFile) -> None:
    a, b = tmp_path / "a.json.gz", tmp_path / "b.json.gz"
    save_episodes(a, episode_file.episodes[:5])
    save_episodes(b, episode_file.episodes[:5])
    assert a.read_bytes() == b.read_bytes()


def _vocab_form_file() -> dict[str, Any]:
    """A file in the other token form: string ids, 200 R2R-vocabulary ids, extra fields."""
    tokens = [5, 17, 3] + [0] * 197
    return {
        "episodes": [
            {
                "episode_id": "a-1",
                "trajectory_id": "t9",
                "scene_id": "house/0001.json",
                "start_position": [0.0, 0.0, 0.0],
                "start_rotation": [0, 0, 0, 1],
                "info": {"geodesic_distance": 4, "house_seed": 11},
                "goals": [{"position": [4.0, 0.0, 0.0], "radius": 3.0}],
                "instruction": {
                    "instruction_text": "walk to the sofa",
                    "instruction_tokens": tokens,
                    "language": "en",
                },
                "reference_path": [[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]],
                "difficulty": "easy",
            },
            {
                "episode_id": 12,
                "trajectory_id": 3,
                "scene_id": "house/0001.json",
                "start_position": [1.0, 0.0, 1.0],
                "start_rotation": [0.0, 0.7071067811865476, 0.0, 0.7071067811865476],
                "info": {"geodesic_distance": 2.5},
                "goals": [{"position": [1.0, 0.0, 3.5], "radius": 3.0}],
                "instruction": {"instruction_text": "go on", "instruction_tokens": tokens},
                "reference_path": [[1.0, 0.0, 1.0], [1.0, 0.0, 3.5]],
            },
        ],
        "instruction_vocab": {"word_list": ["<PAD>", "<UNK>"], "num_vocab": 2504},
        "generator": {"version": 1},
    }


def test_vocab_token_form_string_ids_and_unknown_fields(tmp_path: Path) -> None:
    raw = _vocab_form_file()
    src = tmp_path / "house.json"
    src.write_text(json.dumps(raw))
    ef = load_episode_file(src)
    a, b = ef.episodes
    assert a.episode_id == "a-1" and not a.id_is_int
    assert b.episode_id == "12" and b.id_is_int
    assert a.trajectory_id == "t9"
    assert len(a.instruction.tokens) == 200
    assert a.extra == {"difficulty": "easy"}
    assert a.info == {"geodesic_distance": 4, "house_seed": 11}
    assert a.instruction.extra == {"language": "en"}
    assert ef.extras["generator"] == {"version": 1}
    assert dataset_statistics(ef.episodes).token_form() == "200 R2R vocabulary ids"

    out = tmp_path / "house_copy.json.gz"
    save_episode_file(out, ef)
    assert _read_gz_json(out) == raw
    assert load_episode_file(out) == ef


def test_gt_of_a_subset_and_missing_episode(
    tmp_path: Path, raw_gt: dict[str, Any], episode_file: EpisodeFile
) -> None:
    gt_path = _write_gz_json(tmp_path / "sub_gt.json.gz", {k: raw_gt[k] for k in list(raw_gt)[:10]})
    # a gt file may cover more than the episodes asked for
    gt = load_ground_truth(gt_path, episodes=episode_file.episodes[:10])
    assert len(gt) == 10
    missing = episode_file.episodes[10]
    with pytest.raises(DatasetError) as err:
        load_ground_truth(gt_path, episodes=episode_file.episodes[:11])
    msg = str(err.value)
    assert str(gt_path) in msg
    assert f"episode {missing.episode_id}" in msg
    assert "'locations'" in msg and "missing" in msg and "expected" in msg


# --- validation on corrupted copies ---------------------------------------------------------


def _del(key: str) -> Callable[[dict[str, Any]], None]:
    def edit(ep: dict[str, Any]) -> None:
        del ep[key]

    return edit


def _set(value: Any, *keys: str | int) -> Callable[[dict[str, Any]], None]:
    def edit(ep: dict[str, Any]) -> None:
        obj: Any = ep
        for k in keys[:-1]:
            obj = obj[k]
        obj[keys[-1]] = value

    return edit


def _del_nested(*keys: str | int) -> Callable[[dict[str, Any]], None]:
    def edit(ep: dict[str, Any]) -> None:
        obj: Any = ep
        for k in keys[:-1]:
            obj = obj[k]
        del obj[keys[-1]]

    return edit


EPISODE_CORRUPTIONS = [
    # (name, edit of episode #3, field named in the message, words the message must hold)
    ("missing scene", _del("scene_id"), "scene_id", ["missing"]),
    ("missing reference path", _del("reference_path"), "reference_path", ["missing"]),
    ("missing geodesic", _del_nested("info", "geodesic_distance"), "info.geodesic_distance",
     ["missing"]),
    ("missing tokens", _del_nested("instruction", "instruction_tokens"),
     "instruction.instruction_tokens", ["missing"]),
    ("missing instruction", _del("instruction"), "instruction", ["missing"]),
    ("short position", _set([1.0, 2.0], "start_position"), "start_position",
     ["3 finite numbers", "got a list of 2"]),
    ("long position", _set([1.0, 2.0, 3.0, 4.0], "goals", 0, "position"), "goals[0].position",
     ["3 finite numbers", "got a list of 4"]),
    ("text in position", _set("x", "start_position", 1), "start_position[1]",
     ["finite number", "'x'"]),
    ("no radius", _del_nested("goals", 0, "radius"), "goals[0].radius",
     ["missing", "radius"]),
    ("null radius", _set(None, "goals", 0, "radius"), "goals[0].radius", ["got null"]),
    ("no goals", _set([], "goals"), "goals", ["non-empty list"]),
    ("bad rotation", _set([0.0, 0.0, 0.0], "start_rotation"), "start_rotation",
     ["4 finite numbers"]),
    ("not a unit quaternion", _set([0.0, 2.0, 0.0, 0.0], "start_rotation"), "start_rotation",
     ["unit quaternion"]),
    ("negative geodesic", _set(-1.0, "info", "geodesic_distance"), "info.geodesic_distance",
     [">= 0"]),
    ("bad token", _set("go", "instruction", "instruction_tokens", 2),
     "instruction.instruction_tokens[2]", ["token id"]),
    ("token beyond the vocabulary", _set(40000, "instruction", "instruction_tokens", 2),
     "instruction.instruction_tokens[2]", ["30522"]),
    ("reference node", _set([0.0, 1.0], "reference_path", 2), "reference_path[2]",
     ["3 finite numbers"]),
    ("unknown goal key", _set(1, "goals", 0, "floor"), "goals[0].floor", ["unknown key"]),
    ("bool trajectory id", _set(True, "trajectory_id"), "trajectory_id", ["integer"]),
]  # fmt: skip


@pytest.mark.parametrize(
    ("edit", "field", "words"),
    [pytest.param(e, f, w, id=name) for name, e, f, w in EPISODE_CORRUPTIONS],
)
def test_corrupted_episode_raises_one_error_naming_file_episode_field(
    tmp_path: Path,
    raw_episodes: dict[str, Any],
    edit: Callable[[dict[str, Any]], None],
    field: str,
    words: list[str],
) -> None:
    data = dict(raw_episodes)  # the vocabulary is shared, only the episodes are copied
    data["episodes"] = copy.deepcopy(raw_episodes["episodes"])
    victim = data["episodes"][3]
    edit(victim)
    path = _write_gz_json(tmp_path / "corrupt.json.gz", data)
    with pytest.raises(DatasetError) as err:
        load_episodes(path)
    msg = str(err.value)
    assert str(path) in msg
    assert f"episode {victim['episode_id']}" in msg
    assert f"field {field!r}" in msg
    assert "expected" in msg
    for word in words:
        assert word in msg


def test_missing_episode_id_names_the_position(
    tmp_path: Path, raw_episodes: dict[str, Any]
) -> None:
    data = {"episodes": copy.deepcopy(raw_episodes["episodes"][:5])}
    del data["episodes"][2]["episode_id"]
    path = _write_gz_json(tmp_path / "noid.json.gz", data)
    with pytest.raises(DatasetError, match=r"episode #2 .*field 'episode_id': missing; expected"):
        load_episodes(path)


def test_duplicate_episode_id(tmp_path: Path, raw_episodes: dict[str, Any]) -> None:
    eps = copy.deepcopy(raw_episodes["episodes"][:3])
    eps[2]["episode_id"] = eps[0]["episode_id"]
    path = _write_gz_json(tmp_path / "dup.json.gz", {"episodes": eps})
    with pytest.raises(DatasetError, match=r"episode 7: field 'episode_id': duplicate"):
        load_episodes(path)


def test_top_level_without_episodes(tmp_path: Path) -> None:
    path = tmp_path / "x.json"
    path.write_text(json.dumps({"instruction_vocab": {}}))
    with pytest.raises(DatasetError, match=r"field 'episodes': missing"):
        load_episodes(path)
    path.write_text("[1, 2]")
    with pytest.raises(DatasetError, match=r"expected an R2R-CE episode file"):
        load_episodes(path)


def test_truncated_gzip(tmp_path: Path, r2r_episodes_path: Path) -> None:
    data = r2r_episodes_path.read_bytes()
    path = tmp_path / "truncated.json.gz"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError) as err:
        load_episodes(path)
    msg = str(err.value)
    assert str(path) in msg and "truncated or corrupt" in msg and "expected" in msg


def test_corrupt_gzip_body(tmp_path: Path, r2r_gt_path: Path) -> None:
    data = bytearray(r2r_gt_path.read_bytes())
    data[100:140] = bytes(40)
    path = tmp_path / "corrupt_gt.json.gz"
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="unreadable gzip"):
        load_ground_truth(path)


def test_gz_name_without_gzip_content(tmp_path: Path) -> None:
    path = tmp_path / "plain.json.gz"
    path.write_text('{"episodes": []}')
    with pytest.raises(DatasetError, match="not a gzip file"):
        load_episodes(path)


def test_not_json(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{"episodes": [{"episode_id": 1,,]}')
    with pytest.raises(DatasetError) as err:
        load_episodes(path)
    assert f"{path}:1:" in str(err.value) and "not valid JSON" in str(err.value)
    gz = tmp_path / "broken.json.gz"
    gz.write_bytes(gzip.compress(b"this is not json"))
    with pytest.raises(DatasetError, match="not valid JSON"):
        load_episodes(gz)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no such file"):
        load_episodes(tmp_path / "nope.json.gz")
    with pytest.raises(DatasetError, match="no such file"):
        load_ground_truth(tmp_path / "nope_gt.json.gz")


GT_CORRUPTIONS = [
    ("one location too many", lambda e: e["locations"].append(e["locations"][-1]), "locations",
     ["forward_steps + 1"]),
    ("one location too few", lambda e: e["locations"].pop(), "locations", ["forward_steps + 1"]),
    ("no forward_steps", lambda e: e.pop("forward_steps"), "forward_steps", ["missing"]),
    ("no locations", lambda e: e.pop("locations"), "locations", ["missing"]),
    ("no actions", lambda e: e.pop("actions"), "actions", ["missing"]),
    ("bad action", lambda e: e["actions"].__setitem__(0, 7), "actions[0]", ["0 STOP"]),
    ("short location", lambda e: e["locations"].__setitem__(2, [0.0, 1.0]), "locations[2]",
     ["3 finite numbers"]),
]  # fmt: skip


@pytest.mark.parametrize(
    ("edit", "field", "words"),
    [pytest.param(e, f, w, id=name) for name, e, f, w in GT_CORRUPTIONS],
)
def test_corrupted_gt_raises_one_error_naming_file_episode_field(
    tmp_path: Path,
    raw_gt: dict[str, Any],
    edit: Callable[[dict[str, Any]], Any],
    field: str,
    words: list[str],
) -> None:
    data = copy.deepcopy(raw_gt)
    key = list(data)[5]
    edit(data[key])
    path = _write_gz_json(tmp_path / "corrupt_gt.json.gz", data)
    with pytest.raises(DatasetError) as err:
        load_ground_truth(path)
    msg = str(err.value)
    assert str(path) in msg
    assert f"episode {key}" in msg
    assert f"field {field!r}" in msg
    assert "expected" in msg
    for word in words:
        assert word in msg


def test_saving_refuses_what_loading_would(
    tmp_path: Path, episode_file: EpisodeFile, r2r_gt_path: Path
) -> None:
    from dataclasses import replace

    bad = replace(episode_file.episodes[0], start_position=(0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(DatasetError, match="start_position"):
        save_episodes(tmp_path / "bad.json.gz", [bad])
    assert not (tmp_path / "bad.json.gz").exists()
    gt = load_ground_truth(r2r_gt_path)
    broken = {"7": replace(gt["7"], forward_steps=gt["7"].forward_steps + 1)}
    with pytest.raises(DatasetError, match="forward_steps"):
        save_ground_truth(tmp_path / "bad_gt.json.gz", broken)


# --------------------------------------------------------------------------------------------
# Unscored (leaderboard) splits: no info, goals or reference_path


def test_the_real_test_split_loads_as_unscored(r2r_dir: Path, tmp_path: Path) -> None:
    path = r2r_dir / "test.json.gz"
    loaded = load_episode_file(path)
    assert len(loaded.episodes) == 3408
    assert not any(is_scored(e) for e in loaded.episodes)
    first = loaded.episodes[0]
    assert first.episode_id == "1" and first.instruction.text.startswith("Go down the staircase")
    stats = dataset_statistics(loaded.episodes)
    assert not stats.scored and stats.geodesic_distance is None
    # a round trip writes none of the three keys back, and the same JSON otherwise
    out = tmp_path / "test.json.gz"
    save_episode_file(out, loaded)
    assert _read_gz_json(out) == _read_gz_json(path)


@pytest.mark.parametrize("kept", ["info", "goals", "reference_path"])
def test_an_episode_with_only_some_scoring_keys_is_refused(
    tmp_path: Path, raw_episodes: dict[str, Any], kept: str
) -> None:
    data = dict(raw_episodes)
    data["episodes"] = copy.deepcopy(raw_episodes["episodes"][:3])
    victim = data["episodes"][1]
    for key in ("info", "goals", "reference_path"):
        if key != kept:
            del victim[key]
    path = _write_gz_json(tmp_path / "partial.json.gz", data)
    with pytest.raises(DatasetError) as err:
        load_episodes(path)
    msg = str(err.value)
    assert f"episode {victim['episode_id']}" in msg and "missing" in msg
    assert "unscored leaderboard split" in msg


def test_a_file_mixing_scored_and_unscored_episodes_is_refused(
    tmp_path: Path, raw_episodes: dict[str, Any]
) -> None:
    data = dict(raw_episodes)
    data["episodes"] = copy.deepcopy(raw_episodes["episodes"][:3])
    for key in ("info", "goals", "reference_path"):
        del data["episodes"][2][key]
    path = _write_gz_json(tmp_path / "mixed.json.gz", data)
    with pytest.raises(DatasetError, match="expected one kind per file") as err:
        load_episodes(path)
    assert f"episode {data['episodes'][2]['episode_id']}" in str(err.value)
