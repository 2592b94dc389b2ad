"""The navigator server: ``create_app(settings) -> FastAPI`` (OpenAPI at ``/docs``).

Endpoints (all under ``/v1`` need the bearer token when one is configured)::

    POST   /v1/episodes                  {instruction, settings?} -> episode id
    POST   /v1/episodes/{id}/step        panorama (NPZ or multipart images) -> the decision
    POST   /v1/episodes/{id}/executed    {turned, travelled} the move as the robot did it
    GET    /v1/episodes/{id}             state and history (from the log on disk)
    DELETE /v1/episodes/{id}             end it (the log stays unless ?purge=true)
    GET    /health

The :mod:`~himemvln.serve.guard` middleware checks the Host, the token, the content type and
the declared length before a byte of a body is read, then reads the body (size cap, read
timeout). The routes parse and decode in worker threads, off the event loop, and a step
takes its episode's lock only once its panorama is validated: a refused request leaves the
episode exactly as it was, and a step either commits everything or nothing (see
:mod:`~himemvln.serve.sessions`). Every error, including an unexpected one, is the JSON
``{detail, code}`` body; a step's reply also carries a ``Server-Timing`` header (the whole
step, log write included: :func:`~himemvln.serve.guard.server_timing`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Annotated, Any, TypeVar

from fastapi import Depends, FastAPI, Query, Request
from fastapi import Path as PathParam
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from himemvln import __version__
from himemvln.serve import auth
from himemvln.serve.codec import CodecLimits, PayloadError
from himemvln.serve.guard import (
    BODY_TIMES_KEY,
    STEP_TIMES_KEY,
    GuardSettings,
    RequestGuard,
    allowed_hosts,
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
    StepResponse,
)
from himemvln.serve.multipart import MultipartLimits
from himemvln.serve.payload import StepLimits, decode_step_body
from himemvln.serve.sessions import (
    AgentFactory,
    AgentSource,
    FactoryAgents,
    SessionConfig,
    SessionError,
    SessionManager,
    StepInput,
)
from himemvln.serve.settings import ServeSettings

log = logging.getLogger(__name__)

ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorBody} for code in (400, 401, 404, 408, 409, 413, 415, 422, 500, 502, 503)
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
                        "depth": {"type": "array", "items": {"type": "string", "format": "binary"}},
                        "panorama": {"type": "string", "format": "binary"},
                        "meta": {"type": "string"},
                    },
                }
            },
        },
    }
}


# Declared for OpenAPI (the "Authorize" button of /docs); the check itself is the guard's.
_BEARER = HTTPBearer(auto_error=False, description="the token in $HIMEMVLN_SERVE_TOKEN")


class ApiError(Exception):
    def __init__(self, status: int, code: str, detail: str) -> None:
        super().__init__(detail)
        self.status, self.code, self.detail = status, code, detail


def _json_body(model: type[BaseModel]) -> dict[str, Any]:
    """OpenAPI of a JSON body the route parses itself (in a worker thread)."""
    schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
    schema.pop("$defs", None)
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": schema}}}}


Model = TypeVar("Model", bound=BaseModel)


def _parse_json(model: type[Model], body: bytes) -> Model:
    try:
        return model.model_validate_json(body)
    except ValidationError as exc:
        errors = [{**e, "loc": ("body", *e["loc"])} for e in exc.errors(include_url=False)]
        raise RequestValidationError(errors) from None


_EXPECTED = (ApiError, SessionError, PayloadError, RequestValidationError, StarletteHTTPException)
Result = TypeVar("Result")


async def _in_worker(work: Callable[[], Result]) -> Result:
    """``work`` in a worker thread; an unexpected exception becomes a JSON 500 (logged with
    its traceback) instead of a dropped connection."""

    def guarded() -> Result:
        try:
            return work()
        except _EXPECTED:
            raise
        except Exception as exc:
            log.error("request failed", exc_info=exc)
            raise ApiError(
                500,
                "internal_error",
                f"the server failed ({type(exc).__name__}: {exc}); the request was not applied",
            ) from exc

    return await run_in_threadpool(guarded)


# -- the app ------------------------------------------------------------------------------------
def create_app(
    settings: ServeSettings | None = None,
    *,
    agents: AgentSource | None = None,
    agent_factory: AgentFactory | None = None,
) -> FastAPI:
    """The server. Raises ConfigError when it may not start (no token off loopback).

    ``agents`` gives each episode its agent (default: :class:`SharedModels` of
    ``settings.agent``, loaded here, so a bad configuration fails before the server listens);
    tests pass one, or a plain ``agent_factory`` (checkpoints are then deep copies).
    """
    settings = settings or ServeSettings()
    token = auth.resolve_token(settings.host, settings.token_env)
    if agents is None and agent_factory is not None:
        agents = FactoryAgents(agent_factory)
    if agents is None:
        from himemvln.serve.agents import SharedModels

        agents = SharedModels.load(settings.agent)
    manager = SessionManager(
        agents,
        SessionConfig(
            log_dir=settings.log_dir,
            idle_timeout_s=settings.idle_timeout_s,
            max_episodes=settings.max_episodes,
            max_decision_steps=settings.agent.env.max_decision_steps,
            max_concurrent_steps=settings.decision_slots,
        ),
    )
    limits = StepLimits(
        CodecLimits(
            min_side=settings.min_image_side,
            max_side=settings.max_image_side,
            max_depth_m=settings.max_depth_m,
            max_decoded_bytes=settings.max_decoded_bytes,
            max_meta_chars=settings.max_meta_bytes,
        ),
        MultipartLimits(
            max_part_bytes=settings.max_part_bytes, max_meta_bytes=settings.max_meta_bytes
        ),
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
    guard = GuardSettings(
        token=token,
        allowed_hosts=allowed_hosts(settings.allowed_hosts, token),
        max_json_bytes=settings.max_json_bytes,
        max_step_bytes=settings.max_request_bytes,
        body_timeout_s=settings.body_timeout_s,
    )
    app.add_middleware(RequestGuard, settings=guard)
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
    """The token check again (the guard made it first); declares the scheme in OpenAPI."""

    async def check(
        request: Request,
        credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_BEARER)],
    ) -> None:
        if token is None:
            return
        if not auth.bearer_matches(request.headers.get("authorization"), token):
            raise ApiError(
                401,
                "unauthorized",
                "missing or wrong bearer token: send 'Authorization: Bearer <token>'",
            )

    return check


def _error(status: int, code: str, detail: str, **extra: Any) -> JSONResponse:
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    return JSONResponse(
        {"detail": detail, "code": code, **extra}, status_code=status, headers=headers
    )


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
        errors = [{"loc": [str(p) for p in e["loc"]], "msg": e["msg"]} for e in exc.errors()]
        detail = "; ".join(f"{'.'.join(e['loc'])}: {e['msg']}" for e in errors)
        return _error(422, "invalid_request", detail, errors=errors)

    @app.exception_handler(Exception)
    async def unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return _error(
            500,
            "internal_error",
            f"the server failed ({type(exc).__name__}); the request was not applied",
        )


def _add_routes(
    app: FastAPI,
    manager: SessionManager,
    settings: ServeSettings,
    limits: StepLimits,
    check_token: Callable[..., Awaitable[None]],
    auth_required: bool,
) -> None:
    started = time.time()
    episode_id_param = PathParam(pattern=EPISODE_ID_PATTERN, description="32 hex digits")
    secured: dict[str, Any] = {"dependencies": [Depends(check_token)], "responses": ERROR_RESPONSES}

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

    @app.post(
        "/v1/episodes",
        response_model=CreateEpisodeResponse,
        status_code=201,
        tags=["episodes"],
        openapi_extra=_json_body(CreateEpisodeRequest),
        **secured,
    )
    async def create_episode(request: Request) -> CreateEpisodeResponse:
        """Start an episode from its instruction; the id is the server's."""
        body = await request.body()  # read by the guard already: in memory

        def create() -> Any:
            parsed = _parse_json(CreateEpisodeRequest, body)
            return manager.create(parsed.instruction, parsed.settings)

        session = await _in_worker(create)
        return CreateEpisodeResponse(
            episode_id=session.episode_id,
            instruction=session.instruction,
            settings=session.settings,
            created_at=session.created_at,
            idle_timeout_s=settings.idle_timeout_s,
            max_decision_steps=manager.config.max_decision_steps,
        )

    @app.post(
        "/v1/episodes/{episode_id}/step",
        response_model=StepResponse,
        tags=["episodes"],
        openapi_extra=STEP_BODY,
        **secured,
    )
    async def step(request: Request, episode_id: str = episode_id_param) -> Response:
        """Send the panorama; get the decision: `move_to` {angle, distance} or `stop`."""
        now = time.perf_counter()
        received_at, read_done = request.scope.get(BODY_TIMES_KEY, (now, now))
        session = manager.session(episode_id)
        body = await request.body()
        content_type = request.headers.get("content-type", "")

        def decide() -> Response:  # one worker-thread hop: slot, decode, lock, decide, JSON
            queued = time.perf_counter()
            with manager.decision_slot():
                t0, cpu0 = time.perf_counter(), time.thread_time()
                decoded = decode_step_body(body, content_type, limits)
                data = StepInput(
                    decoded.panorama,
                    decoded.meta,
                    received_at,
                    read_done - received_at,
                    time.perf_counter() - t0,
                    cpu0,
                    queue_s=t0 - queued,
                )
                with manager.locked(session):
                    reply = manager.step(session, data)
            t = reply.timings  # a replay's are its first answer's: it did no agent work now
            waited = (data.queue_s * 1e3, 0.0) if reply.replayed else (t.queue_ms, t.agent_ms)
            request.scope[STEP_TIMES_KEY] = waited  # for the guard's Server-Timing header
            # Serialised here, not on the event loop (a returned Response is sent as it is).
            return Response(reply.model_dump_json(), media_type="application/json")

        return await _in_worker(decide)

    @app.post(
        "/v1/episodes/{episode_id}/executed",
        response_model=ExecutedResponse,
        tags=["episodes"],
        openapi_extra=_json_body(ExecutedRequest),
        **secured,
    )
    async def executed(request: Request, episode_id: str = episode_id_param) -> ExecutedResponse:
        """Report the last move as executed (the robot may have been cut short). Optional: a
        step with no report before it counts the previous move as executed in full."""
        session = manager.session(episode_id)
        body = await request.body()

        def report() -> ExecutedResponse:
            parsed = _parse_json(ExecutedRequest, body)
            with manager.locked(session):
                return manager.executed(session, parsed)

        return await _in_worker(report)

    @app.get("/v1/episodes/{episode_id}", response_model=EpisodeState, tags=["episodes"], **secured)
    async def episode_state(
        episode_id: str = episode_id_param,
        records: bool = Query(False, description="include the agent's full records (prompts)"),
    ) -> EpisodeState:
        return await _in_worker(lambda: manager.state(episode_id, records=records))

    @app.delete(
        "/v1/episodes/{episode_id}", response_model=DeleteResponse, tags=["episodes"], **secured
    )
    async def delete_episode(
        episode_id: str = episode_id_param,
        purge: bool = Query(False, description="also remove the episode's log"),
    ) -> DeleteResponse:
        return await _in_worker(lambda: manager.delete(episode_id, purge=purge))
