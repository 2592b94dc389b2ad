"""The navigator server: ``create_app(settings) -> FastAPI`` (OpenAPI at ``/docs``).

Endpoints (all under ``/v1`` need the bearer token when one is configured)::

    POST   /v1/episodes                  {instruction, settings?} -> episode id
    POST   /v1/episodes/{id}/step        panorama (NPZ or multipart images) -> the decision
    POST   /v1/episodes/{id}/executed    {turned, travelled} the move as the robot did it
    GET    /v1/episodes/{id}             state and history (from the log on disk)
    DELETE /v1/episodes/{id}             end it (the log stays unless ?purge=true)
    GET    /health

A step is validated completely — body size, NPZ members, image decoding, view count, sizes,
dtypes, depth range, metadata — before the agent sees it, so a refused request leaves the
episode exactly as it was. Decoding and the agent's decision run in worker threads, off the
event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, FastAPI, Query, Request
from fastapi import Path as PathParam
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from himemvln import __version__
from himemvln.core import ObjectLabel
from himemvln.serve import auth
from himemvln.serve.codec import (
    CodecLimits,
    PayloadError,
    RawPanorama,
    build_panorama,
    decode_npz,
    decode_view_images,
)
from himemvln.serve.models import (
    EPISODE_ID_PATTERN,
    CreateEpisodeRequest,
    CreateEpisodeResponse,
    DeleteResponse,
    EpisodeState,
    ErrorBody,
    ExecutedRequest,
    ExecutedResponse,
    Health,
    StepMeta,
    StepResponse,
)
from himemvln.serve.sessions import (
    AgentFactory,
    SessionConfig,
    SessionError,
    SessionManager,
    StepInput,
)
from himemvln.serve.settings import ServeSettings

log = logging.getLogger(__name__)

NPZ_CONTENT_TYPES = frozenset({"application/x-npz", "application/npz", "application/octet-stream"})
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorBody} for code in (400, 401, 404, 409, 413, 415, 422, 500, 502, 503)
}
STEP_BODY = {
    "requestBody": {
        "required": True,
        "description": "The panorama: 12 views 30 degrees apart, view k at heading + k*30 "
        "degrees (counter-clockwise), 90-degree horizontal FOV. Either one NPZ (the body "
        "itself, or the multipart file `panorama`) with `rgb` uint8 [12,H,W,3], `depth` "
        "[12,H,W] uint16 mm or float32 m, optional `semantic` int32 [12,H,W] (simulation "
        "only) and optional `meta` (0-d string array of JSON); or multipart files `rgb` (12 "
        "JPEG/PNG, in view order) and `depth` (12 single-channel 16-bit PNG, millimetres). "
        "`meta` is JSON: {pose: {position: [x,y,z], heading}, labels: {id: {category, room, "
        "instance}}, step}, all optional.",
        "content": {
            "application/x-npz": {"schema": {"type": "string", "format": "binary"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {
                        "rgb": {"type": "array", "items": {"type": "string", "format": "binary"}},
                        "depth": {"type": "array",
                                  "items": {"type": "string", "format": "binary"}},
                        "panorama": {"type": "string", "format": "binary"},
                        "meta": {"type": "string"},
                    },
                }
            },
        },
    }
}  # fmt: skip


# Declared for OpenAPI (the "Authorize" button of /docs); the check itself is auth.bearer_matches.
_BEARER = HTTPBearer(auto_error=False, description="the token in $HIMEMVLN_SERVE_TOKEN")


class ApiError(Exception):
    def __init__(self, status: int, code: str, detail: str) -> None:
        super().__init__(detail)
        self.status, self.code, self.detail = status, code, detail


# -- request body size ------------------------------------------------------------------------
class BodyLimitMiddleware:
    """413 for a body over ``max_bytes``, announced (Content-Length) or streamed (chunked).

    The body is read and discarded up to ``4 * max_bytes`` before answering, so a client that
    writes its whole request before reading the reply sees the 413 instead of a reset.
    """

    def __init__(self, app: Any, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    def _message(self, size: int | None) -> str:
        got = f"{size:,} bytes" if size is not None else "a larger body"
        return (
            f"request body is {got}, over the server's limit of {self.max_bytes:,} bytes; "
            "send smaller images (JPEG colour, uint16 depth) or raise --max-request-mb"
        )

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope.get("headers") or []).get(b"content-length")
        announced = int(length) if length is not None and length.isdigit() else None
        if announced is not None and announced > self.max_bytes:
            await self._drain(receive, 0)
            await _send_error(send, 413, "too_large", self._message(announced))
            return
        received = 0

        async def limited() -> dict[str, Any]:
            nonlocal received
            message: dict[str, Any] = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    if message.get("more_body", False):
                        await self._drain(receive, received)
                    raise StarletteHTTPException(413, self._message(None))
            return message

        await self.app(scope, limited, send)

    async def _drain(self, receive: Any, already: int) -> None:
        total = already
        while total <= 4 * self.max_bytes:
            message = await receive()
            if message["type"] != "http.request":
                return
            total += len(message.get("body", b""))
            if not message.get("more_body", False):
                return


async def _send_error(send: Any, status: int, code: str, detail: str) -> None:
    response = JSONResponse({"detail": detail, "code": code}, status_code=status)
    await response({"type": "http"}, _no_receive, send)


async def _no_receive() -> dict[str, Any]:  # pragma: no cover - a JSONResponse never reads
    return {"type": "http.disconnect"}


# -- the step payload ---------------------------------------------------------------------------
@dataclass
class _Payload:
    npz: bytes | None = None
    rgb: list[bytes] | None = None
    depth: list[bytes] | None = None
    meta: str | None = None


async def _read_payload(request: Request, max_bytes: int) -> _Payload:
    """The step's parts (the body has been read: ``request.form`` parses the cached bytes)."""
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type in NPZ_CONTENT_TYPES:
        return _Payload(npz=await request.body())
    if content_type != "multipart/form-data":
        raise ApiError(
            415,
            "unsupported_media_type",
            f"content type {content_type or 'none'!r}: send application/x-npz (one NPZ) or "
            "multipart/form-data (files rgb x12, depth x12, or panorama; field meta)",
        )
    async with request.form(max_files=32, max_fields=8, max_part_size=max_bytes) as form:
        unknown = sorted(set(form.keys()) - {"rgb", "depth", "panorama", "meta"})
        if unknown:
            raise PayloadError(
                f"unknown form fields {unknown}; expected rgb, depth, panorama, meta",
                field=unknown[0],
            )
        meta = form.get("meta")
        if meta is not None and not isinstance(meta, str):
            meta = (await meta.read()).decode("utf-8", errors="replace")
        panorama = form.get("panorama")
        if panorama is not None:
            if form.getlist("rgb") or form.getlist("depth"):
                raise PayloadError(
                    "send either the NPZ file 'panorama' or rgb/depth images", field="panorama"
                )
            return _Payload(npz=await _file_bytes(panorama, "panorama"), meta=meta)
        rgb = [await _file_bytes(f, f"rgb[{k}]") for k, f in enumerate(form.getlist("rgb"))]
        depth = [await _file_bytes(f, f"depth[{k}]") for k, f in enumerate(form.getlist("depth"))]
        return _Payload(rgb=rgb, depth=depth, meta=meta)


