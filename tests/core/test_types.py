import math

import numpy as np
import pytest

from himemvln.core import MoveTo, Panorama, TrajectoryRecord, Waypoint


def test_panorama_validates_shapes_and_dtypes() -> None:
    rgb = np.zeros((12, 8, 8, 3), np.uint8)
    depth = np.zeros((12, 8, 8), np.float32)
    assert Panorama(rgb, depth).num_views == 12
    with pytest.raises(ValueError, match="rgb"):
        Panorama(np.zeros((11, 8, 8, 3), np.uint8), depth)
    with pytest.raises(ValueError, match="float32"):
        Panorama(rgb, depth.astype(np.float64))


def test_move_forward_steps_floor_without_float_error() -> None:
    assert MoveTo(0.0, 0.75).forward_steps == 3
    assert MoveTo(0.0, 0.3 * 2.5).forward_steps == 3
    assert MoveTo(0.0, 0.49).forward_steps == 1
    assert MoveTo(0.0, 3.0).forward_steps == 12


def test_waypoint_angle_is_wrapped_and_bucketed_to_the_nearest_view() -> None:
    w = Waypoint(angle=-math.radians(3), distance=1.0)
    assert 0 <= w.angle < 2 * math.pi
    assert w.view_index() == 0
    assert Waypoint(math.radians(3), 1.0).view_index() == 0
    assert Waypoint(math.radians(20), 1.0).view_index() == 1
    assert Waypoint(math.radians(90), 1.0).direction == "left"


def test_trajectory_record_rejects_mismatched_lengths() -> None:
    with pytest.raises(ValueError, match="geodesic_distances"):
        TrajectoryRecord("1", ((0, 0, 0), (1, 0, 0)), (1.0,), True, 0, 1)
    rec = TrajectoryRecord("1", ((0, 0, 0),), (1.0,), True, 0, 1, decision_indices=(0,))
    assert rec.to_json()["positions"] == [[0, 0, 0]]
