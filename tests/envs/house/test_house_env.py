"""HouseEnv: the NavEnv contract (check_env), motion, collisions, errors that say where."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
from house_fixtures import SMALL, box_room, episode_between_rooms, make_episode, two_rooms

from himemvln.core import MoveTo, Stop
from himemvln.envs.base import NavEnv
from himemvln.envs.checker import check_env
from himemvln.envs.house.env import HouseEnv, HouseEnvConfig, house_spec_provider
from himemvln.errors import EnvError


def test_check_env_passes_on_a_generated_house(house3, grid3) -> None:
    env = HouseEnv({house3.house_id: house3}, SMALL)
    assert isinstance(env, NavEnv)
    check_env(env, episode_between_rooms(house3, grid3), seed=0)
    check_env(env, episode_between_rooms(house3, grid3, seed=3), seed=5, moves=5)
    env.close()


def test_check_env_with_a_short_limit() -> None:
    spec = two_rooms()
    env = HouseEnv({spec.house_id: spec}, dataclasses.replace(SMALL, max_decision_steps=2))
    check_env(env, make_episode(spec, (2.0, 2.0), (6.0, 2.0)))


def test_reset_and_record() -> None:
    spec = two_rooms()
    env = HouseEnv({spec.house_id: spec}, SMALL)
    ep = make_episode(spec, (2.0, 1.0), (6.0, 1.0), heading=-math.pi / 2)  # facing +x
    obs = env.reset(ep)
    assert obs.step == 0 and obs.instruction == ep.instruction.text
    assert obs.pose.position == (2.0, 0.0, 1.0)
    assert obs.panorama.rgb.shape == (12, 48, 48, 3)
    # straight through the doorway at (4, 1): 2 m = 8 sub-steps, all recorded
    res = env.step(MoveTo(0.0, 2.0))
    assert res.forward_steps_taken == 8 and not res.collided and not res.done
    rec = env.trajectory()
    assert len(rec.positions) == 9 and rec.decision_indices == (0, 8)
    assert all(p[1] == 0.0 for p in rec.positions)
    assert rec.positions[-1] == pytest.approx((4.0, 0.0, 1.0))
    assert list(rec.geodesic_distances) == sorted(rec.geodesic_distances, reverse=True)
    assert rec.geodesic_distances[-1] == pytest.approx(2.0, abs=0.03)
    res = env.step(Stop())
    assert res.stopped and not res.truncated and res.observation.step == 2
    rec = env.trajectory()
    assert rec.stopped and rec.steps == 2 and rec.decision_indices == (0, 8, 8)
    with pytest.raises(EnvError, match="is over"):
        env.step(MoveTo(0.0, 0.25))


def test_walking_into_a_wall_stops_forward_motion() -> None:
    spec = box_room()  # wall face at z = 0.05 straight ahead
    for sliding in (True, False):
        env = HouseEnv({spec.house_id: spec}, dataclasses.replace(SMALL, allow_sliding=sliding))
        env.reset(make_episode(spec, (3.0, 1.5), (3.0, 3.0), heading=0.0))
        res = env.step(MoveTo(0.0, 3.0))  # 12 sub-steps towards a wall 1.45 m away
        assert res.collided and res.forward_steps_taken < 12
        x, _, z = res.observation.pose.position
        assert z > 0.05 + 0.18 - 0.03  # never closer than the agent radius (grid slack)
        assert x == pytest.approx(3.0)  # head-on: nothing to slide along
        before = env.trajectory().positions[-1]
        res = env.step(MoveTo(0.0, 1.0))  # still facing the wall: no motion at all
        assert res.collided and res.forward_steps_taken == 0
        assert env.trajectory().positions[-1] == before
        assert env.trajectory().collisions >= 2


def test_sliding_along_a_wall() -> None:
    spec = box_room()
    heading = math.radians(30)  # towards the wall ahead, drifting left (-x)
    for sliding, moves in ((True, True), (False, False)):
        env = HouseEnv({spec.house_id: spec}, dataclasses.replace(SMALL, allow_sliding=sliding))
        env.reset(make_episode(spec, (4.0, 0.6), (3.0, 3.0), heading=heading))
        res = env.step(MoveTo(0.0, 2.0))
        x, _, z = res.observation.pose.position
        assert res.collided
        assert (x < 3.3) == moves  # slid ~1 m along the wall, or stopped at it
        assert z > 0.2


def test_truncation_at_the_limit() -> None:
    spec = box_room()
    env = HouseEnv({spec.house_id: spec}, dataclasses.replace(SMALL, max_decision_steps=3))
    env.reset(make_episode(spec, (3.0, 2.0), (1.0, 1.0)))
    assert not env.step(MoveTo(math.pi / 2, 0.25)).done
    assert not env.step(MoveTo(math.pi / 2, 0.25)).done
    res = env.step(MoveTo(math.pi / 2, 0.25))
    assert res.truncated and not res.stopped
    rec = env.trajectory()
    assert rec.truncated and not rec.stopped and rec.steps == 3
    assert HouseEnvConfig().max_decision_steps == 15


def test_start_off_the_navigable_area_says_where() -> None:
    spec = box_room()
    env = HouseEnv({spec.house_id: spec}, SMALL)
    with pytest.raises(
        EnvError,
        match=r"house box: episode 7: start position \(0\.100, 0\.000, "
        r"2\.000\).*off the navigable area.*nearest navigable point",
    ):
        env.reset(make_episode(spec, (0.1, 2.0), (3.0, 2.0), episode_id="7"))
    with pytest.raises(EnvError, match="outside every room"):
        env.reset(make_episode(spec, (-3.0, 2.0), (3.0, 2.0)))


def test_scene_errors(tmp_path) -> None:
    spec = box_room()
    env = HouseEnv(house_spec_provider(tmp_path), SMALL)
    ep = make_episode(spec, (3.0, 2.0), (1.0, 1.0))
    with pytest.raises(EnvError, match=r"box\.json.*no spec for house 'box'"):
        env.reset(ep)
    bad = spec.to_json()
    bad["rooms"][0]["floor"]["pattern"] = "marble"
    (tmp_path / "box.json").write_text(json.dumps(bad))
    with pytest.raises(EnvError, match=r"box\.json: field 'rooms\[0\]\.floor\.pattern'"):
        env.reset(ep)
    spec.save(tmp_path / "box.json")
    assert env.reset(ep).step == 0
    with pytest.raises(EnvError, match="not a house scene"):
        env.reset(dataclasses.replace(ep, scene_id="mp3d/abc/abc.glb"))
    with pytest.raises(EnvError, match="no spec for house 'nope'"):
        HouseEnv({"box": spec}, SMALL).reset(dataclasses.replace(ep, scene_id="house/nope"))
