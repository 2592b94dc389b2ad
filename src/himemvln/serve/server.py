"""The HTTP server around the app: uvicorn with a time limit on every wait and a connection cap.

Uvicorn alone lets a connection that sends nothing, half a request line or partial headers stay
open for ever, and accepts any number of them. :class:`GuardedProtocol` (uvicorn's httptools
protocol) adds, per connection:

* **head timeout**: the request line and headers must be complete within ``header_timeout_s``
  of the connection opening (or of its previous response), and within ``MAX_HEAD_BYTES``;
* **body backstop**: a request body that pauses longer than ``body_timeout_s`` (plus a second,
  so the app's own 408 goes first when it is reading) closes the connection, also when nobody
  reads it (a body sent to a route that answered without it);
* **connection cap**: beyond ``max_connections`` open connections a new one gets a 503 and is
  closed at once.

The keep-alive timeout is uvicorn's own (``keep_alive_timeout_s``). The app-level checks
(token, Host, declared length, body read timeout) are in :mod:`himemvln.serve.guard`.
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

log = logging.getLogger(__name__)

MAX_HEAD_BYTES = 64 * 1024  # request line and headers together
BODY_BACKSTOP_EXTRA_S = 1.0
_BUSY_BODY = (
    b'{"detail":"too many open connections to the navigator server; retry shortly",'
    b'"code":"too_many_connections"}'
)
_BUSY = (
    b"HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\n"
    b"connection: close\r\ncontent-length: %d\r\n\r\n%s" % (len(_BUSY_BODY), _BUSY_BODY)
)
_HEAD_TOO_LARGE = (
    b"HTTP/1.1 431 Request Header Fields Too Large\r\nconnection: close\r\n"
    b"content-length: 0\r\n\r\n"
)


@dataclass(frozen=True)
class ConnectionLimits:
    header_timeout_s: float = 10.0
    body_timeout_s: float = 15.0
    max_connections: int = 64
    max_head_bytes: int = MAX_HEAD_BYTES


class GuardedProtocol(HttpToolsProtocol):
    """Uvicorn's httptools protocol with head and body timers and a connection cap."""

    limits = ConnectionLimits()

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._head_timer: asyncio.TimerHandle | None = None
        self._body_timer: asyncio.TimerHandle | None = None
        self._head_bytes = 0
        self._in_body = False

    # -- connection ---------------------------------------------------------------------------
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        if len(self.connections) > self.limits.max_connections:
            log.warning(
                "refused a connection from %s: %d open, the limit is %d",
                _peer(self.client),
                len(self.connections) - 1,
                self.limits.max_connections,
            )
            transport.write(_BUSY)
            transport.close()
            return
        self._arm_head_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_timers()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._waiting_for_head():
            if self._head_timer is None:
                self._arm_head_timer()  # bytes after a response: a new request begins
            self._head_bytes += len(data)
        super().data_received(data)
        # Still no complete head (on_headers_complete resets the count) after this much:
        if self._head_bytes > self.limits.max_head_bytes and self._waiting_for_head():
            log.info(
                "closed a connection from %s: request head over %d bytes",
                _peer(self.client),
                self.limits.max_head_bytes,
            )
            self.transport.write(_HEAD_TOO_LARGE)
            self.transport.close()

    # -- parser callbacks -----------------------------------------------------------------------
    def on_headers_complete(self) -> None:
        self._cancel(self._head_timer)
        self._head_timer = None
        self._head_bytes = 0
        self._in_body = True
        self._arm_body_timer()
        super().on_headers_complete()

    def on_body(self, body: bytes) -> None:
        self._arm_body_timer()
        super().on_body(body)

    def on_message_complete(self) -> None:
        self._in_body = False
        self._cancel(self._body_timer)
        self._body_timer = None
        super().on_message_complete()

    # -- timers -----------------------------------------------------------------------------------
    def _waiting_for_head(self) -> bool:
        return not self._in_body and (self.cycle is None or self.cycle.response_complete)

    def _arm_head_timer(self) -> None:
        self._cancel(self._head_timer)
        self._head_timer = self.loop.call_later(self.limits.header_timeout_s, self._head_late)

    def _arm_body_timer(self) -> None:
        self._cancel(self._body_timer)
        delay = self.limits.body_timeout_s + BODY_BACKSTOP_EXTRA_S
        self._body_timer = self.loop.call_later(delay, self._body_late)

    def _head_late(self) -> None:
        self._head_timer = None
        if not self.transport.is_closing():
            log.info(
                "closed a connection from %s: no complete request head within %g s",
                _peer(self.client),
                self.limits.header_timeout_s,
            )
            self.transport.close()

    def _body_late(self) -> None:
        self._body_timer = None
        if self._in_body and not self.transport.is_closing():
            log.info(
                "closed a connection from %s: its request body paused over %g s",
                _peer(self.client),
                self.limits.body_timeout_s,
            )
            self.transport.close()

    def _cancel_timers(self) -> None:
        self._cancel(self._head_timer)
        self._cancel(self._body_timer)
        self._head_timer = self._body_timer = None

    @staticmethod
    def _cancel(timer: asyncio.TimerHandle | None) -> None:
        if timer is not None:
            timer.cancel()


def protocol_class(limits: ConnectionLimits) -> type[GuardedProtocol]:
    """A :class:`GuardedProtocol` bound to these limits (uvicorn takes a class)."""
    return type("GuardedProtocol", (GuardedProtocol,), {"limits": limits})


def uvicorn_config(app: Any, settings: Any, **overrides: Any) -> Any:
    """The uvicorn configuration of ``himemvln serve`` for ``app`` and its ServeSettings."""
    import uvicorn

    limits = ConnectionLimits(
        header_timeout_s=settings.header_timeout_s,
        body_timeout_s=settings.body_timeout_s,
        max_connections=settings.max_connections,
    )
    options: dict[str, Any] = {
        "host": settings.host,
        "port": settings.port,
        "http": protocol_class(limits),
        "timeout_keep_alive": settings.keep_alive_timeout_s,
        "log_level": "warning",
        "lifespan": "on",
    }
    options.update(overrides)
    return uvicorn.Config(app, **options)


def _peer(client: tuple[str, int] | None) -> str:
    return f"{client[0]}:{client[1]}" if client else "an unknown peer"
