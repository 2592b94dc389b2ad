"""The HTTP API through a real uvicorn server on loopback and a real HTTP client."""

from __future__ import annotations

import io
import json
import math
import re
import threading
import time
import zipfile
from typing import Any

import httpx
import numpy as np
import pytest

from himemvln.core import MoveTo, Panorama, Pose
from himemvln.serve.client import (
    NavigatorClient,
    NavigatorServerError,
    panorama_files,
    panorama_npz,
)
from himemvln.serve.codec import encode_npz

INSTRUCTION = "Walk through the doorway into the living room and stop next to the sofa."
NPZ = {"Content-Type": "application/x-npz"}


def _episode(http: httpx.Client) -> str:
    r = http.post("/v1/episodes", json={"instruction": INSTRUCTION, "settings": {"seed": 3}})
    assert r.status_code == 201, r.text
    return str(r.json()["episode_id"])


def _state(http: httpx.Client, eid: str) -> dict[str, Any]:
    r = http.get(f"/v1/episodes/{eid}")
    assert r.status_code == 200, r.text
    return dict(r.json())


def test_full_episode(serve: Any, panorama: Panorama) -> None:
    with serve() as url, NavigatorClient(url) as client:
        health = client.health()
        assert health["status"] == "ok" and health["auth_required"] is False
        eid = client.create_episode(INSTRUCTION, seed=3)
        first = client.step(eid, panorama, pose=Pose((0.0, 0.0, 0.0), 0.0))
        assert first.step == 0 and not first.done
        assert isinstance(first.action, MoveTo)
        cands = first.raw["candidates"]
        assert cands and all(c["text"].startswith(f"[{c['id']}]") for c in cands)
        # The sim tagger read the semantic ids the NPZ carried: objects and rooms are named.
        assert first.raw["semantics"] is True and any("room" in c["text"] for c in cands)
        chosen = first.raw["decision"]["choice"]
        assert first.action.angle == pytest.approx(cands[chosen]["angle"], abs=1e-3)
        assert first.raw["globaler"]["enabled"] and first.raw["globaler"]["text"]
        assert first.raw["localer"]["enabled"] is False  # switched off in these tests
        assert first.raw["timings"]["agent_ms"] > 0
        client.executed(eid, first.action.angle, 0.5)  # cut short: half a metre
        second = client.step(eid, panorama, form="images")  # JPEG + PNG, no semantics
        assert second.step == 1 and second.raw["semantics"] is False
        named = {"fridge", "counter", "sofa", "tv", "plant", "kitchen", "living room"}
        for c in second.raw["candidates"]:  # no labels came: nothing is named by them
            assert not any(re.search(rf"\b{w}\b", c["text"]) for w in named), c["text"]
        state = client.episode(eid)
        assert state["status"] == "active" and state["live"] and state["steps"] == 2
        assert state["history"][0]["executed"]["travelled"] == 0.5
        assert state["awaiting_executed"] is isinstance(second.action, MoveTo)
        assert state["settings"]["seed"] == 3
        assert client.delete(eid)["status"] == "deleted"
        after = client.episode(eid)
        assert after["status"] == "deleted" and not after["live"] and after["steps"] == 2
        assert after["summary"]["counters"] is not None
        with pytest.raises(NavigatorServerError) as exc:
            client.step(eid, panorama)
        assert exc.value.status == 409 and exc.value.code == "not_active"
        assert client.delete(eid, purge=True)["purged"]
        with pytest.raises(NavigatorServerError) as exc:
            client.episode(eid)
        assert exc.value.status == 404


def _corrupt_view(panorama: Panorama) -> list[Any]:
    files = panorama_files(panorama)
    files[3] = ("rgb", ("rgb_3.jpg", b"\xff\xd8\xff\xe0 not really a jpeg", "image/jpeg"))
    return files


