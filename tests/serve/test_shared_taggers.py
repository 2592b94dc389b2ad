"""The taggers of a robot server's sessions under concurrency.

The VLM tagger runs against a scripted vision server on loopback (a test double over real HTTP)
whose answers depend only on the request, so a session's decisions do not depend on what the
other sessions do at the same time. The RAM tagger's package and weights are not installable
here: a stand-in ``ram`` package (a test double) checks that its model runs one call at a time.
"""

from __future__ import annotations

import copy
import hashlib
import json
import sys
import threading
import time
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from serve_helpers import alone_then_together

from himemvln.core import Observation, Panorama, Pose
from himemvln.eval.config import load_config
from himemvln.serve.agents import SharedModels
from himemvln.serve.client import panorama_npz
from scripted_server import Reply, ScriptedServer, json_answer

INSTRUCTIONS = (
    "Walk through the doorway into the living room and stop next to the sofa.",
    "Turn around and stop at the fridge.",
    "Go past the plant and stop by the tv.",
    "Walk down the long hallway and stop at the grand piano.",
)
OBJECTS = ("fridge", "sofa", "lamp", "plant", "tv", "chair", "table", "piano")
POSITIONS = ("left", "ahead", "right")


def _digest(text: str) -> int:
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16)


def _text_and_images(body: dict[str, Any]) -> tuple[str, list[str]]:
    texts, images = [], []
    for message in body.get("messages", []):
        content = message.get("content")
        parts = content if isinstance(content, list) else [{"type": "text", "text": content}]
        for part in parts:
            if part.get("type") == "image_url":
                images.append(part["image_url"]["url"])
            else:
                texts.append(str(part.get("text", "")))
    return "\n".join(texts), images


def _vision_answer(body: dict[str, Any]) -> Reply:
    """Objects that depend on the image alone; decisions that depend on the prompt alone."""
    text, images = _text_and_images(body)
    if images:
        h = _digest(images[0])
        objects = [
            {
                "name": OBJECTS[(h >> (3 * k)) % len(OBJECTS)],
                "position": POSITIONS[(h >> (3 * k + 1)) % 3],
            }
            for k in range(3)
        ]
        return Reply(json.dumps({"room": "kitchen" if h % 2 else None, "objects": objects}))
    if '{"ok": true}' in text:  # the negotiation probe
        return Reply('{"ok": true}')
    return Reply(json_answer(_digest(text) % 3))


def _decision(reply: dict[str, Any]) -> dict[str, Any]:
    """A reply without what depends on timing (the LLM's latency among it)."""
    out = {k: v for k, v in reply.items() if k not in ("timings", "episode_id", "replayed")}
    out["decision"] = {k: v for k, v in reply["decision"].items() if k != "llm_latency_s"}
    return out


@pytest.fixture(scope="module")
def vision_server() -> Iterator[ScriptedServer]:
    with ScriptedServer(respond=_vision_answer) as server:
        yield server


@pytest.fixture(scope="module")
def vlm_models(vision_server: ScriptedServer) -> SharedModels:
    return SharedModels.load(
        load_config(
            None,
            [
                "localer.enabled=false",
                "navigator.kind=llm",
                f"navigator.url={vision_server.url}",
                "describer.tagger=vlm",
            ],
        )
    )


@pytest.fixture(scope="module")
def panoramas() -> list[Panorama]:
    from himemvln.perception.synthetic import demo_scene, render_panorama

    scene = demo_scene()
    spots = ((0.0, 0.0, 0.0), (0.0, -1.0, 0.4), (0.5, -2.5, 6.0), (-1.0, -4.0, 0.8))
    return [render_panorama(scene, (x, z), h, rgb_size=64, depth_size=64) for x, z, h in spots]


