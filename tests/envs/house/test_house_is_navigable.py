"""``HouseEnv.is_navigable``: the optional NavigabilityQuery of NavEnv (issue #22)."""

from __future__ import annotations

import pytest
from house_fixtures import SMALL, box_room, make_episode

from himemvln.envs.base import NavigabilityQuery
from himemvln.envs.house.env import HouseEnv
from himemvln.errors import EnvError


def test_is_navigable_answers_for_the_current_house() -> None:
    spec = box_room()  # [0, 6] x [0, 4], walls 0.1 m thick
    env = HouseEnv({spec.house_id: spec}, SMALL)
    assert isinstance(env, NavigabilityQuery)
    with pytest.raises(EnvError, match="before reset"):
        env.is_navigable((1.0, 0.0, 1.0))
    env.reset(make_episode(spec, (1.0, 1.0), (5.0, 3.0)))
    assert env.is_navigable((1.0, 0.0, 1.0)) and env.is_navigable((3.0, 2.0))
    assert not env.is_navigable((0.02, 0.0, 2.0))  # in the wall
    assert not env.is_navigable((9.0, 0.0, 2.0))  # outside the house
    env.close()
