"""Several LLM endpoints for one run: each worker is pinned to one, a dead one hands its
workers to the others.

Pinning: the live endpoint with the fewest pinned workers (round robin), or, when every live
endpoint reports its queue (vLLM's ``/metrics``: requests running + waiting), the least loaded.
An endpoint is dead when it refuses connections; an HTTP answer of any kind means it is alive
and the error is the episode's, under the LLM client's failure rules.
"""

from __future__ import annotations

import logging
import re
from urllib.parse import urlsplit, urlunsplit

import httpx

log = logging.getLogger(__name__)

PROBE_TIMEOUT_S = 5.0
_VLLM_QUEUE = re.compile(r"^vllm:num_requests_(?:running|waiting)\{[^}]*\}\s+([0-9.eE+-]+)", re.M)


def server_load(url: str, timeout_s: float = 2.0) -> float | None:
    """Requests the server reports running or waiting (vLLM's ``/metrics``); None if it
    does not report them."""
    parts = urlsplit(url)
    metrics = urlunsplit((parts.scheme, parts.netloc, "/metrics", "", ""))
    try:
        reply = httpx.get(metrics, timeout=timeout_s)
    except httpx.HTTPError:
        return None
    if reply.status_code != 200:
        return None
    values = _VLLM_QUEUE.findall(reply.text)
    return sum(float(v) for v in values) if values else None


def is_reachable(url: str, timeout_s: float = PROBE_TIMEOUT_S) -> bool:
    """False when the server cannot be reached at all (refused, unresolvable, no answer)."""
    try:
        httpx.get(url.rstrip("/") + "/models", timeout=timeout_s)
    except httpx.HTTPError:
        return False
    return True


class EndpointPool:
    """The run's endpoints, which are alive, and how many workers each has pinned."""

    def __init__(self, urls: list[str]) -> None:
        self.urls = list(urls)
        self.pinned = {url: 0 for url in self.urls}
        self.dead: set[str] = set()

    def live(self) -> list[str]:
        return [url for url in self.urls if url not in self.dead]

    def assign(self) -> str:
        """The endpoint a new worker is pinned to (and count it)."""
        live = self.live()
        if not live:
            raise RuntimeError("no live LLM endpoint to pin a worker to")
        loads = {url: server_load(url) for url in live} if len(live) > 1 else {}
        reported = bool(loads) and all(load is not None for load in loads.values())
        order = {url: i for i, url in enumerate(live)}

        def key(url: str) -> tuple[float, int, int]:
            load = float(loads[url] or 0.0) if reported else 0.0
            return (load, self.pinned[url], order[url])

        url = min(live, key=key)
        self.pinned[url] += 1
        return url

    def release(self, url: str) -> None:
        self.pinned[url] = max(0, self.pinned[url] - 1)

    def check_dead(self, url: str) -> bool:
        """After an LLM error on ``url``: is the endpoint down? (marks it dead if so)."""
        if url in self.dead:
            return True
        if is_reachable(url):
            return False
        self.dead.add(url)
        log.warning(
            "LLM endpoint %s is down; its workers move to %s",
            url,
            ", ".join(self.live()) or "(none left)",
        )
        return True
