"""CWP heatmap decoding and the two NMS flavours, on constructed heatmaps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from himemvln.perception.waypoints.nms import (
    cwp_bin_angle,
    decode_cwp,
    decode_cwp_logits,
    nms_circular,
    nms_cwp,
    softmax_all,
)


def _map(*peaks: tuple[int, int, float]) -> np.ndarray:
    probs = np.full((120, 12), 1e-6)
    for a, d, v in peaks:
        probs[a, d] = v
    return probs


def test_cwp_rows_run_clockwise() -> None:
    assert cwp_bin_angle(0) == 0.0  # the heading, not 2 pi
    assert cwp_bin_angle(30) == pytest.approx(math.radians(270))  # 90 deg to the right
    assert cwp_bin_angle(90) == pytest.approx(math.radians(90))  # 90 deg to the left
    assert cwp_bin_angle(119) == pytest.approx(math.radians(3))


def test_nms_cwp_suppresses_neighbours_inside_the_window() -> None:
    probs = _map((30, 7, 0.5), (33, 7, 0.4), (30, 1, 0.35), (60, 2, 0.3), (36, 7, 0.2))
    kept = nms_cwp(probs, max_predictions=5)
    assert kept[30, 7] == 0.5 and kept[60, 2] == 0.3
    assert kept[33, 7] == 0.0  # 3 rows away: inside the 5-row angle window
    assert kept[30, 1] == 0.0  # same angle, 6 distance bins away: inside the 7-bin window
    assert kept[36, 7] == 0.2  # 6 rows away: outside
    wps = decode_cwp(kept)
    assert wps[0].angle == pytest.approx(math.radians(270))
    assert wps[0].distance == pytest.approx(2.0)  # bin 7 -> (7 + 1) * 0.25
    assert [w.score for w in wps] == sorted((w.score for w in wps), reverse=True)


def test_nms_cwp_keeps_the_original_seam_behaviour() -> None:
    # The original pads one row per side with copies of the other end and drops picks that
    # land on a pad: the copy of row 0 at the far end is picked second and thrown away, so
    # with two picks only one candidate comes back. The circular NMS returns rows 0 and 60.
    probs = _map((0, 4, 0.5), (119, 4, 0.4), (60, 4, 0.3))
    kept = nms_cwp(probs, max_predictions=2)
    assert np.count_nonzero(kept) == 1 and kept[0, 4] == 0.5
    picks = nms_circular(probs, 2, angle_window=5, distance_window=12)
    assert [(a, d) for a, d, _ in picks] == [(0, 4), (60, 4)]


def test_nms_cwp_window_is_off_centre_like_true_division() -> None:
    # Map row 30 is padded row 31; at distance bin 11 the original's angle coordinate is
    # 383 / 12 = 31.92, so the window covers padded rows 27..36 = map rows 26..35: five rows
    # after the pick but only four before it (floor division would give 25..35).
    probs = _map((30, 11, 0.5), (35, 11, 0.3), (25, 11, 0.2))
    kept = nms_cwp(probs, max_predictions=3)
    assert kept[35, 11] == 0.0
    assert kept[25, 11] == 0.2


def test_decode_cwp_logits_softmax_over_all_bins() -> None:
    logits = np.zeros((120, 12))
    logits[10, 3] = 8.0
    logits[70, 9] = 7.0
    probs = softmax_all(logits)
    assert probs.sum() == pytest.approx(1.0)
    wps = decode_cwp_logits(logits)
    assert len(wps) <= 5
    assert wps[0].angle == pytest.approx(2 * math.pi - math.radians(30))
    assert wps[0].distance == pytest.approx(1.0)
    assert wps[1].angle == pytest.approx(2 * math.pi - math.radians(210))
    assert wps[0].score == pytest.approx(probs[10, 3])


def test_nms_circular_stops_when_nothing_is_left() -> None:
    heat = np.zeros((120, 12))
    heat[5, 3] = 1.0
    heat[118, 3] = 0.9  # 7 rows away across the seam: suppressed by a 10-row window
    heat[60, 0] = 0.5
    picks = nms_circular(heat, 5, angle_window=10, distance_window=12)
    assert [(a, d) for a, d, _ in picks] == [(5, 3), (60, 0)]