def _eight_bit_depth(panorama: Panorama) -> list[Any]:
    from PIL import Image

    files = panorama_files(panorama)
    buf = io.BytesIO()
    Image.fromarray(np.zeros((64, 64), np.uint8)).save(buf, format="PNG")
    files[12 + 5] = ("depth", ("depth_5.png", buf.getvalue(), "image/png"))
    return files


def _pickled(panorama: Panorama) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, rgb=panorama.rgb, depth=np.array([{"x": 1}], dtype=object))
    return buf.getvalue()


def _with_extra_member(panorama: Panorama) -> bytes:
    body = io.BytesIO(encode_npz(panorama.rgb, panorama.depth))
    with zipfile.ZipFile(body, "a") as zf:
        zf.writestr("payload.pkl", b"\x80\x04K\x01.")
    return body.getvalue()


def _arrays(rgb: np.ndarray, depth: np.ndarray, **kw: Any) -> bytes:
    return encode_npz(rgb, depth, **kw)


BAD_INPUTS: dict[str, tuple[int, str, Any]] = {
    # name: (status, words the message must contain, payload builder)
    "eleven views": (422, "12", lambda p: _arrays(p.rgb[:11], p.depth[:11])),
    "rgb dtype": (422, "uint8", lambda p: _arrays(p.rgb.astype(np.float32), p.depth)),
    "depth dtype": (422, "uint16", lambda p: _arrays(p.rgb, p.depth.astype(np.int32))),
    "negative depth": (422, "negative", lambda p: _arrays(p.rgb, p.depth - 1.0)),
    "nan depth": (
        422,
        "NaN",
        lambda p: _arrays(p.rgb, np.where(p.depth > 2, np.nan, p.depth).astype(np.float32)),
    ),
    "millimetres as float": (422, "millimetres", lambda p: _arrays(p.rgb, p.depth * 1000)),
    "tiny images": (422, "16-", lambda p: _arrays(p.rgb[:, :8, :8], p.depth[:, :8, :8])),
    "semantic shape": (
        422,
        "match",
        lambda p: _arrays(p.rgb, p.depth, semantic=p.semantic[:, :32]),
    ),
    "no depth": (422, "no 'depth'", lambda p: _no_depth(p)),
    "pickled objects": (422, "objects", _pickled),
    "extra member": (422, "unknown array", _with_extra_member),
    "not an npz": (422, "not an NPZ", lambda p: b"hello, server"),
    "bad meta": (
        422,
        "heading",
        lambda p: _arrays(p.rgb, p.depth, meta={"pose": {"position": [0, 0, 0]}}),
    ),
    "unknown meta key": (422, "colour", lambda p: _arrays(p.rgb, p.depth, meta={"colour": 1})),
    "labels without semantic": (
        422,
        "semantic",
        lambda p: _arrays(p.rgb, p.depth, meta={"labels": {"3": {"category": "sofa"}}}),
    ),
    "corrupt image": (422, "rgb[3]", _corrupt_view),
    "8-bit depth png": (422, "16-bit", _eight_bit_depth),
    "11 images": (422, "11 images", lambda p: panorama_files(p)[1:]),
}


def _no_depth(panorama: Panorama) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, rgb=panorama.rgb)
    return buf.getvalue()


