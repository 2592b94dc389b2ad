"""Image encoders: views -> L2-normalised embeddings (torch is imported only when built)."""

from himemvln.perception.encoders.base import ImageEncoder, l2_normalise, orthogonal_projection

__all__ = ["ImageEncoder", "l2_normalise", "orthogonal_projection"]
