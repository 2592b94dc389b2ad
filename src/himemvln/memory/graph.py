"""The visual graph memory G_t = (V_t, E_t) behind the Short-Term Localer.

Each node i stores a unit embedding v_i, the step of its last visit tau_i, its visit count c_i,
the step it was created at and, for plots only, the agent position if the caller gave one.
Edges are undirected and join the nodes of consecutive steps.

Embeddings live in one preallocated ``[capacity, D]`` float32 matrix that doubles when full,
so the similarity of any number of queries against the whole memory is a single matmul over
contiguous rows (the bench holds update + novelty at 10,000 nodes to <= 10 ms).

A node may also keep its place as a ring of 12 unit view vectors (``[capacity, 12, R]``, see
:mod:`himemvln.memory.ring`), with the ring's mean view beside it for the shortlist: either
every node has a ring or none has.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from himemvln.core.geometry import NUM_VIEWS
from himemvln.core.types import Vec3
from himemvln.memory.ring import aligned_similarities, mean_view, unit_views

_INITIAL_CAPACITY = 64
_BLOCK_FROM_BYTES = 4 << 20  # below ~4 MB of embeddings one matmul is fastest
_BLOCK_BYTES = 256 << 10


def _encode_vector(v: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(v, dtype="<f4").tobytes()).decode("ascii")


def _position(value: Any) -> Vec3 | None:
    """A node's (x, y, z) read back from JSON, or None."""
    if value is None:
        return None
    x, y, z = (float(v) for v in value)
    return x, y, z


def _decode_vector(text: str, dim: int) -> np.ndarray:
    v = np.frombuffer(base64.b64decode(text), dtype="<f4")
    if v.shape != (dim,):
        raise ValueError(f"graph JSON: an embedding has {v.size} values, expected dim={dim}")
    return v.astype(np.float32)


