"""The first thing every request meets: Host, token, content type and length, then the body.

:class:`RequestGuard` is the outermost ASGI middleware. In this order, before a byte of the
body is read:

1. **Host**: in the default no-token loopback mode only loopback ``Host`` values pass (a web
   page in the workstation's browser cannot drive the server through DNS rebinding); an
   explicit ``allowed_hosts`` list applies in every mode;
2. **token**: routes under ``/v1`` need the bearer token when one is configured (401);
3. **content type and declared length** of the routes that take a body: JSON for
   create/executed (at most ``max_json_bytes``), NPZ or multipart for a step (at most
   ``max_request_bytes``): 415 or 413.

Then the body is read here, with the size cap and a timeout on every wait for more of it
(408 and the connection closed), and handed to the app whole: the app never waits on a
client, so a stalled upload holds no episode lock. A client that disconnects mid-upload is
logged as one info line. Every refusal is the API's JSON error body.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass
from typing import Any

from himemvln.serve import auth

log = logging.getLogger(__name__)

Receive = Callable[[], Awaitable[dict[str, Any]]]
Send = Callable[[dict[str, Any]], Awaitable[None]]

JSON_TYPES = frozenset({"application/json"})
NPZ_TYPES = frozenset({"application/x-npz", "application/npz", "application/octet-stream"})
STEP_TYPES = NPZ_TYPES | {"multipart/form-data"}
BODY_TIMES_KEY = "himemvln.body_times"  # scope key: perf_counter() at start and end of the read
STEP_TIMES_KEY = "himemvln.step_times"  # scope key the step route sets: (queue_ms, agent_ms)
_EPISODE = r"/v1/episodes/[^/]+"
_JSON_ROUTES = (re.compile(r"^/v1/episodes/?$"), re.compile(rf"^{_EPISODE}/executed/?$"))
_STEP_ROUTE = re.compile(rf"^{_EPISODE}/step/?$")


@dataclass(frozen=True)
class GuardSettings:
    token: str | None
    allowed_hosts: frozenset[str] | None  # None: any Host
    max_json_bytes: int
    max_step_bytes: int
    body_timeout_s: float


def allowed_hosts(configured: Iterable[str] | None, token: str | None) -> frozenset[str] | None:
    """The Host names to accept: the configured ones; loopback only without a token; else any."""
    if configured is not None:
        return frozenset(h.strip().strip("[]").lower() for h in configured)
    return None if token is not None else frozenset({"<loopback>"})


def host_name(header: str) -> str:
    """``Host`` without its port: ``[::1]:8000`` -> ``::1``, ``localhost:80`` -> ``localhost``."""
    value = header.strip().lower()
    if value.startswith("["):
        return value[1:].split("]", 1)[0]
    if value.count(":") == 1:
        return value.split(":", 1)[0]
    return value


class _Refused(Exception):
    def __init__(self, status: int, code: str, detail: str, close: bool = False) -> None:
        super().__init__(detail)
        self.status, self.code, self.detail, self.close = status, code, detail, close


class _Disconnected(Exception):
    pass


class RequestGuard:
    """See the module doc."""

    def __init__(self, app: Any, settings: GuardSettings) -> None:
        self.app = app
        self.settings = settings

    async def __call__(self, scope: dict[str, Any], receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = _headers(scope)
        try:
            self._check_host(headers.get("host"))
            path = scope.get("path", "")
            if path == "/v1" or path.startswith("/v1/"):
                self._check_token(headers.get("authorization"))
            limit = self._body_limit(scope.get("method", "GET"), path, headers)
            if limit is None:
                await self.app(scope, receive, send)
                return
            t0 = time.perf_counter()
            body = await self._read_body(receive, limit, scope)
            scope[BODY_TIMES_KEY] = (t0, time.perf_counter())
        except _Refused as refused:
            await _send_error(send, refused.status, refused.code, refused.detail, refused.close)
            return
        except _Disconnected:
            return
        await self.app(scope, _replay(body, receive), _timed_send(scope, send))

    # -- the checks, cheapest first -------------------------------------------------------------
    def _check_host(self, host: str | None) -> None:
        allowed = self.settings.allowed_hosts
        if allowed is None:
            return
        name = host_name(host or "")
        ok = auth.is_loopback(name) if allowed == {"<loopback>"} else name in allowed
        if not ok:
            what = (
                "loopback names (localhost, 127.0.0.1, ::1)"
                if allowed == {"<loopback>"}
                else ", ".join(sorted(allowed))
            )
            raise _Refused(
                400,
                "host_not_allowed",
                f"Host {host!r} is not accepted; this server answers {what} only "
                "(set allowed_hosts, or a token to listen for other names)",
            )

    def _check_token(self, header: str | None) -> None:
        token = self.settings.token
        if token is not None and not auth.bearer_matches(header, token):
            raise _Refused(
                401,
                "unauthorized",
                "missing or wrong bearer token: send 'Authorization: Bearer <token>'",
            )

    def _body_limit(self, method: str, path: str, headers: dict[str, str]) -> int | None:
        """The byte limit of this route's body (None: the route takes none)."""
        if method != "POST":
            return None
        if any(p.match(path) for p in _JSON_ROUTES):
            kinds, limit, flag = JSON_TYPES, self.settings.max_json_bytes, "a JSON body"
        elif _STEP_ROUTE.match(path):
            kinds, limit, flag = STEP_TYPES, self.settings.max_step_bytes, "--max-request-mb"
        else:
            return None
        content_type = headers.get("content-type", "").split(";")[0].strip().lower()
        if content_type not in kinds:
            expected = (
                "application/json"
                if kinds is JSON_TYPES
                else "application/x-npz (one NPZ) or multipart/form-data (files rgb x12, depth x12, "
                "or panorama; field meta)"
            )
            raise _Refused(
                415,
                "unsupported_media_type",
                f"content type {content_type or 'none'!r}: send {expected}",
            )
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > limit):
            raise _Refused(413, "too_large", _too_large(length, limit, flag))
        return limit

    # -- the body -------------------------------------------------------------------------------
    async def _read_body(self, receive: Receive, limit: int, scope: dict[str, Any]) -> bytes:
        chunks: list[bytes] = []
        size = 0
        timeout = self.settings.body_timeout_s
        while True:
            try:
                message = await asyncio.wait_for(receive(), timeout)
            except asyncio.TimeoutError:
                log.info(
                    "%s: request body paused over %g s after %d bytes; answered 408",
                    _who(scope),
                    timeout,
                    size,
                )
                raise _Refused(
                    408,
                    "body_timeout",
                    f"the request body paused over {timeout:g} s (received {size:,} "
                    "bytes); send the whole body again",
                    close=True,
                ) from None
            if message["type"] == "http.disconnect":
                log.info(
                    "%s: the client disconnected during the upload (%d bytes received)",
                    _who(scope),
                    size,
                )
                raise _Disconnected
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:  # closed: the rest of it (a chunked body: no end known) is not read
                raise _Refused(413, "too_large", _too_large(None, limit, ""), close=True)
            chunks.append(chunk)
            if not message.get("more_body", False):
                return b"".join(chunks)


