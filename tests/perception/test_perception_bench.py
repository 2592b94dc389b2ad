"""The perception benchmarks: the waypoint metrics on a scene with known geometry, the CLI."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import pytest

from himemvln.bench.waypoints import Tally, _positions, score_episode
from himemvln.cli.main import main
from himemvln.core import Waypoint, quaternion_from_heading
from himemvln.perception.synthetic import render_panorama

from ._scenes import corridor, move_clearance

RADIUS = 0.18


class FakeScene:
    """A HouseScene stand-in: renders the analytic scene; its grid tests clearance exactly."""

    def __init__(self, scene) -> None:
        self.renderer = SimpleNamespace(
            render=lambda here, heading: render_panorama(
                scene, here, heading, depth_size=64, rgb_size=8
            )
        )

        def segment_free(a, b) -> bool:
            dist = math.dist(a, b)
            heading = math.atan2(-(b[0] - a[0]), -(b[1] - a[1]))
            return move_clearance(scene, a, heading, Waypoint(0.0, dist)) > RADIUS

        self.grid = SimpleNamespace(segment_free=segment_free)


class Fixed:
    """A predictor that always proposes the same waypoints."""

    def __init__(self, *wps: Waypoint) -> None:
        self.wps = list(wps)

    def predict(self, panorama, came_from=None) -> list[Waypoint]:
        return self.wps


def _episode_along_corridor():
    locations = tuple((0.0, 0.0, -0.25 * i) for i in range(25))  # 6 m straight ahead (-z)
    episode = SimpleNamespace(start_rotation=quaternion_from_heading(0.0))
    return episode, SimpleNamespace(locations=locations)


def test_positions_skip_the_end() -> None:
    locs = [(0.0, -0.25 * i) for i in range(25)]
    pairs = _positions(locs, 4)
    assert pairs[0] == (0, 8)  # 2 m ahead = 8 gt steps
    assert all(math.dist(locs[i], locs[j]) >= 0.5 for i, j in pairs)
    assert pairs[-1] == (20, 24)


def test_recall_and_reachability_are_counted() -> None:
    scene = FakeScene(corridor(width=1.5))
    episode, gt = _episode_along_corridor()
    ahead = Fixed(Waypoint(math.radians(20), 1.0), Waypoint(math.radians(90), 2.0))
    t = score_episode(scene, ahead, episode, gt, stride=4)
    assert t.positions == 6 and t.recalled == 6  # 20 deg off the gt direction: within 30
    assert t.candidates == 12 and t.reachable == 6  # 2 m to the left hits the wall
    assert t.feasible == 6  # the corridor ahead is open
    off = Fixed(Waypoint(math.radians(40), 0.5))
    t = score_episode(scene, off, episode, gt, stride=4)
    assert t.recalled == 0 and t.reachable == t.candidates


def test_depth_predictor_on_the_corridor_meets_the_targets() -> None:
    from himemvln.perception.waypoints import DepthWaypointPredictor

    episode, gt = _episode_along_corridor()
    t = score_episode(FakeScene(corridor(width=1.5)), DepthWaypointPredictor(), episode, gt, 4)
    assert t.recalled == t.positions
    assert t.reachable == t.candidates
    total = Tally()
    total.add(t)
    total.add(t)
    assert total.positions == 2 * t.positions


@pytest.mark.slow
def test_bench_perception_cli_json(capsys) -> None:
    assert main(["bench", "perception", "--json", "--repeats", "1", "--panoramas", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["stages"]) == {"encode_12_views", "waypoints", "descriptions"}
    assert all(s["median_ms"] > 0 for s in report["stages"].values())
    assert report["embedding_dim"] == 1280
    encoders = report["encoders"]
    assert {"torch", "onnxruntime"} <= set(encoders) and report["default_backend"] == "onnxruntime"
    for name, row in encoders.items():  # every backend's views agree with torch's
        assert row["min_cosine"] >= 0.999, name
        assert row["cpu_ms"] > 0 and row["p90_ms"] >= row["median_ms"]


def test_bench_perception_refuses_an_unknown_backend(capsys) -> None:
    assert main(["bench", "perception", "--backends", "torch,tflite"]) == 2
    assert "tflite" in capsys.readouterr().err


def test_bench_waypoints_cli_refuses_bad_limit() -> None:
    assert main(["bench", "waypoints", "--limit", "0"]) == 2


def test_bench_waypoints_cli_refuses_a_forward_bonus_it_cannot_use(capsys) -> None:
    assert main(["bench", "waypoints", "--forward-bonus", "-1"]) == 2
    assert main(["bench", "waypoints", "--predictor", "cwp", "--forward-bonus", "1"]) == 2
    assert "--forward-bonus" in capsys.readouterr().err


def test_bench_waypoints_cli_refuses_a_back_weight_out_of_range(capsys) -> None:
    assert main(["bench", "waypoints", "--back-weight", "1.5"]) == 2
    assert "--back-weight must be in [0, 1], got 1.5" in capsys.readouterr().err
    assert main(["bench", "waypoints", "--predictor", "cwp", "--back-weight", "1"]) == 2
    assert "--back-weight is a depth predictor option" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_waypoints_cli_json_on_a_real_split(capsys) -> None:
    args = ["--limit", "2", "--json", "--forward-bonus", "0.5", "--back-weight", "1"]
    assert main(["bench", "waypoints", *args]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["episodes"] == 2 and report["positions"] > 4
    assert report["forward_bonus"] == 0.5 and report["back_weight"] == 1.0
    for key in ("reference_recall", "reachable", "oracle_recall"):
        assert 0.0 <= report[key] <= 1.0
    assert report["candidates_per_position"] <= 5
