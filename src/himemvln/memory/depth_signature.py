"""A depth-geometry signature of a place: the panorama's free space, view by view.

Two steps, so that calibration walks can cache the small part and recompute the rest:

* :func:`depth_thumbnail`: each view's depth image [H, W] block-averaged to a small grid
  (``THUMB_ROWS`` x ``THUMB_COLS``) of log-depth. A reading of 0 (none: beyond range, or a
  hole) counts as the camera's maximum range.
* :func:`depth_signature`: per view, the thumbnail's cells as a vector, so the signature is a
  ring of 12 view vectors like the encoder's and can be matched under the same cyclic shifts.

Depth sees the room's shape (where the walls are, how far the free space reaches in each
direction), which two look-alike rooms of one house rarely share, and it does not change
with lighting or texture.
"""

from __future__ import annotations

import numpy as np

from himemvln.core.geometry import NUM_VIEWS
from himemvln.core.types import MAX_DEPTH

THUMB_ROWS = 8
THUMB_COLS = 16
# metres: log(d + offset) so that a near wall (0.5 m vs 1 m) weighs more than far space
# (8 m vs 9 m), without the near end blowing up
_LOG_OFFSET = 0.25


def _bins(size: int, parts: int) -> np.ndarray:
    """Start index of each of ``parts`` near-equal bins over ``size`` pixels."""
    if size < parts:
        raise ValueError(f"depth image of {size} pixels cannot make {parts} bins")
    return (np.arange(parts) * size) // parts


def depth_thumbnail(depth: np.ndarray, max_depth: float = MAX_DEPTH) -> np.ndarray:
    """``[12, H, W]`` metres -> ``[12, THUMB_ROWS, THUMB_COLS]`` float32 mean log-depth."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 3 or d.shape[0] != NUM_VIEWS:
        raise ValueError(f"depth must be [12, H, W] metres, got {d.shape}")
    if not np.all(np.isfinite(d)):
        raise ValueError("depth contains NaN or inf; check the depth camera output")
    d = np.where(d > 0, np.minimum(d, max_depth), max_depth)
    logd = np.log(d + _LOG_OFFSET)
    rows = np.add.reduceat(logd, _bins(d.shape[1], THUMB_ROWS), axis=1)
    cells = np.add.reduceat(rows, _bins(d.shape[2], THUMB_COLS), axis=2)
    counts_r = np.diff(np.append(_bins(d.shape[1], THUMB_ROWS), d.shape[1]))
    counts_c = np.diff(np.append(_bins(d.shape[2], THUMB_COLS), d.shape[2]))
    return (cells / (counts_r[:, None] * counts_c[None, :])).astype(np.float32)


def depth_signature(thumbnail: np.ndarray) -> np.ndarray:
    """``[..., 12, rows, cols]`` thumbnails -> ``[..., 12, rows * cols]`` per-view vectors
    (not normalised: the Localer centres them before the cosine)."""
    t = np.asarray(thumbnail, dtype=np.float32)
    if t.ndim < 3 or t.shape[-3] != NUM_VIEWS:
        raise ValueError(f"depth thumbnail must be [..., 12, rows, cols], got {t.shape}")
    return t.reshape(*t.shape[:-2], t.shape[-2] * t.shape[-1])
