"""The server as an attacker and a flaky robot meet it: a real uvicorn server on loopback.

Raw sockets send exactly the bytes a test needs (half a request, a body that stops); every
wait is bounded by a socket timeout or a loop with a deadline, and nothing asserts a time.
"""

from __future__ import annotations

import json
import logging
import shutil
import socket
import threading
import time
from typing import Any
from urllib.parse import urlsplit

import httpx
import pytest
from serve_helpers import alone_then_together

from himemvln.core import Panorama, Pose
from himemvln.serve.client import panorama_npz

INSTRUCTION = "Walk through the doorway into the living room and stop next to the sofa."
FAR_INSTRUCTION = "Walk down the long hallway and stop at the grand piano."
NPZ = {"Content-Type": "application/x-npz"}
TOKEN = "a-test-token-of-some-length-0123456789"
BIG = 32 * 1024 * 1024
WAIT_S = 20.0  # the longest any socket read here may block


# -- raw HTTP -----------------------------------------------------------------------------------
def _connect(url: str) -> socket.socket:
    parts = urlsplit(url)
    sock = socket.create_connection((parts.hostname, parts.port), timeout=WAIT_S)
    return sock


def _head(method: str, path: str, url: str, **headers: str) -> bytes:
    host = urlsplit(url).netloc
    lines = [f"{method} {path} HTTP/1.1", f"Host: {host}"]
    lines += [f"{k.replace('_', '-')}: {v}" for k, v in headers.items()]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def _response(sock: socket.socket) -> tuple[int, dict[str, str], bytes]:
    """One HTTP response read off the socket (status, headers, body)."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        assert chunk, f"the server closed the connection without a response: {data!r}"
        data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    headers = {k.lower(): v.strip() for k, _, v in (x.partition(":") for x in lines[1:])}
    length = int(headers.get("content-length", "0"))
    while len(body) < length:
        chunk = sock.recv(65536)
        assert chunk, "the server closed the connection mid-response"
        body += chunk
    return status, headers, body[:length]


def _closed(sock: socket.socket) -> bool:
    """Whether the server closes the connection (read until EOF, at most WAIT_S per read)."""
    try:
        while True:
            chunk = sock.recv(65536)
            if not chunk:
                return True
    except TimeoutError:
        return False
    except ConnectionResetError:
        return True


def _episode(http: httpx.Client) -> str:
    r = http.post("/v1/episodes", json={"instruction": INSTRUCTION})
    assert r.status_code == 201, r.text
    return str(r.json()["episode_id"])


def _panoramas() -> list[Panorama]:
    from himemvln.perception.synthetic import demo_scene, render_panorama

    scene = demo_scene()
    spots = ((0.0, 0.0, 0.0), (0.0, -1.0, 0.4), (0.5, -2.5, 6.0), (-1.0, -4.0, 0.8))
    return [render_panorama(scene, (x, z), h, rgb_size=64, depth_size=64) for x, z, h in spots]


@pytest.fixture(scope="module")
def panoramas() -> list[Panorama]:
    return _panoramas()


def _decision(reply: dict[str, Any]) -> dict[str, Any]:
    """A reply without what depends on timing."""
    return {k: v for k, v in reply.items() if k not in ("timings", "episode_id", "replayed")}


# -- authentication and the cheap checks come before the body ------------------------------------
@pytest.mark.parametrize(
    "path", ["/v1/episodes", f"/v1/episodes/{'a' * 32}/step", f"/v1/episodes/{'a' * 32}/executed"]
)
def test_wrong_token_answered_before_any_body_byte(
    serve: Any, monkeypatch: pytest.MonkeyPatch, path: str
) -> None:
    monkeypatch.setenv("HIMEMVLN_TEST_TOKEN", TOKEN)
    with serve(token_env="HIMEMVLN_TEST_TOKEN") as url:
        sock = _connect(url)
        kind = "application/x-npz" if path.endswith("/step") else "application/json"
        # The head announces 32 MiB; not one byte of it is sent, yet the answer comes.
        sock.sendall(
            _head(
                "POST",
                path,
                url,
                Content_Type=kind,
                Content_Length=str(BIG),
                Authorization="Bearer wrong-token",
            )
        )
        status, headers, body = _response(sock)
        sock.close()
        assert status == 401 and headers["www-authenticate"] == "Bearer"
        assert json.loads(body)["code"] == "unauthorized"
        with httpx.Client(base_url=url) as http:
            assert http.get("/health").status_code == 200


def test_a_whole_big_body_with_a_wrong_token_is_refused_and_health_answers(
    serve: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HIMEMVLN_TEST_TOKEN", TOKEN)
    with serve(token_env="HIMEMVLN_TEST_TOKEN") as url, httpx.Client(base_url=url) as http:
        r = http.post(
            "/v1/episodes",
            content=b"{" * BIG,
            headers={"Content-Type": "application/json", "Authorization": "Bearer wrong"},
        )
        assert r.status_code == 401 and r.json()["code"] == "unauthorized"
        assert http.get("/health").json()["active_episodes"] == 0


def test_type_and_declared_length_checked_before_the_body(serve: Any) -> None:
    with serve() as url:
        for path, kind, length, status in (
            ("/v1/episodes", "application/json", 1024 * 1024, 413),  # over the JSON limit
            ("/v1/episodes", "text/plain", 10, 415),
            (f"/v1/episodes/{'a' * 32}/step", "image/png", 10, 415),
            (f"/v1/episodes/{'a' * 32}/step", "application/x-npz", 64 * 1024 * 1024, 413),
        ):
            sock = _connect(url)
            sock.sendall(_head("POST", path, url, Content_Type=kind, Content_Length=str(length)))
            got, _, body = _response(sock)
            sock.close()
            assert got == status, (path, kind, body)
            assert json.loads(body)["detail"]


def test_an_over_limit_chunked_body_is_refused_before_it_ends(
    serve: Any, panoramas: list[Panorama]
) -> None:
    """No Content-Length to refuse early: the cap is counted while the chunks come in, and the
    413 arrives while the client still has the rest (and the closing chunk) to send."""
    body = panorama_npz(panoramas[0], step=0)
    limit = 2 * len(body)
    with serve(max_request_bytes=limit) as url, httpx.Client(base_url=url) as http:
        eid = _episode(http)
        sock = _connect(url)
        sock.sendall(
            _head(
                "POST",
                f"/v1/episodes/{eid}/step",
                url,
                Content_Type="application/x-npz",
                Transfer_Encoding="chunked",
            )
        )
        chunk = b"%x\r\n%s\r\n" % (len(body), body)
        for _ in range(3):  # 1.5 times the cap, and never the closing "0" chunk
            sock.sendall(chunk)
        status, headers, answer = _response(sock)
        assert status == 413, answer
        assert json.loads(answer)["code"] == "too_large"
        assert headers.get("connection") == "close" and _closed(sock)  # the rest is not read
        sock.close()
        good = http.post(f"/v1/episodes/{eid}/step", content=body, headers=NPZ)
        assert good.status_code == 200 and good.json()["step"] == 0, good.text


# -- connections that send too little ---------------------------------------------------------
@pytest.mark.parametrize("sent", [b"", b"POST /v1/epi", b"GET /health HTTP/1.1\r\nHost: 127"])
def test_idle_and_half_sent_heads_are_closed(serve: Any, sent: bytes) -> None:
    with serve(header_timeout_s=0.5) as url:
        sock = _connect(url)
        sock.sendall(sent)
        assert _closed(sock)
        sock.close()


def test_an_endless_request_head_is_refused(serve: Any) -> None:
    with serve() as url:
        sock = _connect(url)
        sock.sendall(_head("GET", "/health", url)[:-2] + b"X-Pad: " + b"a" * (80 * 1024))
        status, _, _ = _response(sock)
        assert status == 431 and _closed(sock)
        sock.close()


def test_a_body_that_stops_gets_408_and_the_connection_closes(serve: Any) -> None:
    with serve(body_timeout_s=0.5) as url:
        sock = _connect(url)
        sock.sendall(
            _head(
                "POST", "/v1/episodes", url, Content_Type="application/json", Content_Length="100"
            )
            + b'{"instruction": '
        )
        status, headers, body = _response(sock)
        assert status == 408 and json.loads(body)["code"] == "body_timeout"
        assert headers.get("connection") == "close" and _closed(sock)
        sock.close()


def test_idle_keep_alive_connections_close(serve: Any) -> None:
    with serve(keep_alive_timeout_s=0.5) as url:
        sock = _connect(url)
        sock.sendall(_head("GET", "/health", url))
        assert _response(sock)[0] == 200
        assert _closed(sock)
        sock.close()


def test_connections_over_the_cap_are_refused(serve: Any) -> None:
    with serve(max_connections=3) as url:
        held = [_connect(url) for _ in range(3)]
        for sock in held:  # each is accepted and served
            sock.sendall(_head("GET", "/health", url))
            assert _response(sock)[0] == 200
        extra = _connect(url)
        status, _, body = _response(extra)
        assert status == 503 and json.loads(body)["code"] == "too_many_connections"
        for sock in [*held, extra]:
            sock.close()


# -- a stalled upload holds nothing -----------------------------------------------------------------
def test_stalled_step_upload_does_not_pin_the_episode(
    serve: Any, panoramas: list[Panorama]
) -> None:
    with serve(body_timeout_s=5.0) as url, httpx.Client(base_url=url) as http:
        eid = _episode(http)
        body = panorama_npz(panoramas[0], step=0)
        stalled = _connect(url)
        stalled.sendall(
            _head(
                "POST",
                f"/v1/episodes/{eid}/step",
                url,
                Content_Type="application/x-npz",
                Content_Length=str(len(body)),
            )
            + body[: len(body) // 2]
        )
        # The robot reconnects: its step and a DELETE go through on a second connection.
        good = http.post(f"/v1/episodes/{eid}/step", content=body, headers=NPZ)
        assert good.status_code == 200, good.text
        assert good.json()["step"] == 0
        deleted = http.delete(f"/v1/episodes/{eid}")
        assert deleted.status_code == 200 and deleted.json()["status"] == "deleted"
        status, _, _ = _response(stalled)  # the stalled upload times out on its own
        assert status == 408
        stalled.close()


def test_client_gone_mid_upload_is_one_info_line(
    serve: Any, panoramas: list[Panorama], caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.INFO), serve() as url, httpx.Client(base_url=url) as http:
        eid = _episode(http)
        body = panorama_npz(panoramas[0])
        sock = _connect(url)
        sock.sendall(
            _head(
                "POST",
                f"/v1/episodes/{eid}/step",
                url,
                Content_Type="application/x-npz",
                Content_Length=str(len(body)),
            )
            + body[:1000]
        )
        sock.close()
        deadline = time.monotonic() + WAIT_S
        while "disconnected during the upload" not in caplog.text:
            assert time.monotonic() < deadline, caplog.text
            time.sleep(0.05)
        assert http.get(f"/v1/episodes/{eid}").json()["steps"] == 0
    lines = [r for r in caplog.records if "disconnected during the upload" in r.getMessage()]
    assert len(lines) == 1 and lines[0].levelno == logging.INFO
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR], caplog.text


# -- max-episodes under concurrency --------------------------------------------------------------
def test_concurrent_creates_never_exceed_max_episodes(serve: Any) -> None:
    with serve(max_episodes=8, max_connections=64) as url:
        start = threading.Barrier(32)
        codes: list[int] = []
        lock = threading.Lock()

        def create() -> None:
            with httpx.Client(base_url=url, timeout=60) as http:
                start.wait(timeout=60)
                r = http.post("/v1/episodes", json={"instruction": INSTRUCTION})
                with lock:
                    codes.append(r.status_code)

        threads = [threading.Thread(target=create) for _ in range(32)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        assert sorted(codes) == [201] * 8 + [503] * 24
        with httpx.Client(base_url=url) as http:
            assert http.get("/health").json()["active_episodes"] == 8


# -- transactional steps ----------------------------------------------------------------------------
def _steps(http: httpx.Client, eid: str, panoramas: list[Panorama], indices: range) -> list[Any]:
    """The replies of these steps (fewer when the episode ends on the way)."""
    out = []
    for k in indices:
        body = panorama_npz(panoramas[k], step=k, pose=Pose((0.0, 0.0, -float(k)), 0.0))
        r = http.post(f"/v1/episodes/{eid}/step", content=body, headers=NPZ)
        assert r.status_code == 200, r.text
        out.append(_decision(r.json()))
        if out[-1]["done"]:
            break
    return out


def _walk(http: httpx.Client) -> str:
    """An episode whose goal is nowhere in the demo scene: the agent keeps moving."""
    r = http.post("/v1/episodes", json={"instruction": FAR_INSTRUCTION})
    assert r.status_code == 201, r.text
    return str(r.json()["episode_id"])


def test_a_failed_log_write_keeps_nothing_and_the_retry_decides_the_same(
    serve: Any, panoramas: list[Panorama], tmp_path: Any
) -> None:
    with serve() as url, httpx.Client(base_url=url, timeout=60) as http:
        reference = _steps(http, _walk(http), panoramas, range(4))
        assert len(reference) == 4  # the walk goes on (the failure below is at step 2)
        eid = _walk(http)
        assert _steps(http, eid, panoramas, range(2)) == reference[:2]
        log_file = tmp_path / "logs" / f"{eid}.jsonl"
        kept = log_file.read_bytes()
        log_file.unlink()
        log_file.mkdir()  # the next append fails (as a full or vanished disk would)
        body = panorama_npz(panoramas[2], step=2, pose=Pose((0.0, 0.0, -2.0), 0.0))
        failed = http.post(f"/v1/episodes/{eid}/step", content=body, headers=NPZ)
        assert failed.status_code == 500
        assert failed.headers["content-type"] == "application/json"
        assert failed.json()["code"] == "not_recorded" and "retry" in failed.json()["detail"]
        shutil.rmtree(log_file)
        log_file.write_bytes(kept)
        # The retry of step 2 is decided on the memory of steps 0-1, as if nothing happened.
        assert _steps(http, eid, panoramas, range(2, 4)) == reference[2:]
        events = [json.loads(x)["event"] for x in log_file.read_text().splitlines()]
        assert events.count("step") == 4


def test_a_report_whose_log_write_fails_is_not_kept(
    serve: Any, panoramas: list[Panorama], tmp_path: Any
) -> None:
    with serve() as url, httpx.Client(base_url=url, timeout=60) as http:
        eid = _walk(http)
        first = _steps(http, eid, panoramas, range(1))[0]
        assert first["action"]["type"] == "move_to"  # a move awaits its report
        log_file = tmp_path / "logs" / f"{eid}.jsonl"
        kept = log_file.read_bytes()
        log_file.unlink()
        log_file.mkdir()
        report = {"turned": 0.5, "travelled": 0.25, "step": 0}
        failed = http.post(f"/v1/episodes/{eid}/executed", json=report)
        assert failed.status_code == 500 and failed.json()["code"] == "not_recorded"
        shutil.rmtree(log_file)
        log_file.write_bytes(kept)
        assert _episode_state(http, eid)["awaiting_executed"] is True  # still pending
        again = http.post(f"/v1/episodes/{eid}/executed", json=report)
        assert again.status_code == 200, again.text
        history = _episode_state(http, eid)["history"]
        assert history[0]["executed"]["travelled"] == 0.25
        assert history[0]["executed_assumed"] is False


def _episode_state(http: httpx.Client, eid: str) -> dict[str, Any]:
    r = http.get(f"/v1/episodes/{eid}")
    assert r.status_code == 200, r.text
    return dict(r.json())


class _FailsOnce:
    """A navigator that raises the first time it decides step ``at`` (after the memories
    have taken in that step's panorama)."""

    def __init__(self, inner: Any, at: int, failed: list[bool] | None = None) -> None:
        self.inner, self.at = inner, at
        self.failed = failed if failed is not None else [False]  # shared by checkpoints
        self.name = "fails-once"

    @property
    def llm(self) -> Any:
        return None

    def reset(self, ctx: Any) -> None:
        self.inner.reset(ctx)

    def decide(self, step: Any) -> Any:
        if step.step == self.at and not self.failed[0]:
            self.failed[0] = True
            raise RuntimeError("the navigator fell over")
        return self.inner.decide(step)

    def __deepcopy__(self, memo: dict[int, Any]) -> _FailsOnce:
        import copy

        shared = {id(self.inner.similarity): self.inner.similarity}
        return _FailsOnce(copy.deepcopy(self.inner, {**memo, **shared}), self.at, self.failed)


class _Agents:
    """The shared models' agents, the n-th one's navigator wrapped."""

    def __init__(self, models: Any, wrap: Any) -> None:
        self.models, self.wrap, self.count = models, wrap, 0

    def new_agent(self) -> Any:
        agent = self.models.new_agent()
        self.count += 1
        if self.count == 2:
            agent.navigator = self.wrap(agent.navigator)
        return agent

    def checkpoint(self, agent: Any) -> Any:
        return self.models.checkpoint(agent)


def test_an_agent_failure_mid_step_leaves_the_memory_unchanged(
    serve: Any, panoramas: list[Panorama], shared_models: Any
) -> None:
    agents = _Agents(shared_models, lambda nav: _FailsOnce(nav, at=2))
    with serve(agents=agents) as url, httpx.Client(base_url=url, timeout=60) as http:
        reference = _steps(http, _walk(http), panoramas, range(4))
        assert len(reference) == 4  # the walk goes on (the failure below is at step 2)
        eid = _walk(http)
        assert _steps(http, eid, panoramas, range(2)) == reference[:2]
        body = panorama_npz(panoramas[2], step=2, pose=Pose((0.0, 0.0, -2.0), 0.0))
        failed = http.post(f"/v1/episodes/{eid}/step", content=body, headers=NPZ)
        assert failed.status_code == 500 and failed.json()["code"] == "agent_error"
        assert _steps(http, eid, panoramas, range(2, 4)) == reference[2:]


def test_an_unexpected_error_is_the_json_error_body(serve: Any) -> None:
    class Broken:
        def new_agent(self) -> Any:
            raise RuntimeError("no agent today")

        def checkpoint(self, agent: Any) -> Any:
            return agent

    with serve(agents=Broken()) as url, httpx.Client(base_url=url) as http:
        r = http.post("/v1/episodes", json={"instruction": INSTRUCTION})
        assert r.status_code == 500 and r.json()["code"] == "internal_error"
        assert http.get("/health").json()["active_episodes"] == 0  # the slot was released


# -- multipart ------------------------------------------------------------------------------------
def _multipart(panorama: Panorama, meta: str) -> tuple[bytes, str]:
    from himemvln.serve.client import panorama_files

    request = httpx.Request(
        "POST", "http://x/", files=panorama_files(panorama), data={"meta": meta}
    )
    return request.read(), request.headers["content-type"]


def test_truncated_multipart_and_part_limits(serve: Any, panoramas: list[Panorama]) -> None:
    with serve(max_meta_bytes=4096) as url, httpx.Client(base_url=url) as http:
        eid = _episode(http)
        step_url = f"/v1/episodes/{eid}/step"
        body, kind = _multipart(panoramas[0], json.dumps({"step": 0}))
        # Cut before the closing boundary: every part but the last (meta) is complete.
        cut = body[: body.rindex(b"--" + kind.split("boundary=")[1].encode())]
        r = http.post(step_url, content=cut, headers={"Content-Type": kind})
        assert r.status_code == 422 and "closing boundary" in r.json()["detail"]
        big, big_kind = _multipart(panoramas[0], json.dumps({"step": 0, "pad": "x" * 8000}))
        r = http.post(step_url, content=big, headers={"Content-Type": big_kind})
        assert r.status_code == 422 and r.json()["field"] == "meta"
        assert "limit" in r.json()["detail"]
        assert http.get(f"/v1/episodes/{eid}").json()["steps"] == 0
        r = http.post(step_url, content=body, headers={"Content-Type": kind})
        assert r.status_code == 200 and r.json()["step"] == 0


def test_labels_limit_checked_while_parsing() -> None:
    from himemvln.serve.codec import PayloadError
    from himemvln.serve.models import MAX_LABELS
    from himemvln.serve.payload import parse_meta

    labels = {str(i): {"category": "x"} for i in range(MAX_LABELS + 1)}
    with pytest.raises(PayloadError, match="labels"):
        parse_meta(json.dumps({"labels": labels}))


# -- Host ------------------------------------------------------------------------------------------
def test_loopback_mode_refuses_foreign_hosts(serve: Any) -> None:
    with serve() as url, httpx.Client(base_url=url) as http:
        port = urlsplit(url).port
        for host in ("evil.example", f"attacker.test:{port}", "192.168.1.5"):
            r = http.get("/health", headers={"Host": host})
            assert r.status_code == 400 and r.json()["code"] == "host_not_allowed", host
        for host in (f"localhost:{port}", f"127.0.0.1:{port}", f"[::1]:{port}"):
            assert http.get("/health", headers={"Host": host}).status_code == 200, host
    with serve(allowed_hosts=("robot-ws.lan",)) as url, httpx.Client(base_url=url) as http:
        assert http.get("/health", headers={"Host": "robot-ws.lan:8000"}).status_code == 200
        assert http.get("/health", headers={"Host": "localhost"}).status_code == 400


# -- shared models ---------------------------------------------------------------------------------
def test_sessions_share_the_models_not_the_memory(shared_models: Any) -> None:
    a, b = shared_models.new_agent(), shared_models.new_agent()
    assert a.waypoints is b.waypoints and a.encoder is b.encoder
    assert a.navigator is not b.navigator and a.globaler is not b.globaler
    assert a.navigator.similarity is not b.navigator.similarity  # own caches
    assert a.navigator.similarity.encoder is b.navigator.similarity.encoder  # one MiniLM
    copy = shared_models.checkpoint(a)
    assert copy.waypoints is a.waypoints and copy.navigator.similarity is a.navigator.similarity
    assert copy.globaler is not a.globaler


def test_concurrent_episodes_decide_as_alone(
    serve: Any, panoramas: list[Panorama], localer_models: Any
) -> None:
    """With the Localer on (the image encoder shared): four episodes at once, each step's
    reply equal to the one it gets served alone."""
    instructions = [
        INSTRUCTION,
        "Turn around and stop at the fridge.",
        "Go past the plant and stop by the tv.",
        FAR_INSTRUCTION,
    ]

    def play(url: str, i: int) -> list[Any]:
        with httpx.Client(base_url=url, timeout=120) as http:
            r = http.post("/v1/episodes", json={"instruction": instructions[i]})
            eid = r.json()["episode_id"]
            order = [panoramas[(i + k) % len(panoramas)] for k in range(3)]
            return _steps(http, eid, order, range(3))

    with serve(agents=localer_models, max_concurrent_steps=4) as url:
        alone, together = alone_then_together(lambda i: play(url, i), 4)
    assert all(r[0]["localer"]["enabled"] for r in alone)
    assert sum(map(len, alone)) > 4  # not every episode stopped at once
    assert together == alone


@pytest.fixture(scope="module")
def localer_models() -> Any:
    from himemvln.eval.config import load_config
    from himemvln.serve.agents import SharedModels

    return SharedModels.load(load_config(None, []))
