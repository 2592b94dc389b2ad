"""Non-maximum suppression and heatmap decoding for the 120 x 12 waypoint heatmaps.

Two NMS flavours live here. :func:`nms_cwp` reproduces, number for number, the suppression the
published CWP pipelines run (Discrete-Continuous-VLN's ``waypoint_prediction/utils.nms`` as
called by its policy, ETPNav and Open-Nav), quirks included, so a loaded checkpoint gives the
candidates the papers report. :func:`nms_circular` is the clean version the depth predictor
uses: the angle axis wraps around, the window is symmetric.
"""

from __future__ import annotations

import math

import numpy as np

from himemvln.core import Waypoint
from himemvln.perception.waypoints.base import (
    ANGLE_BIN,
    DISTANCE_STEP,
    MAX_CANDIDATES,
    NUM_ANGLES,
    NUM_DISTANCES,
)

CWP_NMS_WINDOW = (7.0, 5.0)  # (distance bins, angle bins): the sigma the CWP policies pass


def softmax_all(logits: np.ndarray) -> np.ndarray:
    """Softmax over every bin of a [120, 12] heatmap at once, as the CWP policies do."""
    flat = logits.astype(np.float64).ravel()
    flat = np.exp(flat - flat.max())
    return (flat / flat.sum()).reshape(logits.shape)


def nms_cwp(
    probs: np.ndarray,
    max_predictions: int = MAX_CANDIDATES,
    window: tuple[float, float] = CWP_NMS_WINDOW,
) -> np.ndarray:
    """The published CWP suppression on a [120, 12] probability map; returns the kept map.

    Mirrors the original step by step: pad one angle row on each side (a copy of the other
    end), pick the global maximum ``max_predictions`` times, and after each pick zero a window
    of ``|d_dist| <= window[0]`` (wrapping around the *distance* axis, as ``circular_x`` does
    there) by ``|d_angle| <= window[1]``. The angle of the pick is ``flat_index / 12`` with true
    division, as under the torch >= 1.7 these pipelines ran on, so the angle window is
    off-centre by the fraction. Picks on a padding row are dropped, so fewer than
    ``max_predictions`` candidates can come back, exactly as in the original.
    """
    if probs.shape != (NUM_ANGLES, NUM_DISTANCES):
        raise ValueError(f"nms_cwp expects a [120, 12] map, got {probs.shape}")
    padded = np.concatenate([probs[-1:], probs, probs[:1]], axis=0)
    rows, cols = padded.shape
    supp = padded.copy()
    out = np.zeros_like(padded)
    col_idx = np.arange(cols, dtype=np.float64)[None, :]
    row_idx = np.arange(rows, dtype=np.float64)[:, None]
    for _ in range(max_predictions):
        ix = int(np.argmax(supp))  # first maximum, like torch.max on CPU
        out.flat[ix] = padded.flat[ix]
        y = ix / cols  # true division: the original's angle coordinate
        x = float(ix % cols)
        dx = col_idx - x
        dx = np.minimum(np.abs(dx), np.abs(dx + cols))  # circular_x on the distance axis
        mask = (dx <= window[0]) & (np.abs(row_idx - y) <= window[1])
        supp = supp * (1.0 - mask)
    return out[1:-1]


def nms_circular(
    heat: np.ndarray, max_predictions: int, angle_window: int, distance_window: int
) -> list[tuple[int, int, float]]:
    """Greedy NMS on a [A, D] map whose angle axis wraps around; returns (a, d, value) picks.

    Picks stop early when nothing positive is left, so a blocked panorama yields few picks.
    """
    supp = heat.astype(np.float64).copy()
    n_ang, n_dist = supp.shape
    picks: list[tuple[int, int, float]] = []
    for _ in range(max_predictions):
        ix = int(np.argmax(supp))
        a, d = divmod(ix, n_dist)
        value = float(supp[a, d])
        if value <= 0.0:
            break
        picks.append((a, d, float(heat[a, d])))
        rows = np.arange(a - angle_window, a + angle_window + 1) % n_ang
        lo, hi = max(0, d - distance_window), min(n_dist, d + distance_window + 1)
        supp[rows, lo:hi] = 0.0
    return picks


def cwp_bin_angle(angle_idx: int) -> float:
    """CCW waypoint angle of a CWP heatmap row: rows run clockwise from the heading."""
    return (2.0 * math.pi - angle_idx * ANGLE_BIN) % (2.0 * math.pi)


def bin_distance(distance_idx: int) -> float:
    return (distance_idx + 1) * DISTANCE_STEP


def decode_cwp(kept: np.ndarray) -> list[Waypoint]:
    """Waypoints of a kept CWP map (non-zero bins), best first."""
    angle_idx, dist_idx = np.nonzero(kept)
    waypoints = [
        Waypoint(cwp_bin_angle(int(a)), bin_distance(int(d)), float(kept[a, d]))
        for a, d in zip(angle_idx, dist_idx, strict=True)
    ]
    return sorted(waypoints, key=lambda w: -w.score)


def decode_cwp_logits(
    logits: np.ndarray,
    max_predictions: int = MAX_CANDIDATES,
    window: tuple[float, float] = CWP_NMS_WINDOW,
) -> list[Waypoint]:
    """Logits [120, 12] (already rolled by HEATMAP_OFFSET) -> candidates, as the policies do."""
    return decode_cwp(nms_cwp(softmax_all(logits), max_predictions, window))
