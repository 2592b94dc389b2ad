"""The image-encoder contract: views -> L2-normalised embeddings, one batch per panorama.

The memory compares views by cosine similarity, so every encoder returns unit vectors; the
12 views of a panorama go through in one batch because per-image calls cost 12 model
invocations on a CPU.
"""

from __future__ import annotations

import os
from functools import lru_cache
from typing import Protocol, runtime_checkable

import numpy as np

from himemvln.errors import ConfigError


@runtime_checkable
class ImageEncoder(Protocol):
    """``encode(images uint8 [N, H, W, 3]) -> float32 [N, dim]``, rows of unit norm."""

    dim: int

    def encode(self, images: np.ndarray) -> np.ndarray: ...


def check_images(images: np.ndarray, who: str) -> np.ndarray:
    """Validate an image batch (a single [H, W, 3] image becomes a batch of one)."""
    if images.ndim == 3:
        images = images[None]
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ConfigError(f"{who}.encode: images must be [N, H, W, 3], got {images.shape}")
    if images.dtype != np.uint8:
        raise ConfigError(f"{who}.encode: images must be uint8, got {images.dtype}")
    return images


def l2_normalise(x: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(x, axis=1, keepdims=True)
    return (x / np.maximum(norms, 1e-12)).astype(np.float32)


@lru_cache(maxsize=4)
def orthogonal_projection(dim_in: int, dim_out: int, seed: int) -> np.ndarray:
    """A fixed [dim_in, dim_out] matrix with orthonormal columns, reproducible from ``seed``.

    A random orthogonal map keeps cosine similarities close to the originals (Johnson-
    Lindenstrauss) while shrinking the memory's per-node storage.
    """
    if dim_out > dim_in:
        raise ConfigError(f"projection to {dim_out} dims from {dim_in}: it can only shrink")
    rng = np.random.default_rng(seed)
    q, r = np.linalg.qr(rng.standard_normal((dim_in, dim_out)))
    out = (q * np.sign(np.diag(r))[None, :]).astype(np.float32)
    out.setflags(write=False)  # cached and shared: nobody may modify it
    return out


def usable_cpus() -> int:
    """The CPUs this process may run on (a container's limit, not the machine's cores)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def configure_threads(threads: int | None) -> int:
    """Set torch's intra-op threads: ``threads``, else at most the CPUs this process may use,
    and flush denormals to zero (both process-wide torch settings, fit for inference).

    torch defaults to the machine's physical cores even inside a CPU-limited container, which
    oversubscribes and slows every matmul.
    """
    import torch

    n = threads if threads is not None else max(1, min(torch.get_num_threads(), usable_cpus()))
    if n != torch.get_num_threads():
        torch.set_num_threads(n)
    # Rendered and real views have flat regions whose activations decay into denormal floats,
    # which x86 CPUs process 10-100x slower: flushing them to zero made a 12-view batch 3-4x
    # faster here, with no visible change in the embeddings (they are ~1e-38).
    torch.set_flush_denormal(True)
    return n