def _too_large(length: str | None, limit: int, flag: str) -> str:
    got = f"{int(length):,} bytes" if length is not None and length.isdigit() else "larger"
    fix = f"; raise {flag}" if flag.startswith("--") else ""
    return (
        f"request body is {got}, over the server's limit of {limit:,} bytes: send smaller "
        f"images (JPEG colour, uint16 depth){fix}"
    )


def _timed_send(scope: dict[str, Any], send: Send) -> Send:
    """``send`` that adds a ``Server-Timing`` header to a step's reply (see server_timing)."""

    async def timed(message: dict[str, Any]) -> None:
        step = scope.get(STEP_TIMES_KEY)
        if message["type"] == "http.response.start" and step is not None:
            (received, read_done), (queue_ms, agent_ms) = scope[BODY_TIMES_KEY], step
            value = server_timing(received, read_done, queue_ms, agent_ms, time.perf_counter())
            message = {
                **message,
                "headers": [*message.get("headers", []), (b"server-timing", value.encode())],
            }
        await send(message)

    return timed


def server_timing(
    received: float, read_done: float, queue_ms: float, agent_ms: float, now: float
) -> str:
    """The step's ``Server-Timing`` value, ms: ``read`` (receiving the body), ``queue`` (waiting
    for a decision slot), ``agent``, ``server`` (all the rest, from the end of the read to the
    reply handed to the connection: dispatch, decode, checkpoint, reply, the fsynced log
    write, serialisation) and ``total`` (= read + queue + agent + server)."""
    total_ms, read_ms = (now - received) * 1e3, (read_done - received) * 1e3
    server_ms = total_ms - read_ms - queue_ms - agent_ms
    parts = {
        "read": read_ms,
        "queue": queue_ms,
        "agent": agent_ms,
        "server": server_ms,
        "total": total_ms,
    }
    return ", ".join(f"{name};dur={value:.3f}" for name, value in parts.items())


def _replay(body: bytes, receive: Receive) -> Receive:
    """The body as one message, then the connection's own messages (a later disconnect)."""
    sent = False

    async def replay() -> dict[str, Any]:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replay


def _headers(scope: dict[str, Any]) -> dict[str, str]:
    out: dict[str, str] = {}
    for name, value in scope.get("headers") or []:
        out.setdefault(name.decode("latin-1").lower(), value.decode("latin-1"))
    return out


def _who(scope: dict[str, Any]) -> str:
    client = scope.get("client")
    peer = f"{client[0]}:{client[1]}" if client else "a client"
    return f"{scope.get('method', '?')} {scope.get('path', '?')} from {peer}"


async def _send_error(send: Send, status: int, code: str, detail: str, close: bool) -> None:
    import json

    body = json.dumps({"detail": detail, "code": code}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if status == 401:
        headers.append((b"www-authenticate", b"Bearer"))
    if close:
        headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
