"""check_env catches broken adapters (each broken promise names itself)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from house_fixtures import SMALL, make_episode, two_rooms

from himemvln.core import Observation, Panorama, StepResult, Stop
from himemvln.envs.checker import check_env
from himemvln.envs.house.env import HouseEnv
from himemvln.errors import EnvError

SPEC = two_rooms()
EPISODE = make_episode(SPEC, (2.0, 2.0), (6.0, 2.0))


class Noisy(HouseEnv):
    """Adds fresh noise to every panorama: not deterministic."""

    def reset(self, episode, *, seed=None):  # type: ignore[no-untyped-def]
        obs = super().reset(episode, seed=seed)
        rgb = obs.panorama.rgb.copy()
        rgb[0, 0, 0, 0] = np.random.randint(256)
        pano = Panorama(rgb, obs.panorama.depth, obs.panorama.semantic, obs.panorama.labels)
        return Observation(pano, obs.instruction, obs.pose, obs.step)


class StopIgnored(HouseEnv):
    """Treats STOP as a no-op move."""

    def step(self, action):  # type: ignore[no-untyped-def]
        res = super().step(action)
        if isinstance(action, Stop):
            self._done = False
            return StepResult(res.observation, stopped=False, truncated=False)
        return res


class NoLimit(HouseEnv):
    """Never truncates."""

    def step(self, action):  # type: ignore[no-untyped-def]
        res = super().step(action)
        self._done = res.stopped
        return dataclasses.replace(res, truncated=False)


class BadDepth(HouseEnv):
    def reset(self, episode, *, seed=None):  # type: ignore[no-untyped-def]
        obs = super().reset(episode, seed=seed)
        depth = -obs.panorama.depth
        return Observation(
            dataclasses.replace(obs.panorama, depth=depth), obs.instruction, obs.pose, obs.step
        )


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (Noisy, "not deterministic"),
        (StopIgnored, "STOP must end the episode"),
        (NoLimit, "must be truncated"),
    ],
)
def test_check_env_catches(cls, message) -> None:
    env = cls({SPEC.house_id: SPEC}, dataclasses.replace(SMALL, max_decision_steps=4))
    with pytest.raises(EnvError, match=message):
        check_env(env, EPISODE)


def test_check_env_catches_bad_depth_values() -> None:
    with pytest.raises(EnvError, match=r"reset\.panorama\.depth must lie in \[0, 10"):
        check_env(BadDepth({SPEC.house_id: SPEC}, SMALL), EPISODE)