async def _file_bytes(item: UploadFile | str, field: str) -> bytes:
    if isinstance(item, str):
        raise PayloadError(f"{field}: a text field; it must be a file upload", field=field)
    return await item.read()


def _decode(payload: _Payload, limits: CodecLimits, received_at: float, read_s: float) -> StepInput:
    """Everything about a step request, validated (runs in a worker thread)."""
    t0 = time.perf_counter()
    raw: RawPanorama
    if payload.npz is not None:
        raw = decode_npz(payload.npz, limits)
    else:
        raw = decode_view_images(payload.rgb or [], payload.depth or [], limits)
    if raw.meta is not None and payload.meta is not None:
        raise PayloadError("meta came twice (in the NPZ and as a form field)", field="meta")
    meta = _parse_meta(raw.meta if raw.meta is not None else payload.meta)
    labels = {k: ObjectLabel(v.category, v.room, v.instance) for k, v in meta.labels.items()}
    panorama = build_panorama(raw, labels, limits)
    return StepInput(panorama, meta, received_at, read_s, time.perf_counter() - t0)


def _parse_meta(text: str | None) -> StepMeta:
    if text is None or not text.strip():
        return StepMeta()
    try:
        return StepMeta.model_validate_json(text)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'meta'}: {e['msg']}" for e in exc.errors()
        )
        raise PayloadError(f"meta: {problems}", field="meta") from None


