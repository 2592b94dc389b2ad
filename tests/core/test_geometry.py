import math

import pytest

from himemvln.core import (
    DIRECTION_WORDS,
    direction_sector,
    direction_word,
    forward_vector,
    heading_from_quaternion,
    heading_towards,
    opposite_direction,
    quaternion_from_heading,
    wrap_angle,
    wrap_angle_positive,
)


@pytest.mark.parametrize("heading", [0.0, 0.3, math.pi / 2, -2.0, math.pi - 1e-3, -math.pi + 1e-3])
def test_quaternion_heading_round_trip(heading: float) -> None:
    q = quaternion_from_heading(heading)
    assert q[0] == 0.0 and q[2] == 0.0  # pure yaw: x = z = 0
    assert heading_from_quaternion(q) == pytest.approx(wrap_angle(heading), abs=1e-9)


def test_heading_zero_looks_along_minus_z_and_left_is_minus_x() -> None:
    assert forward_vector(0.0) == pytest.approx((0.0, -1.0))
    # Turning left (counter-clockwise from above) increases the heading; y up, so left is -x.
    assert forward_vector(math.pi / 2) == pytest.approx((-1.0, 0.0))
    assert heading_towards(-1.0, 0.0) == pytest.approx(math.pi / 2)


def test_r2r_start_rotation_heading() -> None:
    # A real R2R-CE start rotation [x, y, z, w] with x = z = 0: heading = 2 * atan2(y, w).
    q = (0.0, 0.9238795, 0.0, 0.3826834)  # 135 degrees
    assert heading_from_quaternion(q) == pytest.approx(math.radians(135), abs=1e-6)


def test_heading_ignores_quaternion_scale() -> None:
    q = quaternion_from_heading(1.0)
    assert heading_from_quaternion([2 * v for v in q]) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        heading_from_quaternion([0, 0, 0, 0])


def test_wrapping() -> None:
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi)
    assert wrap_angle_positive(-0.1) == pytest.approx(2 * math.pi - 0.1)
    assert 0.0 <= wrap_angle_positive(-1e-18) < 2 * math.pi


def test_direction_words_follow_the_view_layout() -> None:
    # Sector k is centred on view k, which looks k*30 degrees to the LEFT.
    assert [direction_word(math.radians(30 * k)) for k in range(12)] == list(DIRECTION_WORDS)
    assert direction_word(math.radians(90)) == "left"
    assert direction_word(math.radians(270)) == "right"
    assert direction_word(math.radians(180)) == "back"
    # 3 degrees to the left is still the front sector (not the next view, as in Open-Nav).
    assert direction_sector(math.radians(3)) == 0
    assert direction_sector(math.radians(-14)) == 0
    assert direction_sector(math.radians(16)) == 1
    assert opposite_direction(math.radians(90)) == pytest.approx(math.radians(270))