def test_bad_inputs_get_4xx_and_leave_the_episode_usable(serve: Any, panorama: Panorama) -> None:
    with serve(max_request_bytes=1024 * 1024) as url, httpx.Client(base_url=url) as http:
        eid = _episode(http)
        step_url = f"/v1/episodes/{eid}/step"
        for name, (status, words, build) in BAD_INPUTS.items():
            body = build(panorama)
            if isinstance(body, list):
                r = http.post(step_url, files=body)
            else:
                r = http.post(step_url, content=body, headers=NPZ)
            assert r.status_code == status, (name, r.text)
            assert words in r.json()["detail"], (name, r.json())
        over = http.post(step_url, content=b"\0" * (2 * 1024 * 1024), headers=NPZ)
        assert over.status_code == 413 and "limit" in over.json()["detail"]
        text = http.post(step_url, content=b"{}", headers={"Content-Type": "application/json"})
        assert text.status_code == 415
        missing = http.post("/v1/episodes", json={"settings": {"seed": 1}})
        assert missing.status_code == 422 and "instruction" in missing.json()["detail"]
        assert http.post(f"/v1/episodes/{eid}/executed", json={"turned": 1.0}).status_code == 422
        unknown = http.post(f"/v1/episodes/{'0' * 32}/step", content=b"x", headers=NPZ)
        assert unknown.status_code == 404
        assert http.get("/v1/episodes/not-an-id").status_code == 422
        # Nothing above touched the episode: no step taken, and a good step is step 0.
        assert _state(http, eid)["steps"] == 0
        good = http.post(step_url, content=panorama_npz(panorama), headers=NPZ)
        assert good.status_code == 200, good.text
        assert good.json()["step"] == 0
        bad_after = http.post(step_url, content=BAD_INPUTS["rgb dtype"][2](panorama), headers=NPZ)
        assert bad_after.status_code == 422
        state = _state(http, eid)
        assert state["steps"] == 1 and state["awaiting_executed"] == (
            good.json()["action"]["type"] == "move_to"
        )


def test_executed_and_retries_follow_the_step_index(serve: Any, panorama: Panorama) -> None:
    with serve() as url, httpx.Client(base_url=url) as http:
        eid = _episode(http)
        step_url = f"/v1/episodes/{eid}/step"
        no_move = http.post(f"/v1/episodes/{eid}/executed", json={"turned": 0, "travelled": 0})
        assert no_move.status_code == 409 and no_move.json()["code"] == "no_pending_move"
        first = http.post(step_url, content=panorama_npz(panorama, step=0), headers=NPZ).json()
        again = http.post(step_url, content=panorama_npz(panorama, step=0), headers=NPZ).json()
        assert again["replayed"] and again["action"] == first["action"]
        skip = http.post(step_url, content=panorama_npz(panorama, step=5), headers=NPZ)
        assert skip.status_code == 409 and skip.json()["code"] == "step_mismatch"
        # No report: the next step counts the move as executed in full.
        http.post(step_url, content=panorama_npz(panorama, step=1), headers=NPZ).raise_for_status()
        history = _state(http, eid)["history"]
        assert len(history) == 2
        if first["action"]["type"] == "move_to":
            assert history[0]["executed_assumed"] is True
            assert history[0]["executed"]["travelled"] == pytest.approx(
                first["action"]["forward_steps"] * 0.25
            )


def _server_timing(header: str) -> dict[str, float]:
    parts = (item.strip().split(";dur=") for item in header.split(","))
    return {name: float(value) for name, value in parts}


def test_a_step_reply_carries_its_server_timing(serve: Any, panorama: Panorama) -> None:
    """Server-Timing covers the whole step: its ``server`` holds everything after the body
    was read but the queue and the agent, so it includes the reply's own ``server_ms`` and
    the log write after it; a replayed step did no agent work."""
    with serve() as url, httpx.Client(base_url=url) as http:
        eid = _episode(http)
        step_url = f"/v1/episodes/{eid}/step"
        r = http.post(step_url, content=panorama_npz(panorama, step=0), headers=NPZ)
        timing, t = _server_timing(r.headers["server-timing"]), r.json()["timings"]
        assert list(timing) == ["read", "queue", "agent", "server", "total"]
        assert timing["agent"] == pytest.approx(t["agent_ms"], abs=1e-3) and t["agent_ms"] > 0
        assert timing["queue"] == pytest.approx(t["queue_ms"], abs=1e-3)
        assert timing["read"] == pytest.approx(t["read_ms"], abs=1e-3)
        assert timing["server"] >= t["server_ms"] - 1e-3
        parts = timing["read"] + timing["queue"] + timing["agent"] + timing["server"]
        assert timing["total"] == pytest.approx(parts, abs=1e-2)
        assert timing["total"] >= t["total_ms"]
        again = http.post(step_url, content=panorama_npz(panorama, step=0), headers=NPZ)
        replayed = _server_timing(again.headers["server-timing"])
        assert again.json()["replayed"] and replayed["agent"] == 0.0
        failed = http.post(step_url, content=b"not an npz", headers=NPZ)
        assert failed.status_code == 422 and "server-timing" not in failed.headers


