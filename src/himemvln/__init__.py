"""HiMemVLN: zero-shot VLN-CE with a hierarchical memory (Short-Term Localer, Long-Term Globaler)."""

__version__ = "0.1.0"
