"""Episodes generated in procedural houses: valid R2R-CE files, true instructions."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from himemvln.core.geometry import heading_from_quaternion, heading_towards, wrap_angle
from himemvln.datasets.house_episodes import (
    FORWARD,
    LEFT,
    RIGHT,
    STOP,
    TURN_STEP,
    EpisodeConfig,
    GeneratedSplit,
    follow_path,
    generate_split,
    gt_length,
    write_split,
)
from himemvln.datasets.instructions import CATEGORY_NAMES, UNK_INDEX, category_names
from himemvln.datasets.r2r import load_episode_file, load_episodes, load_ground_truth
from himemvln.envs.grid import walk
from himemvln.envs.house.navgrid import NavGrid
from himemvln.envs.house.spec import HouseSpec

SEEDS = range(0, 200)


@pytest.fixture(scope="module")
def split() -> GeneratedSplit:
    return generate_split(SEEDS, 3, 3)


@pytest.fixture(scope="module")
def files(split: GeneratedSplit, tmp_path_factory: pytest.TempPathFactory):
    return write_split(split, tmp_path_factory.mktemp("house"), "small")


@pytest.fixture(scope="module")
def grids(split: GeneratedSplit) -> dict[str, NavGrid]:
    return {hid: NavGrid(spec) for hid, spec in split.houses.items()}


def _house(split: GeneratedSplit, scene_id: str) -> HouseSpec:
    assert scene_id.startswith("house/")
    return split.houses[scene_id.removeprefix("house/")]


def _xz(points) -> np.ndarray:
    return np.array([(p[0], p[2]) for p in points], dtype=float)


def _footprint_distance(rect, x: float, z: float) -> float:
    x0, z0, x1, z1 = rect
    return math.hypot(max(x0 - x, 0.0, x - x1), max(z0 - z, 0.0, z - z1))


def _mentioned(text: str) -> set[str]:
    names = sorted(
        ((n, c) for c, ns in CATEGORY_NAMES.items() for n in ns), key=lambda t: -len(t[0])
    )
    found, rest = set(), text.lower()
    for name, cat in names:
        pattern = rf"\b{re.escape(name)}\b"
        if re.search(pattern, rest):
            found.add(cat)
            rest = re.sub(pattern, " ", rest)
    return found


def test_counts_and_files_load_with_the_r2r_loader(split: GeneratedSplit, files) -> None:
    assert len(split.episodes) == 9 and len(split.houses) == 3
    episode_file = load_episode_file(files.episodes_path)
    episodes = list(episode_file.episodes)
    gt = load_ground_truth(files.gt_path, episodes=episodes)
    assert [e.episode_id for e in episodes] == [e.episode_id for e in split.episodes]
    assert episode_file.instruction_vocab is not None
    for ep in episodes:
        house_id = ep.scene_id.removeprefix("house/")
        assert ep.scene_id == f"house/{house_id}"
        spec = HouseSpec.load(files.houses_dir / f"{house_id}.json")
        assert spec == split.houses[house_id]
        assert len(ep.instruction.tokens) == 200
        assert gt[ep.episode_id].forward_steps == len(gt[ep.episode_id].locations) - 1
    assert load_episodes(files.episodes_path) == episodes


def test_gt_path_is_navigable_and_matches_the_geodesic(split: GeneratedSplit, grids) -> None:
    for ep in split.episodes:
        grid = grids[ep.scene_id.removeprefix("house/")]
        gt = split.ground_truth[ep.episode_id]
        locs = _xz(gt.locations)
        assert all(grid.is_navigable(p) for p in locs), ep.episode_id
        steps = np.linalg.norm(np.diff(locs, axis=0), axis=1)
        assert np.allclose(steps, 0.25)  # VLN-CE's: the position after each 0.25 m step
        for a, b in zip(locs[:-1], locs[1:], strict=True):
            assert grid.segment_free(a, b), (ep.episode_id, a, b)
        geo = float(ep.info["geodesic_distance"])
        assert geo == ep.geodesic_distance
        length = gt_length(gt, ep.goal_position)  # the locations, then the last gap (< 0.25 m)
        assert abs(length - geo) <= 0.02 * geo, (length, geo)
        assert 5.0 <= geo <= 20.0
        start, goal = _xz([ep.start_position])[0], _xz([ep.goal_position])[0]
        assert np.allclose(locs[0], start) and math.dist(locs[-1], goal) <= 0.25
        assert grid.geodesic_distance(start, goal) == pytest.approx(geo, rel=1e-6)


def _clear_share(split: GeneratedSplit) -> float:
    """Median over episodes of the share of gt steps keeping 5 cm beyond the agent radius."""
    shares = []
    for ep in split.episodes:
        grid = NavGrid(split.houses[ep.scene_id.removeprefix("house/")])
        locs = _xz(split.ground_truth[ep.episode_id].locations)
        clear = [grid.segment_clearance(a, b) for a, b in zip(locs[:-1], locs[1:], strict=True)]
        shares.append(np.mean(np.array(clear) >= 0.05 - 1e-9))
    return float(np.median(shares))


def test_gt_paths_keep_clear_of_frames_and_furniture(split: GeneratedSplit) -> None:
    # A shortest path grazes every corner at the agent radius; the gt path keeps 5 cm more
    # where the floor allows, so more of the follower's steps have that room to spare (here
    # 0.86 against 0.80; the follower's own 15-degree steps wander a few cm either way).
    grazing = generate_split(SEEDS, 3, 3, cfg=EpisodeConfig(path_margin=0.0))
    assert _clear_share(split) >= _clear_share(grazing) + 0.03
    assert _clear_share(split) >= 0.8


def test_start_and_goal_are_in_different_rooms(split: GeneratedSplit, grids) -> None:
    for ep in split.episodes:
        grid = grids[ep.scene_id.removeprefix("house/")]
        start, goal = grid.room_at(ep.start_position), grid.room_at(ep.goal_position)
        assert start is not None and goal is not None and start != goal


def test_goal_is_next_to_the_target(split: GeneratedSplit, grids) -> None:
    for ep in split.episodes:
        spec = _house(split, ep.scene_id)
        target = next(o for o in spec.objects if o.object_id == ep.info["target"]["object_id"])
        assert ep.info["target"]["category"] == target.category
        gx, _, gz = ep.goal_position
        assert _footprint_distance(target.footprint(), gx, gz) <= 1.5
        grid = grids[spec.house_id]
        assert grid.room_at(ep.goal_position) == target.room_id


def test_reference_path(split: GeneratedSplit) -> None:
    for ep in split.episodes:
        nodes = _xz(ep.reference_path)
        assert 4 <= len(nodes) <= 7
        assert np.allclose(nodes[0], _xz([ep.start_position])[0])
        assert np.allclose(nodes[-1], _xz([ep.goal_position])[0])
        dense = _xz(split.ground_truth[ep.episode_id].locations)
        for node in nodes:  # every node lies on the gt path (within its 0.25 m sampling)
            assert np.min(np.linalg.norm(dense - node, axis=1)) <= 0.2


def test_replaying_the_gt_actions_retraces_the_locations(split: GeneratedSplit, grids) -> None:
    # VLN-CE's convention: the locations are where the actions lead, one per FORWARD; and the
    # walk is collision-free on the grid, so the env (which checks every step) retraces it.
    for ep in split.episodes:
        gt = split.ground_truth[ep.episode_id]
        grid = grids[ep.scene_id.removeprefix("house/")]
        assert gt.actions[-1] == STOP and gt.actions.count(STOP) == 1
        assert gt.actions.count(FORWARD) == gt.forward_steps == len(gt.locations) - 1
        heading = heading_from_quaternion(ep.start_rotation)
        locs = _xz(gt.locations)
        here, visited = locs[0], [locs[0]]
        for a in gt.actions[:-1]:
            if a in (LEFT, RIGHT):
                heading += TURN_STEP if a == LEFT else -TURN_STEP
                continue
            walked = walk(grid, tuple(here), heading, 1, allow_sliding=False)
            assert walked.collisions == 0, (ep.episode_id, len(visited))
            here = np.array(walked.points[-1])
            visited.append(here)
        assert np.allclose(np.array(visited), locs, atol=1e-9)


def test_follower_stops_near_the_end_and_closes_the_loop() -> None:
    # An L-shaped path with a start heading 90 degrees off: the follower turns on the spot,
    # keeps within a few cm of the path (closed loop: the 15-degree steps do not add up) and
    # stops within a step of the end.
    path = np.array([(0.0, 0.0), (0.0, -3.0), (3.0, -3.0)])
    followed = follow_path(path, math.radians(90.0), None)
    assert followed is not None
    locs, actions = followed
    assert actions[-1] == STOP and actions.count(FORWARD) == len(locs) - 1
    assert actions[:6] == [RIGHT] * 6
    assert math.dist(locs[-1], path[-1]) <= 0.16  # one more step would not get nearer
    corner = np.array([0.0, -3.0])
    off = [
        min(abs(x), abs(z + 3.0)) if np.linalg.norm(p - corner) < 3.1 else 9
        for p in locs
        for x, z in [p]
    ]
    assert max(off) < 0.25  # no further from one of the legs than a step
    assert abs(len(locs) - 1 - 24) <= 2  # about 6 m in 0.25 m steps


def test_instruction_names_the_target_and_true_landmarks(split: GeneratedSplit) -> None:
    for ep in split.episodes:
        text = ep.instruction.text.lower()
        target = ep.info["target"]["category"]
        assert any(re.search(rf"\b{re.escape(n)}\b", text) for n in category_names(target)), text
        spec = _house(split, ep.scene_id)
        locs = _xz(split.ground_truth[ep.episode_id].locations)
        gx, _, gz = ep.goal_position
        for cat in _mentioned(text) - {target}:
            near = False
            for obj in (o for o in spec.objects if o.category == cat):
                for x, z in locs:
                    room = spec.room_at(x, z)
                    d = _footprint_distance(obj.footprint(), x, z)
                    if room is not None and room.room_id == obj.room_id and d <= 2.05:
                        near = True
                        break
                if near:
                    break
            assert near, f"episode {ep.episode_id}: {cat!r} is not near the path: {text}"
        assert UNK_INDEX not in ep.instruction.tokens


def _heading_changes(locs: np.ndarray, window: int = 4) -> np.ndarray:
    """Heading change at each location between the metre before and the metre after."""
    out = []
    for i in range(window, len(locs) - window):
        before = heading_towards(*(locs[i] - locs[i - window]))
        after = heading_towards(*(locs[i + window] - locs[i]))
        out.append(wrap_angle(after - before))
    return np.array(out)


def test_named_turns_happen(split: GeneratedSplit) -> None:
    for ep in split.episodes:
        locs = _xz(split.ground_truth[ep.episode_id].locations)
        changes = np.degrees(_heading_changes(locs)) if len(locs) > 9 else np.zeros(1)
        first = heading_towards(*(locs[min(4, len(locs) - 1)] - locs[0]))
        initial = math.degrees(wrap_angle(first - heading_from_quaternion(ep.start_rotation)))
        for turn in ep.info["instruction_facts"]["turns"]:
            if turn == "around":
                assert abs(initial) >= 120, (ep.episode_id, initial)
            elif turn.endswith("left"):
                assert initial >= 30 or changes.max() >= 25, (ep.episode_id, turn)
            elif turn.endswith("right"):
                assert initial <= -30 or changes.min() <= -25, (ep.episode_id, turn)


def test_same_seed_same_files(tmp_path: Path) -> None:
    paths = []
    for name in ("a", "b"):
        split = generate_split(range(5, 50), 1, 2)
        paths.append(write_split(split, tmp_path / name, "s"))
    a, b = paths
    assert a.episodes_path.read_bytes() == b.episodes_path.read_bytes()
    assert a.gt_path.read_bytes() == b.gt_path.read_bytes()
    house_a = sorted(p.name for p in a.houses_dir.iterdir())
    assert house_a == sorted(p.name for p in b.houses_dir.iterdir())
    for name in house_a:
        assert (a.houses_dir / name).read_bytes() == (b.houses_dir / name).read_bytes()
