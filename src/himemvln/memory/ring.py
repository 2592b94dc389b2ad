"""A place as a ring of 12 views, compared under every cyclic shift.

An agent that comes back to a place facing another way sees the same panorama rotated: view k
now is view k + r of the first visit. A single location embedding (a weighted sum of the
views) either favours the front and misses such returns, or weighs every view alike and mixes
views that do not match. The ring keeps one unit vector per view and compares two rings view
by view after aligning them:

    S_r(a, b) = sum_k w_k <a_{k+r}, b_k> / sum_k w_k,      s(a, b) = max_r S_r(a, b)

with ``a`` the current panorama, ``b`` a stored node and ``w_k`` weights on the node's views.
The best shift r* also aligns the momentum update: b_k <- Norm((1 - alpha) b_k + alpha a_{k+r*}).

All shifts of all nodes come from one matmul ([n * 12, D] x [D, 12]: every stored view against
every current view) and a gather of the 12 diagonals. Past ``shortlist`` nodes, only the
nodes nearest by the ring's mean view (the uniform sum, which no rotation changes) are aligned.
"""

from __future__ import annotations

import numpy as np

from himemvln.core.geometry import NUM_VIEWS

_EPS = 1e-12
# _ROT[r, k] = (k + r) % 12: the current view that meets node view k at shift r
_ROT = (np.arange(NUM_VIEWS)[None, :] + np.arange(NUM_VIEWS)[:, None]) % NUM_VIEWS
_VIEWS = np.arange(NUM_VIEWS)[None, :]


def unit_views(ring: np.ndarray) -> np.ndarray:
    """``[..., 12, D]`` with every view scaled to unit norm (zero views stay zero)."""
    r = np.asarray(ring, dtype=np.float32)
    return r / np.maximum(np.linalg.norm(r, axis=-1, keepdims=True), np.float32(_EPS))


def mean_view(ring: np.ndarray) -> np.ndarray:
    """``[..., D]`` unit mean of the ring's views: the same for every rotation of the ring."""
    s = np.asarray(ring, dtype=np.float32).sum(axis=-2)
    return s / np.maximum(np.linalg.norm(s, axis=-1, keepdims=True), np.float32(_EPS))


def rotate(ring: np.ndarray, shift: int) -> np.ndarray:
    """The ring as a node facing ``shift`` views to the right of it would store it: view k of
    the result is view k + shift of ``ring``."""
    return np.asarray(ring)[_ROT[int(shift) % NUM_VIEWS]]


def aligned_similarities(
    rings: np.ndarray, query: np.ndarray, weights: np.ndarray, shifts: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Best aligned similarity of ``query`` [12, D] to each of ``rings`` [n, 12, D] (unit
    views), and the shift that gives it: ``([n] float32, [n] int)``.

    ``weights`` [12] weigh the node's views; ``shifts=False`` compares view k with view k only
    (the agent assumed to face the way it did).
    """
    n = rings.shape[0]
    if n == 0:
        return np.zeros(0, np.float32), np.zeros(0, np.int64)
    w = np.asarray(weights, dtype=np.float32)
    gram = (rings.reshape(n * NUM_VIEWS, -1) @ query.T).reshape(n, NUM_VIEWS, NUM_VIEWS)
    if not shifts:
        return (gram[:, _VIEWS[0], _VIEWS[0]] @ w) / w.sum(), np.zeros(n, np.int64)
    per_shift = (gram[:, _VIEWS, _ROT] @ w) / w.sum()  # [n, r]
    best = np.argmax(per_shift, axis=1)
    return per_shift[np.arange(n), best].astype(np.float32), best.astype(np.int64)
