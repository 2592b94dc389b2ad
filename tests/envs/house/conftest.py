"""Fixtures of the house world tests (helpers live in house_fixtures.py)."""

from __future__ import annotations

import pytest

from himemvln.envs.house.generate import generate_house
from himemvln.envs.house.navgrid import NavGrid
from himemvln.envs.house.spec import HouseSpec


@pytest.fixture(scope="session")
def house3() -> HouseSpec:
    return generate_house(3)


@pytest.fixture(scope="session")
def grid3(house3: HouseSpec) -> NavGrid:
    return NavGrid(house3)
