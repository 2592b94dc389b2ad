"""Helpers shared by the robot-server tests."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def alone_then_together(play: Callable[[int], T], n: int) -> tuple[list[T], list[T | None]]:
    """Episodes ``0..n-1`` played one after another, then all ``n`` at once (threads released
    together by a barrier): what a test of concurrent sessions compares."""
    alone = [play(i) for i in range(n)]
    together: list[T | None] = [None] * n
    start = threading.Barrier(n)

    def worker(i: int) -> None:
        start.wait(timeout=60)
        together[i] = play(i)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300)
    return alone, together
