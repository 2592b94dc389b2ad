"""``NavigatorClient`` retries: transport errors, 5xx and 'busy' are retried, 4xx are not."""

from __future__ import annotations

import json
from typing import Any

import httpx
import pytest

from himemvln.core import Panorama, Stop
from himemvln.serve.client import NavigatorClient, NavigatorServerError

REPLY = {
    "episode_id": "e" * 32,
    "step": 0,
    "action": {"type": "stop"},
    "done": True,
    "end_reason": "stopped",
    "candidates": [],
    "reasoning": {},
}


def _client(responses: list[Any], seen: list[httpx.Request]) -> NavigatorClient:
    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        item = responses.pop(0)
        if isinstance(item, Exception):
            raise item
        status, body = item
        return httpx.Response(status, json=body)

    return NavigatorClient(
        "http://server",
        transport=httpx.MockTransport(handler),
        token="t" * 20,
        retries=2,
        backoff_s=0.0,
    )


def test_step_retries_and_sends_its_index(panorama: Panorama) -> None:
    seen: list[httpx.Request] = []
    client = _client(
        [httpx.ReadTimeout("slow"), (409, {"code": "busy", "detail": "wait"}), (200, REPLY)], seen
    )
    reply = client.step("e" * 32, panorama, step=0)
    assert isinstance(reply.action, Stop) and reply.done and len(seen) == 3
    assert seen[0].headers["authorization"] == "Bearer " + "t" * 20
    assert seen[0].headers["content-type"] == "application/x-npz"
    assert seen[0].content == seen[2].content  # the same request, step index included


def test_client_errors_are_not_retried(panorama: Panorama) -> None:
    seen: list[httpx.Request] = []
    client = _client([(422, {"code": "bad_payload", "detail": "rgb: dtype float32"})], seen)
    with pytest.raises(NavigatorServerError, match="rgb: dtype float32") as exc:
        client.step("e" * 32, panorama)
    assert exc.value.status == 422 and exc.value.code == "bad_payload" and len(seen) == 1


def test_retries_run_out() -> None:
    seen: list[httpx.Request] = []
    client = _client([(503, {"code": "too_many_episodes", "detail": "full"})] * 3, seen)
    with pytest.raises(NavigatorServerError, match="503"):
        client.episode("e" * 32)
    assert len(seen) == 3


def test_create_is_retried_only_when_never_sent() -> None:
    seen: list[httpx.Request] = []
    client = _client([httpx.ConnectError("refused"), (201, {"episode_id": "a" * 32})], seen)
    assert client.create_episode("go", seed=4) == "a" * 32
    assert json.loads(seen[-1].content)["settings"]["seed"] == 4
    client = _client([httpx.ReadTimeout("maybe created")], seen)
    with pytest.raises(NavigatorServerError, match="ReadTimeout"):
        client.create_episode("go")
