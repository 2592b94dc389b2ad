"""The Localer's priority words and their ranks: one vocabulary that memory (which writes the
words) and the navigator (which ranks them when no number comes with them) both import."""

from __future__ import annotations

from collections.abc import Mapping

PRIORITY_RANKS: Mapping[str, float] = {"high": 1.0, "normal": 0.5, "low": 0.0}
PRIORITY_WORDS: tuple[str, ...] = tuple(PRIORITY_RANKS)


def priority_word(priority: float, *, high: float, low: float) -> str:
    """ "high" when ``priority >= high``, "low" when ``priority < low``, else "normal"."""
    if priority >= high:
        return "high"
    if priority < low:
        return "low"
    return "normal"