class VisualGraphMemory:
    """Nodes (embedding, last visit, visit count) and undirected edges of consecutive steps."""

    def __init__(self, dim: int | None = None, capacity: int = _INITIAL_CAPACITY) -> None:
        self._dim = dim
        self._n = 0
        self._cap = max(1, capacity)
        self._emb: np.ndarray | None = (
            np.zeros((self._cap, dim), dtype=np.float32) if dim is not None else None
        )
        self._last_visit = np.zeros(self._cap, dtype=np.int64)
        self._visits = np.zeros(self._cap, dtype=np.int64)
        self._created = np.zeros(self._cap, dtype=np.int64)
        self._positions = np.full((self._cap, 3), np.nan, dtype=np.float64)
        self._edges: set[tuple[int, int]] = set()
        self._ring: np.ndarray | None = None  # [cap, 12, R] unit views, once a ring is stored
        self._ring_mean: np.ndarray | None = None  # [cap, R] unit mean view of each ring

    # -- size and storage ---------------------------------------------------------------------
    def __len__(self) -> int:
        return self._n

    @property
    def dim(self) -> int | None:
        return self._dim

    @property
    def ring_dim(self) -> int | None:
        """Width of each stored view of the rings; None when the nodes keep no ring."""
        return None if self._ring is None else int(self._ring.shape[2])

    def _grow(self, needed: int) -> None:
        if needed <= self._cap:
            return
        cap = self._cap
        while cap < needed:
            cap *= 2
        if self._emb is not None:
            emb = np.zeros((cap, self._emb.shape[1]), dtype=np.float32)
            emb[: self._n] = self._emb[: self._n]
            self._emb = emb
        for name in ("_last_visit", "_visits", "_created"):
            old = getattr(self, name)
            new = np.zeros(cap, dtype=old.dtype)
            new[: self._n] = old[: self._n]
            setattr(self, name, new)
        pos = np.full((cap, 3), np.nan, dtype=np.float64)
        pos[: self._n] = self._positions[: self._n]
        self._positions = pos
        if self._ring is not None and self._ring_mean is not None:
            ring = np.zeros((cap, *self._ring.shape[1:]), dtype=np.float32)
            ring[: self._n] = self._ring[: self._n]
            mean = np.zeros((cap, self._ring_mean.shape[1]), dtype=np.float32)
            mean[: self._n] = self._ring_mean[: self._n]
            self._ring, self._ring_mean = ring, mean
        self._cap = cap

    def _check_embedding(self, embedding: np.ndarray) -> np.ndarray:
        e = np.asarray(embedding, dtype=np.float32).reshape(-1)
        if self._dim is None:
            self._dim = int(e.shape[0])
            self._emb = np.zeros((self._cap, self._dim), dtype=np.float32)
        if e.shape[0] != self._dim:
            raise ValueError(f"embedding has dim {e.shape[0]}, the memory holds dim {self._dim}")
        return e

    def _check_ring(self, ring: np.ndarray | None) -> np.ndarray | None:
        """``ring`` as unit views; a ring exactly when the stored nodes have one."""
        if ring is None:
            if self._ring is not None:
                raise ValueError("this memory's nodes keep a ring of views: give ring=")
            return None
        r = np.asarray(ring, dtype=np.float32)
        if r.ndim != 2 or r.shape[0] != NUM_VIEWS or r.shape[1] == 0:
            raise ValueError(f"ring must be [12, R] (one row per view), got {r.shape}")
        if self._ring is None:
            if self._n:
                raise ValueError("this memory's nodes keep no ring; add rings from the start")
            self._ring = np.zeros((self._cap, NUM_VIEWS, r.shape[1]), dtype=np.float32)
            self._ring_mean = np.zeros((self._cap, r.shape[1]), dtype=np.float32)
        if r.shape[1] != self._ring.shape[2]:
            raise ValueError(
                f"ring views have dim {r.shape[1]}, the memory holds {self._ring.shape[2]}"
            )
        return unit_views(r)

    def _store_ring(self, node: int, ring: np.ndarray) -> None:
        assert self._ring is not None and self._ring_mean is not None
        self._ring[node] = ring
        self._ring_mean[node] = mean_view(ring)

    # -- nodes ----------------------------------------------------------------------------------
    def add_node(
        self,
        embedding: np.ndarray,
        step: int,
        position: Vec3 | None = None,
        ring: np.ndarray | None = None,
    ) -> int:
        """Store a new node visited once at ``step``; returns its id (0, 1, 2, ...).

        ``ring`` [12, R]: the place view by view, for :meth:`ring_similarities`.
        """
        e = self._check_embedding(embedding)
        r = self._check_ring(ring)
        self._grow(self._n + 1)
        i = self._n
        assert self._emb is not None
        self._emb[i] = e
        if r is not None:
            self._store_ring(i, r)
        self._last_visit[i] = step
        self._created[i] = step
        self._visits[i] = 1
        if position is not None:
            self._positions[i] = position
        self._n += 1
        return i

    def revisit(
        self,
        node: int,
        embedding: np.ndarray,
        step: int,
        momentum: float,
        position: Vec3 | None = None,
        ring: np.ndarray | None = None,
    ) -> None:
        """v <- Norm((1 - alpha) v + alpha e), tau <- step, c <- c + 1.

        ``ring`` (already aligned to the node's views) gets the same update view by view.
        ``position`` (plots only) is kept from the first visit: it marks where the place is.
        """
        self._check_node(node)
        e = self._check_embedding(embedding)
        r = self._check_ring(ring)
        assert self._emb is not None
        v = (1.0 - momentum) * self._emb[node] + momentum * e
        norm = float(np.linalg.norm(v))
        self._emb[node] = v / norm if norm > 0 else e
        if r is not None:
            assert self._ring is not None
            self._store_ring(node, unit_views((1.0 - momentum) * self._ring[node] + momentum * r))
        self._last_visit[node] = step
        self._visits[node] += 1
        if position is not None and math.isnan(self._positions[node, 0]):
            self._positions[node] = position  # a node keeps the position it was first seen at

    def _check_node(self, node: int) -> None:
        if not 0 <= node < self._n:
            raise IndexError(f"node {node} does not exist (memory has {self._n} nodes)")

    def embedding(self, node: int) -> np.ndarray:
        self._check_node(node)
        assert self._emb is not None
        return self._emb[node].copy()

    def embeddings(self) -> np.ndarray:
        """A read-only ``[n, D]`` view of the stored embeddings."""
        if self._emb is None:
            return np.zeros((0, 0), dtype=np.float32)
        view = self._emb[: self._n]
        view.flags.writeable = False  # a view: protects the store, not a copy
        return view

    def visit_count(self, node: int) -> int:
        self._check_node(node)
        return int(self._visits[node])

    def last_visit(self, node: int) -> int:
        self._check_node(node)
        return int(self._last_visit[node])

    def created_step(self, node: int) -> int:
        self._check_node(node)
        return int(self._created[node])

    def position(self, node: int) -> Vec3 | None:
        self._check_node(node)
        p = self._positions[node]
        return None if math.isnan(p[0]) else (float(p[0]), float(p[1]), float(p[2]))

    def visit_counts(self) -> np.ndarray:
        return self._visits[: self._n].copy()

    def ring(self, node: int) -> np.ndarray:
        """The node's ring ``[12, R]`` (unit views)."""
        self._check_node(node)
        if self._ring is None:
            raise ValueError("this memory's nodes keep no ring")
        return self._ring[node].copy()

    # -- similarity -----------------------------------------------------------------------------
    def similarities(self, queries: np.ndarray) -> np.ndarray:
        """Cosine similarities ``[n, q]`` of unit queries ``[q, D]`` (or ``[D]`` -> ``[n]``)
        against every node: one matmul over the contiguous embedding rows."""
        q = np.asarray(queries, dtype=np.float32)
        single = q.ndim == 1
        q2 = q[None, :] if single else q
        if self._emb is None or self._n == 0:
            out = np.zeros((0, q2.shape[0]), dtype=np.float32)
        else:
            if q2.shape[1] != self._dim:
                raise ValueError(f"query dim {q2.shape[1]} != memory dim {self._dim}")
            out = self._blocked_matmul(np.ascontiguousarray(q2.T))
        return out[:, 0] if single else out

    def ring_similarities(
        self, query: np.ndarray, weights: np.ndarray, *, shifts: bool = True, shortlist: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Aligned similarity ``[n]`` of the ring ``query`` [12, R] to every node's ring, and
        the best shift ``[n]`` (see :func:`himemvln.memory.ring.aligned_similarities`).

        With ``shortlist`` > 0 and more nodes than that, only the ``shortlist`` nodes whose
        mean view is nearest the query's are aligned; the others get -inf.
        """
        n = self._n
        if n == 0:
            return np.zeros(0, np.float32), np.zeros(0, np.int64)
        if self._ring is None or self._ring_mean is None:
            raise ValueError("this memory's nodes keep no ring")
        q = self._check_ring(query)
        assert q is not None
        rings = self._ring[:n]
        if shortlist <= 0 or n <= shortlist:
            return aligned_similarities(rings, q, weights, shifts)
        near = np.argpartition(-(self._ring_mean[:n] @ mean_view(q)), shortlist - 1)[:shortlist]
        sims = np.full(n, -np.inf, np.float32)
        best = np.zeros(n, np.int64)
        sims[near], best[near] = aligned_similarities(rings[near], q, weights, shifts)
        return sims, best

    def _blocked_matmul(self, qt: np.ndarray) -> np.ndarray:
        """``emb[:n] @ qt`` in row blocks of ~256 KB once the matrix outgrows the caches.

        A skinny product ([n, D] x [D, <=13]) is memory-bound, and OpenBLAS's small-N sgemm
        streams the big operand more than once; blocks that fit in L2 read it once (measured
        1.6x faster at 10,000 x 1280 on one thread).
        """
        assert self._emb is not None
        n, d = self._n, self._emb.shape[1]
        emb = self._emb[:n]
        if n * d * 4 <= _BLOCK_FROM_BYTES:
            return emb @ qt
        rows = max(16, _BLOCK_BYTES // (4 * d))
        out = np.empty((n, qt.shape[1]), dtype=np.float32)
        for start in range(0, n, rows):
            np.matmul(emb[start : start + rows], qt, out=out[start : start + rows])
        return out

    # -- edges ----------------------------------------------------------------------------------
    def add_edge(self, a: int, b: int) -> bool:
        """Join two nodes (undirected); self-loops are ignored. True when the edge is new."""
        self._check_node(a)
        self._check_node(b)
        if a == b:
            return False
        key = (min(a, b), max(a, b))
        if key in self._edges:
            return False
        self._edges.add(key)
        return True

    @property
    def edges(self) -> frozenset[tuple[int, int]]:
        return frozenset(self._edges)

    def neighbours(self, node: int) -> list[int]:
        self._check_node(node)
        return sorted({b if a == node else a for a, b in self._edges if node in (a, b)})

    # -- serialisation --------------------------------------------------------------------------
    def to_json(self, *, include_embeddings: bool = False) -> dict[str, Any]:
        """Nodes (id, created, last visit, visits, position or null) and sorted edges.

        Embeddings are off by default (a log line per step would carry n * D floats); with
        ``include_embeddings`` they travel as base64 little-endian float32, exact to the bit.
        """
        nodes: list[dict[str, Any]] = []
        for i in range(self._n):
            pos = self.position(i)
            node: dict[str, Any] = {
                "id": i,
                "created_step": int(self._created[i]),
                "last_visit": int(self._last_visit[i]),
                "visit_count": int(self._visits[i]),
                "position": list(pos) if pos is not None else None,
            }
            if include_embeddings and self._emb is not None:
                node["embedding_b64"] = _encode_vector(self._emb[i])
                if self._ring is not None:
                    node["ring_b64"] = _encode_vector(self._ring[i].reshape(-1))
            nodes.append(node)
        return {
            "dim": self._dim,
            "ring_dim": self.ring_dim,
            "num_nodes": self._n,
            "nodes": nodes,
            "edges": [list(e) for e in sorted(self._edges)],
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> VisualGraphMemory:
        """Rebuild a memory written by ``to_json(include_embeddings=True)``."""
        dim = data.get("dim")
        nodes: Iterable[Mapping[str, Any]] = data.get("nodes", [])
        nodes = list(nodes)
        ring_dim = data.get("ring_dim")
        if ring_dim is not None and any("ring_b64" not in n for n in nodes):
            raise ValueError("graph JSON: ring_dim is set but a node carries no 'ring_b64'")
        if nodes and (dim is None or any("embedding_b64" not in n for n in nodes)):
            raise ValueError(
                "graph JSON: nodes carry no 'embedding_b64'; write it with "
                "to_json(include_embeddings=True) to round-trip"
            )
        mem = cls(dim=int(dim) if dim is not None else None, capacity=max(len(nodes), 1))
        for expected, node in enumerate(nodes):
            if int(node["id"]) != expected:
                raise ValueError(f"graph JSON: node ids must be 0..n-1 in order, got {node['id']}")
            pos = node.get("position")
            ring = None
            if ring_dim is not None:
                flat = _decode_vector(str(node["ring_b64"]), NUM_VIEWS * int(ring_dim))
                ring = flat.reshape(NUM_VIEWS, int(ring_dim))
            # data["dim"] is set here: nodes without it were refused above
            i = mem.add_node(
                _decode_vector(str(node["embedding_b64"]), int(data["dim"])),
                int(node["created_step"]),
                _position(pos),
                ring,
            )
            if ring is not None:
                mem._store_ring(i, ring)  # exact to the bit, not normalised again
            mem._last_visit[i] = int(node["last_visit"])
            mem._visits[i] = int(node["visit_count"])
        for a, b in data.get("edges", []):
            mem.add_edge(int(a), int(b))
        return mem
