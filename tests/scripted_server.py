"""A scripted OpenAI-compatible server on loopback: a test double over real HTTP.

It serves ``GET /v1/models`` and ``POST /v1/chat/completions`` from a stdlib
``ThreadingHTTPServer`` in a background thread and answers chat requests from a script of
:class:`Reply` items (one per request, in order; the last ``default`` when the script runs
out). Every request is recorded (path, headers, JSON body) so tests can read exactly what the
client sent: the prompt, the images, the bearer token, the response_format.

Misbehaviours seen in real servers, selectable per reply or for the whole server:
:func:`context_length_400`, :func:`auth_401_echo` (echoes the Authorization header, as some
proxies do), :func:`rate_limited` (429 with ``Retry-After``), ``Reply(delay_s=...)`` (a stall),
``reject_formats`` (400 naming the response_format) and ``reject_images`` (llama-cpp-python's
deterministic HTTP 500 for image content sent to a text-only model).
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass(frozen=True)
class Reply:
    """One scripted answer: assistant ``content``, or an HTTP error ``status``.

    ``delay_s`` stalls before answering (past the client's timeout, to test it); ``error`` is
    the error body's message (default ``scripted <status>``); ``echo_auth`` appends the
    request's Authorization header to it; ``headers`` are sent with the answer.
    """

    content: str = ""
    status: int = 200
    delay_s: float = 0.0
    finish_reason: str = "stop"
    error: str | None = None
    echo_auth: bool = False
    headers: tuple[tuple[str, str], ...] = ()


CONTEXT_LENGTH_MESSAGE = (
    "This model's maximum context length is 2048 tokens. However, you requested 4096 tokens "
    "(3584 in the messages, 512 in the completion). Please reduce the length of the messages."
)
IMAGE_500_MESSAGE = 'can only concatenate str (not "list") to str'


def context_length_400() -> Reply:
    """vLLM's answer to a prompt longer than the model's context."""
    return Reply(status=400, error=CONTEXT_LENGTH_MESSAGE)


def auth_401_echo() -> Reply:
    """A 401 whose body echoes the Authorization header (the key leaks unless redacted)."""
    return Reply(status=401, error="Invalid API key.", echo_auth=True)


def rate_limited(retry_after: str) -> Reply:
    return Reply(status=429, error="Rate limit reached", headers=(("Retry-After", retry_after),))


@dataclass
class Recorded:
    method: str
    path: str
    headers: dict[str, str]
    body: dict[str, Any] | None


def json_answer(decision: int | str, thought: str = "scripted", **extra: Any) -> str:
    obj = {
        "subgoals": ["walk ahead", "stop at the target"],
        "current_subgoal": 0,
        "progress": 0.5,
        "thought": thought,
        "decision": decision,
        **extra,
    }
    return json.dumps(obj)


@dataclass
class ScriptedServer:
    script: Iterable[Reply] = ()
    default: Reply = field(default_factory=lambda: Reply(json_answer(0)))
    models: tuple[str, ...] = ("scripted-model",)
    reject_formats: tuple[str, ...] = ()  # response_format types answered with HTTP 400
    reject_images: bool = False  # image content answered with a deterministic HTTP 500
    # replies chosen from the request body (deterministic runs); None: the script, in order
    respond: Callable[[dict[str, Any]], Reply] | None = None
    bind_port: int = 0  # 0: any free port; a fixed one restarts a "killed" server at its URL
    # the server dies (its port closes: connection refused) after answering this many chat
    # requests, as a server killed mid-run
    die_after: int | None = None

    def __post_init__(self) -> None:
        self.queue: deque[Reply] = deque(self.script)
        self.requests: list[Recorded] = []
        self._lock = threading.Lock()
        self._httpd = ThreadingHTTPServer(("127.0.0.1", self.bind_port), self._handler_class())
        self._httpd.daemon_threads = True
        # A short poll interval keeps shutdown() (and so each test's teardown) fast.
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )

    @property
    def port(self) -> int:
        return int(self._httpd.server_address[1])

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def push(self, *replies: Reply) -> None:
        with self._lock:
            self.queue.extend(replies)

    def chat_requests(self) -> list[Recorded]:
        return [r for r in self.requests if r.path.endswith("/chat/completions")]

    def start(self) -> ScriptedServer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()

    def __enter__(self) -> ScriptedServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ handler

    def _maybe_die(self) -> None:
        if self.die_after is not None and len(self.chat_requests()) >= self.die_after:
            self.die_after = None
            threading.Thread(target=self.stop, daemon=True).start()

    def _next_reply(self) -> Reply:
        with self._lock:
            return self.queue.popleft() if self.queue else self.default

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: Any) -> None:  # keep test output quiet
                pass

            def _send(
                self, status: int, obj: Any, headers: tuple[tuple[str, str], ...] = ()
            ) -> None:
                data = json.dumps(obj).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    for name, value in headers:
                        self.send_header(name, value)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout test)

            def _record(self, body: dict[str, Any] | None) -> None:
                with server._lock:
                    server.requests.append(
                        Recorded(self.command, self.path, dict(self.headers.items()), body)
                    )

            def do_GET(self) -> None:  # noqa: N802 - http.server's naming
                self._record(None)
                if self.path.rstrip("/").endswith("/models"):
                    data = [{"id": m, "object": "model", "owned_by": "test"} for m in server.models]
                    self._send(200, {"object": "list", "data": data})
                else:
                    self._send(404, {"error": {"message": f"no route {self.path}"}})

            def do_POST(self) -> None:  # noqa: N802
                length = int(self.headers.get("Content-Length", "0"))
                body = json.loads(self.rfile.read(length) or b"{}")
                self._record(body)
                if not self.path.endswith("/chat/completions"):
                    self._send(404, {"error": {"message": f"no route {self.path}"}})
                    return
                fmt = (body.get("response_format") or {}).get("type")
                if fmt in server.reject_formats:
                    self._send(400, {"error": {"message": f"response_format {fmt} unsupported"}})
                    return
                if server.reject_images and _has_images(body):
                    self._send(500, {"error": {"message": IMAGE_500_MESSAGE}})
                    return
                reply = server.respond(body) if server.respond else server._next_reply()
                if reply.delay_s:
                    time.sleep(reply.delay_s)
                if reply.status != 200:
                    message = reply.error or f"scripted {reply.status}"
                    if reply.echo_auth:
                        message += f" (Authorization: {self.headers.get('Authorization', '')})"
                    self._send(reply.status, {"error": {"message": message}}, reply.headers)
                    return
                self._send(200, _completion(body, reply))
                server._maybe_die()

        return Handler


def _has_images(body: dict[str, Any]) -> bool:
    return any(
        isinstance(m.get("content"), list)
        and any(p.get("type") == "image_url" for p in m["content"])
        for m in body.get("messages", [])
    )


def _completion(body: dict[str, Any], reply: Reply) -> dict[str, Any]:
    prompt_words = sum(
        len(json.dumps(m.get("content", "")).split()) for m in body.get("messages", [])
    )
    return {
        "id": "chatcmpl-scripted",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": body.get("model", "scripted-model"),
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": reply.content},
                "finish_reason": reply.finish_reason,
            }
        ],
        "usage": {
            "prompt_tokens": prompt_words,
            "completion_tokens": len(reply.content.split()),
            "total_tokens": prompt_words + len(reply.content.split()),
        },
    }