# -- the app ------------------------------------------------------------------------------------
def create_app(
    settings: ServeSettings | None = None,
    *,
    agent_factory: AgentFactory | None = None,
    prebuild: bool = True,
) -> FastAPI:
    """The server. Raises ConfigError when it may not start (no token off loopback).

    ``agent_factory`` builds one agent (default: the agent of ``settings.agent``, see
    :mod:`himemvln.serve.agents`); tests inject slow or scripted ones. With ``prebuild`` one
    agent is built here, so a bad configuration fails before the server listens.
    """
    settings = settings or ServeSettings()
    token = auth.resolve_token(settings.host, settings.token_env)
    if agent_factory is None:
        from himemvln.serve.agents import agent_factory as default_factory

        agent_factory = default_factory(settings.agent)
    manager = SessionManager(
        agent_factory,
        SessionConfig(
            log_dir=settings.log_dir,
            idle_timeout_s=settings.idle_timeout_s,
            max_episodes=settings.max_episodes,
            max_decision_steps=settings.agent.env.max_decision_steps,
        ),
    )
    if prebuild:
        manager.prebuild(1)
    limits = CodecLimits(
        min_side=settings.min_image_side,
        max_side=settings.max_image_side,
        max_depth_m=settings.max_depth_m,
        max_decoded_bytes=settings.max_decoded_bytes,
    )
    app = FastAPI(
        title="HiMemVLN navigator server",
        version=__version__,
        description="A robot streams 12-view RGB-D panoramas; the server answers with the "
        "waypoint to move to (or STOP), the candidates, the reasoning and the memory summaries.",
        lifespan=_lifespan(manager, settings.idle_timeout_s),
    )
    app.state.manager = manager
    app.state.settings = settings
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_request_bytes)  # type: ignore[arg-type]
    _add_error_handlers(app)
    _add_routes(app, manager, settings, limits, _auth_dependency(token), token is not None)
    return app


def _lifespan(manager: SessionManager, idle_timeout_s: float) -> Any:
    interval = min(max(idle_timeout_s / 4.0, 0.05), 30.0)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        async def expire() -> None:
            while True:
                await asyncio.sleep(interval)
                try:
                    await run_in_threadpool(manager.expire_idle)
                except Exception:  # noqa: BLE001 - logged; the sweeper must keep running
                    log.exception("idle-episode sweep failed")

        task = asyncio.create_task(expire())
        try:
            yield
        finally:
            task.cancel()

    return lifespan


def _auth_dependency(token: str | None) -> Callable[..., Awaitable[None]]:
    async def check(
        request: Request,
        credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_BEARER)],
    ) -> None:
        if token is None:
            return
        if not auth.bearer_matches(request.headers.get("authorization"), token):
            raise ApiError(401, "unauthorized",
                           "missing or wrong bearer token: send 'Authorization: Bearer <token>'")  # fmt: skip

    return check


def _error(status: int, code: str, detail: str, **extra: Any) -> JSONResponse:
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    return JSONResponse({"detail": detail, "code": code, **extra}, status_code=status,
                        headers=headers)  # fmt: skip