def test_each_session_has_its_own_vlm_tagger_on_its_own_client(
    vlm_models: SharedModels, vision_server: ScriptedServer, panoramas: list[Panorama]
) -> None:
    a, b = vlm_models.new_agent(), vlm_models.new_agent()
    assert a.tagger is not b.tagger  # each its own per-panorama cache
    a.start("ep-a", INSTRUCTIONS[0])
    before = len(vision_server.chat_requests())
    a.act(Observation(panoramas[0], INSTRUCTIONS[0], Pose((0.0, 0.0, 0.0), 0.0), 0))
    sent = vision_server.chat_requests()[before:]
    tagger_calls = sum(bool(_text_and_images(r.body or {})[1]) for r in sent)
    usage = a.episode_log().llm_usage
    assert usage is not None and tagger_calls > 0
    # The tagger's calls count in the session's own LLM use, as in an evaluation.
    assert usage.calls == len(sent)
    assert a.episode_log().steps[-1].candidates[0].text  # described from the VLM's objects


def test_concurrent_vlm_sessions_decide_as_alone(
    serve: Any, vlm_models: SharedModels, panoramas: list[Panorama]
) -> None:
    def play(url: str, i: int) -> list[Any]:
        replies = []
        with httpx.Client(base_url=url, timeout=120) as http:
            r = http.post("/v1/episodes", json={"instruction": INSTRUCTIONS[i]})
            assert r.status_code == 201, r.text
            eid = r.json()["episode_id"]
            for k in range(3):
                body = panorama_npz(panoramas[(i + k) % len(panoramas)], step=k)
                step = http.post(
                    f"/v1/episodes/{eid}/step",
                    content=body,
                    headers={"Content-Type": "application/x-npz"},
                )
                assert step.status_code == 200, step.text
                reply = step.json()
                replies.append(_decision(reply))
                if reply["done"]:
                    break
        return replies

    with serve(agents=vlm_models, max_concurrent_steps=4) as url:
        alone, together = alone_then_together(lambda i: play(url, i), 4)
    texts = {c["text"] for run in alone for reply in run for c in reply["candidates"]}
    assert any(name in text for text in texts for name in OBJECTS)  # the VLM's objects show
    assert together == alone


# -- RAM: one inference at a time --------------------------------------------------------------
class _OneAtATime:
    """A stand-in RAM model call that records how many calls overlap."""

    def __init__(self) -> None:
        self.inside = self.most = 0
        self.lock = threading.Lock()

    def __call__(self, image: Any, model: Any) -> tuple[str, str]:
        with self.lock:
            self.inside += 1
            self.most = max(self.most, self.inside)
        time.sleep(0.02)  # widens the window in which a second call could enter
        with self.lock:
            self.inside -= 1
        return "kitchen | fridge | chair", ""


@pytest.fixture
def stand_in_ram(monkeypatch: pytest.MonkeyPatch) -> _OneAtATime:
    torch = pytest.importorskip("torch")
    inference = _OneAtATime()
    ram = types.ModuleType("ram")
    models = types.ModuleType("ram.models")
    models.ram_plus = lambda **kwargs: torch.nn.Identity()  # type: ignore[attr-defined]
    ram.models = models  # type: ignore[attr-defined]
    ram.get_transform = lambda image_size: lambda image: torch.zeros(3, 4, 4)  # type: ignore[attr-defined]
    ram.inference_ram = inference  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "ram", ram)
    monkeypatch.setitem(sys.modules, "ram.models", models)
    return inference


def test_a_shared_ram_tagger_runs_its_model_one_call_at_a_time(
    stand_in_ram: _OneAtATime, tmp_path: Path, panoramas: list[Panorama]
) -> None:
    from himemvln.perception.describe.taggers import RAMTagger

    checkpoint = tmp_path / "ram_plus.pth"
    checkpoint.write_bytes(b"weights")
    shared = RAMTagger(checkpoint)
    results: list[Any] = []

    def session(view: int) -> None:  # each session's copy, as the server makes them
        results.append(copy.copy(shared).tag(panoramas[0], view))

    threads = [threading.Thread(target=session, args=(v,)) for v in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len(results) == 6 and stand_in_ram.most == 1
    assert all(
        r.room == "kitchen" and [o.category for o in r.objects] == ["fridge", "chair"]
        for r in results
    )