class _SlowNavigator:
    """The heuristic navigator, held at ``decide`` until released."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.name = "slow"
        self.entered = threading.Event()
        self.release = threading.Event()

    @property
    def llm(self) -> Any:
        return None

    def reset(self, ctx: Any) -> None:
        self.inner.reset(ctx)

    def decide(self, step: Any) -> Any:
        self.entered.set()
        assert self.release.wait(30), "the test never released the navigator"
        return self.inner.decide(step)

    def __deepcopy__(self, memo: dict[int, Any]) -> _SlowNavigator:
        return self  # checkpoints share the test double (its events are the test's)


class _OneAgent:
    """An agent source handing out one prepared agent (checkpoints as the server's)."""

    def __init__(self, models: Any, agent: Any) -> None:
        self.models, self.agent = models, agent

    def new_agent(self) -> Any:
        return self.agent

    def checkpoint(self, agent: Any) -> Any:
        return self.models.checkpoint(agent)


def test_concurrent_step_gets_409(serve: Any, panorama: Panorama, shared_models: Any) -> None:
    agent = shared_models.new_agent()
    slow = _SlowNavigator(agent.navigator)
    agent.navigator = slow
    agents = _OneAgent(shared_models, agent)
    # Two decision slots at least: the held step keeps one, the second step needs another.
    with (
        serve(agents=agents, max_concurrent_steps=2) as url,
        httpx.Client(base_url=url, timeout=60) as http,
    ):
        eid = _episode(http)
        step_url = f"/v1/episodes/{eid}/step"
        body = panorama_npz(panorama)
        result: dict[str, Any] = {}
        first = threading.Thread(
            target=lambda: result.update(r=http.post(step_url, content=body, headers=NPZ))
        )
        first.start()
        assert slow.entered.wait(30)
        second = http.post(step_url, content=body, headers=NPZ)
        report = http.post(f"/v1/episodes/{eid}/executed", json={"turned": 0, "travelled": 0})
        deleted = http.delete(f"/v1/episodes/{eid}")
        assert http.get("/health").status_code == 200  # the event loop is not blocked
        slow.release.set()
        first.join(60)
        assert second.status_code == 409 and second.json()["code"] == "busy"
        assert report.status_code == 409 and deleted.status_code == 409
        assert result["r"].status_code == 200 and result["r"].json()["step"] == 0
        assert _state(http, eid)["steps"] == 1


def test_token_enforced_when_configured(
    serve: Any, panorama: Panorama, monkeypatch: pytest.MonkeyPatch
) -> None:
    token = "s3cret-token-for-the-tests-0123456789"
    monkeypatch.setenv("HIMEMVLN_TEST_TOKEN", token)
    with serve(token_env="HIMEMVLN_TEST_TOKEN") as url:
        with httpx.Client(base_url=url) as http:
            assert http.get("/health").json()["auth_required"] is True
            r = http.post("/v1/episodes", json={"instruction": INSTRUCTION})
            assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
            wrong = {"Authorization": "Bearer not-the-token"}
            assert (
                http.post("/v1/episodes", json={"instruction": "x"}, headers=wrong).status_code
                == 401
            )
        with NavigatorClient(url, token_env="HIMEMVLN_TEST_TOKEN") as client:
            eid = client.create_episode(INSTRUCTION)
            assert client.step(eid, panorama).step == 0


def test_restart_keeps_the_logs(serve: Any, panorama: Panorama) -> None:
    with serve() as url, NavigatorClient(url) as client:
        eid = client.create_episode(INSTRUCTION)
        replies = [client.step(eid, panorama) for _ in range(2)]
        before = client.episode(eid, records=True)
    with serve() as url, NavigatorClient(url) as client:  # a new process's worth of state
        after = client.episode(eid, records=True)
        assert after["status"] == "interrupted" and not after["live"]
        assert [h["response"]["action"] for h in after["history"]] == [
            dict(r.raw["action"]) for r in replies
        ]
        assert after["history"] == before["history"]
        assert after["history"][0]["record"]["candidates"]  # the agent's full record
        with pytest.raises(NavigatorServerError) as exc:
            client.step(eid, panorama)
        assert exc.value.status == 409
        assert client.health()["active_episodes"] == 0


def test_idle_episodes_expire(serve: Any, panorama: Panorama) -> None:
    with serve(idle_timeout_s=0.2) as url, NavigatorClient(url) as client:
        eid = client.create_episode(INSTRUCTION)
        deadline = time.monotonic() + 20
        while client.episode(eid)["status"] == "active" and time.monotonic() < deadline:
            time.sleep(0.1)
        assert client.episode(eid)["status"] == "expired"
        with pytest.raises(NavigatorServerError):
            client.step(eid, panorama)


def test_too_many_episodes(serve: Any) -> None:
    with serve(max_episodes=1) as url, httpx.Client(base_url=url) as http:
        eid = _episode(http)
        r = http.post("/v1/episodes", json={"instruction": INSTRUCTION})
        assert r.status_code == 503 and r.json()["code"] == "too_many_episodes"
        http.delete(f"/v1/episodes/{eid}").raise_for_status()
        _episode(http)  # the slot (and its agent) is free again


def test_openapi_documents_the_endpoints(serve: Any) -> None:
    with serve() as url, httpx.Client(base_url=url) as http:
        spec = http.get("/openapi.json").json()
        assert {
            "/v1/episodes",
            "/v1/episodes/{episode_id}/step",
            "/health",
            "/v1/episodes/{episode_id}/executed",
            "/v1/episodes/{episode_id}",
        } <= set(spec["paths"])
        body = spec["paths"]["/v1/episodes/{episode_id}/step"]["post"]["requestBody"]["content"]
        assert {"application/x-npz", "multipart/form-data"} <= set(body)
        # JSON bodies are parsed by the routes themselves (off the event loop), still documented
        create = spec["paths"]["/v1/episodes"]["post"]["requestBody"]["content"]
        schema = create["application/json"]["schema"]
        assert "instruction" in schema["required"]
        ref = schema["properties"]["settings"]["$ref"].rsplit("/", 1)[1]
        assert ref in spec["components"]["schemas"]
        executed = spec["paths"]["/v1/episodes/{episode_id}/executed"]["post"]["requestBody"]
        assert {"turned", "travelled"} <= set(
            executed["content"]["application/json"]["schema"]["properties"]
        )
        assert http.get("/docs").status_code == 200


def test_log_is_jsonl_with_every_event(serve: Any, panorama: Panorama, tmp_path: Any) -> None:
    with serve() as url, NavigatorClient(url) as client:
        eid = client.create_episode(INSTRUCTION)
        reply = client.step(eid, panorama)
        if isinstance(reply.action, MoveTo):
            client.executed(eid, reply.action.angle, 0.25)
        client.delete(eid)
    lines = [json.loads(x) for x in (tmp_path / "logs" / f"{eid}.jsonl").read_text().splitlines()]
    events = [line["event"] for line in lines]
    assert events[0] == "start" and events[-1] == "end" and "step" in events
    assert lines[-1]["reason"] == "deleted"
    assert not math.isnan(lines[events.index("step")]["response"]["timings"]["total_ms"])