def _add_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ApiError)
    async def api_error(request: Request, exc: ApiError) -> JSONResponse:
        return _error(exc.status, exc.code, exc.detail)

    @app.exception_handler(SessionError)
    async def session_error(request: Request, exc: SessionError) -> JSONResponse:
        return _error(exc.status, exc.code, str(exc))

    @app.exception_handler(PayloadError)
    async def payload_error(request: Request, exc: PayloadError) -> JSONResponse:
        return _error(422, "bad_payload", str(exc), field=exc.field)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {413: "too_large", 404: "not_found", 405: "method_not_allowed"}
        return _error(exc.status_code, code.get(exc.status_code, "bad_request"), str(exc.detail))

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {"loc": [str(p) for p in e["loc"]], "msg": e["msg"]} for e in exc.errors()
        ]  # fmt: skip
        detail = "; ".join(f"{'.'.join(e['loc'])}: {e['msg']}" for e in errors)
        return _error(422, "invalid_request", detail, errors=errors)


def _add_routes(
    app: FastAPI,
    manager: SessionManager,
    settings: ServeSettings,
    limits: CodecLimits,
    check_token: Callable[..., Awaitable[None]],
    auth_required: bool,
) -> None:
    started = time.time()
    episode_id_param = PathParam(pattern=EPISODE_ID_PATTERN, description="32 hex digits")
    secured: dict[str, Any] = {"dependencies": [Depends(check_token)],
                               "responses": ERROR_RESPONSES}  # fmt: skip

    @app.get("/health", response_model=Health, tags=["server"])
    async def health() -> Health:
        return Health(
            version=__version__,
            active_episodes=manager.active_count,
            max_episodes=settings.max_episodes,
            navigator=settings.agent.navigator.kind,
            auth_required=auth_required,
            uptime_s=round(time.time() - started, 3),
        )

    @app.post("/v1/episodes", response_model=CreateEpisodeResponse, status_code=201,
              tags=["episodes"], **secured)  # fmt: skip
    async def create_episode(body: CreateEpisodeRequest) -> CreateEpisodeResponse:
        """Start an episode from its instruction; the id is the server's."""
        session = await run_in_threadpool(manager.create, body.instruction, body.settings)
        return CreateEpisodeResponse(
            episode_id=session.episode_id,
            instruction=session.instruction,
            settings=session.settings,
            created_at=session.created_at,
            idle_timeout_s=settings.idle_timeout_s,
            max_decision_steps=manager.config.max_decision_steps,
        )

    @app.post("/v1/episodes/{episode_id}/step", response_model=StepResponse, tags=["episodes"],
              openapi_extra=STEP_BODY, **secured)  # fmt: skip
    async def step(request: Request, episode_id: str = episode_id_param) -> StepResponse:
        """Send the panorama; get the decision: `move_to` {angle, distance} or `stop`."""
        received_at = time.perf_counter()
        session = manager.session(episode_id)
        with manager.locked(session):
            await request.body()  # receiving it is transfer time, not the server's work
            read_s = time.perf_counter() - received_at
            payload = await _read_payload(request, settings.max_request_bytes)

            def decide() -> StepResponse:  # one worker-thread hop for decoding and deciding
                return manager.step(session, _decode(payload, limits, received_at, read_s))

            return await run_in_threadpool(decide)

    @app.post("/v1/episodes/{episode_id}/executed", response_model=ExecutedResponse,
              tags=["episodes"], **secured)  # fmt: skip
    async def executed(
        body: ExecutedRequest, episode_id: str = episode_id_param
    ) -> ExecutedResponse:
        """Report the last move as executed (the robot may have been cut short). Optional: a
        step with no report before it counts the previous move as executed in full."""
        session = manager.session(episode_id)
        with manager.locked(session):
            return await run_in_threadpool(manager.executed, session, body)

    @app.get("/v1/episodes/{episode_id}", response_model=EpisodeState, tags=["episodes"],
             **secured)  # fmt: skip
    async def episode_state(
        episode_id: str = episode_id_param,
        records: bool = Query(False, description="include the agent's full records (prompts)"),
    ) -> EpisodeState:
        return await run_in_threadpool(lambda: manager.state(episode_id, records=records))

    @app.delete("/v1/episodes/{episode_id}", response_model=DeleteResponse, tags=["episodes"],
                **secured)  # fmt: skip
    async def delete_episode(
        episode_id: str = episode_id_param,
        purge: bool = Query(False, description="also remove the episode's log"),
    ) -> DeleteResponse:
        return await run_in_threadpool(lambda: manager.delete(episode_id, purge=purge))
