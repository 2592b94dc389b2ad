"""Revisit scoring against positions, and the calibration walks (no simulator needed)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from himemvln.cli.main import main
from himemvln.memory import LocalerConfig, ThresholdSchedule, ViewWeights
from himemvln.memory.calibration import (
    Walk,
    best_pair_threshold,
    pair_similarities,
    score_walk,
    sweep_constant_threshold,
    true_revisits,
)
from himemvln.memory.calibration_walks import gt_poses, round_robin, wander_poses

D = 12
FRONT = LocalerConfig(view_weights=ViewWeights((0,), (1.0,)))


def place(i: int) -> np.ndarray:
    v = np.zeros((12, D), dtype=np.float32)
    v[:, i] = 1.0
    return v


def walk(places: list[int], xs: list[float]) -> Walk:
    views = np.stack([place(p) for p in places])
    positions = np.array([[x, 0.0] for x in xs])
    return Walk("w", views, positions)


def test_true_revisits_from_positions() -> None:
    pos = np.array([[0.0, 0.0], [2.0, 0.0], [0.3, 0.2], [5.0, 0.0], [2.4, 0.0]])
    assert true_revisits(pos).tolist() == [False, False, True, False, True]


def test_perfect_localer_scores_one() -> None:
    # places 0, 1, 0, 2, 1 at x = 0, 2, 0, 4, 2: revisits at steps 2 and 4
    s = score_walk(walk([0, 1, 0, 2, 1], [0, 2, 0, 4, 2]), FRONT)
    assert (s.tp, s.fp, s.fn, s.true_revisits) == (2, 0, 0, 2)
    assert s.f1 == 1.0


def test_false_revisit_and_missed_revisit_are_counted() -> None:
    # step 2 looks like place 0 but stands 3 m away (fp); step 3 is back at x=2 but looks new (fn)
    s = score_walk(walk([0, 1, 0, 3], [0, 2, 3, 2]), FRONT)
    assert (s.tp, s.fp, s.fn) == (0, 1, 1)
    assert s.precision == 0.0 and s.recall == 0.0 and s.f1 == 0.0


def test_revisit_to_the_wrong_node_is_a_fp_and_a_fn() -> None:
    # step 2 is back at x=0 (true revisit) but looks like the place seen at x=2
    s = score_walk(walk([0, 1, 1], [0, 2, 0]), FRONT)
    assert (s.tp, s.fp, s.fn, s.wrong_node) == (0, 1, 1, 1)


def test_pair_similarities_and_best_threshold() -> None:
    w = walk([0, 1, 0, 2], [0, 1, 0.2, 5])
    same, near, diff = pair_similarities([w], ViewWeights((0,), (1.0,)))
    assert same.tolist() == [1.0]  # steps 0 and 2
    assert near.size == 2 and diff.size == 3
    theta, f1 = best_pair_threshold(np.array([0.95, 0.9, 0.7]), np.array([0.8, 0.6, 0.5]))
    assert theta == pytest.approx(0.7) and f1 == pytest.approx(6 / 7)  # tp 3, fp 1, fn 0


def test_ring_pairs_see_a_turned_return_as_the_same_place() -> None:
    rng = np.random.default_rng(4)
    a, b = rng.standard_normal((12, D)), rng.standard_normal((12, D))
    views = np.stack([a, b, np.roll(a, 5, axis=0)]).astype(np.float32)  # back, turned 150 deg
    w = Walk("t", views, np.array([[0.0, 0.0], [3.0, 0.0], [0.1, 0.0]]))
    ring = LocalerConfig(house_centring=0.0)
    same, _, diff = pair_similarities([w], ring.view_weights, config=ring)
    assert same.tolist() == [pytest.approx(1.0, abs=1e-5)] and (diff < 0.5).all()
    fan, _, _ = pair_similarities([w], ViewWeights())  # the -60..+60 deg fan: another scene
    assert fan[0] < 0.5
    assert score_walk(w, ring).tp == 1


def test_walk_depth_reaches_the_localer() -> None:
    """The same views at two places 3 m apart: one place to the images, two to the depth."""
    views = np.repeat(place(0)[None], 2, axis=0) + 0.01
    depth = np.zeros((2, 12, 8, 16), np.float32)
    depth[0, ::2, :, :8] = 1.5  # log-depth: far space on the left of every other view
    depth[1, :, :, 8:] = 1.5  # a far doorway on the right of every view
    w = Walk("d", views.astype(np.float32), np.array([[0.0, 0.0], [3.0, 0.0]]), depth)
    images = LocalerConfig(house_centring=0.0, ring_weights=ViewWeights.uniform())
    assert score_walk(w, images).fp == 1
    assert score_walk(w, LocalerConfig(house_centring=0.0, depth_weight=0.5)).fp == 0
    with pytest.raises(ValueError, match="depth must be"):
        Walk("bad", w.views, w.positions, depth[:1])


def test_sweep_finds_the_separating_threshold() -> None:
    rng = np.random.default_rng(0)
    base = [rng.standard_normal(D) for _ in range(3)]
    views = []
    for p in [0, 1, 2, 0, 1]:
        noisy = base[p] + 0.3 * rng.standard_normal(D)
        views.append(np.repeat(noisy[None, :], 12, axis=0))
    w = Walk(
        "n",
        np.stack(views).astype(np.float32),
        np.array([[0, 0], [3, 0], [6, 0], [0, 0], [3, 0]], dtype=float),
    )
    sweep = dict(sweep_constant_threshold([w], FRONT, [0.99, 0.5]))
    assert sweep[0.5].f1 > sweep[0.99].f1
    strict = LocalerConfig(schedule=ThresholdSchedule.constant(0.999))
    assert score_walk(w, strict).recall == 0.0


def test_gt_poses_face_the_way_ahead() -> None:
    locs = [(0.0, 0.0, -0.25 * k) for k in range(9)]  # 2 m straight along -z
    poses = gt_poses(locs, spacing=1.0)
    assert [round(p[1], 2) for p in poses] == [0.0, -1.0, -2.0]
    assert all(abs(p[2]) < 1e-9 for p in poses)  # heading 0 looks along -z


def test_wander_stays_free_and_backtracks_when_told() -> None:
    def free(a: tuple[float, float], b: tuple[float, float]) -> bool:
        return abs(b[0]) <= 3.0 and abs(b[1]) <= 3.0  # a 6 m square room

    for mode in ("agent", "uniform"):
        poses = wander_poses(free, (0.0, 0.0, 0.0), 40, np.random.default_rng(0), 0.0, mode)
        assert len(poses) == 41 and all(abs(x) <= 3 and abs(z) <= 3 for x, z, _ in poses)
    # agent: the second move walks back to the start, facing the other way
    (x0, z0, _), (x1, z1, h1), (x2, z2, h2) = wander_poses(
        free, (0.0, 0.0, 0.0), 2, np.random.default_rng(1), back_prob=1.0
    )
    assert math.dist((x1, z1), (x0, z0)) >= 1.0 and (x2, z2) == (x0, z0)
    assert math.isclose(abs(math.remainder(h2 - h1, 2 * math.pi)), math.pi, abs_tol=1e-9)
    # agent without backtracking: every move within 90 deg of the heading while free
    fwd = wander_poses(lambda a, b: True, (0.0, 0.0, 0.0), 30, np.random.default_rng(2), 0.0)
    assert all(
        abs(math.remainder(b[2] - a[2], 2 * math.pi)) <= math.pi / 2 + 1e-9
        for a, b in zip(fwd, fwd[1:], strict=False)
    )
    # uniform: back_prob 1 takes the move nearest straight back
    (_, _, g0), (_, _, g1) = wander_poses(
        free, (0.0, 0.0, 0.0), 1, np.random.default_rng(1), 1.0, "uniform"
    )
    assert math.isclose(abs(math.remainder(g1 - g0, 2 * math.pi)), math.pi, abs_tol=1e-9)
    stuck = wander_poses(lambda a, b: False, (1.0, 1.0, 0.0), 1, np.random.default_rng(0), 0.5)
    assert stuck[1][:2] == (1.0, 1.0)


def test_round_robin_interleaves_houses() -> None:
    class Ep:
        def __init__(self, scene: str, i: int) -> None:
            self.scene_id, self.i = scene, i

    eps = [Ep("a", 0), Ep("a", 1), Ep("a", 2), Ep("b", 0), Ep("b", 1)]
    assert [(e.scene_id, e.i) for e in round_robin(eps, 4)] == [
        ("a", 0),
        ("b", 0),
        ("a", 1),
        ("b", 1),
    ]


def test_calibrate_rejects_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calibrate-localer", "--limit", "0"]) == 2
    assert "--limit" in capsys.readouterr().err
    assert main(["calibrate-localer", "--weights", "sideways"]) == 2
    assert "Available: forward5, front, front3, uniform, wide" in capsys.readouterr().err


class _ColourEncoder:
    """A weight-free stand-in for the image encoder: mean colour of 4x4 tiles."""

    dim = 48

    def encode(self, images: np.ndarray) -> np.ndarray:
        n, h, w, _ = images.shape
        tiles = images.reshape(n, 4, h // 4, 4, w // 4, 3).mean(axis=(2, 4)).reshape(n, -1)
        return (tiles / np.linalg.norm(tiles, axis=1, keepdims=True)).astype(np.float32)


@pytest.mark.slow
def test_calibrate_runs_end_to_end_on_the_house_split(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """Renders a short gt and wander walk in a real house (encoder faked for speed)."""
    import json

    from himemvln.eval import localer_walks
    from himemvln.memory.feature_space import FeatureSpace

    monkeypatch.setattr(localer_walks.WalkEncoder, "encoder", lambda self: _ColourEncoder())
    plot, space = tmp_path / "hist.png", tmp_path / "colour.features.npz"
    argv = [
        "calibrate-localer",
        "--limit",
        "1",
        "--wander-steps",
        "3",
        "--gt-spacing",
        "3",
        "--json",
        "--plot",
        str(plot),
    ]
    # the shipped space belongs to the real encoder (1280-d): refused with the fix named
    assert main([*argv, "--no-cache"]) == 2
    assert "--save-feature-space" in capsys.readouterr().err
    save = ["--feature-space", "none", "--save-feature-space", str(space), "--basis-dim", "8"]
    assert main([*argv, "--no-cache", *save]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["feature_space"] == "none" and out["saved_feature_space"] == str(space)
    fitted = FeatureSpace.load(space)
    assert fitted.input_dim == 48 and fitted.dim == 8
    monkeypatch.setenv("HIMEMVLN_CACHE", str(tmp_path / "cache"))
    assert main([*argv, "--feature-space", str(space)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["feature_space"] == str(space)
    # the cache keeps each walk's embeddings and depth; a walk cached before the depth is
    # rendered again for its depth only, encoding nothing
    cached = sorted((tmp_path / "cache").rglob("*.npz"))
    depth_files = [p for p in cached if p.name.endswith(".depth.npz")]
    assert len(depth_files) == 2 and len(cached) == 4
    depth_files[0].unlink()

    def no_encoding(self: object) -> None:
        raise AssertionError("cached embeddings encoded again")

    monkeypatch.setattr(localer_walks.WalkEncoder, "encoder", no_encoding)
    assert main([*argv, "--feature-space", str(space)]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["localer"] == out["localer"] and depth_files[0].is_file()
    assert out["walks"] == 2 and out["steps"] >= 6
    assert out["schedule"]["thresholds"] == list(LocalerConfig().schedule.thresholds)
    assert 0.0 <= out["localer"]["f1"] <= 1.0
    assert len(out["histogram"]["same"]) == len(out["histogram"]["edges"]) - 1
    assert plot.stat().st_size > 1000
