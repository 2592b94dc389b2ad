"""``NavigatorClient``: the robot's side of the navigator server's HTTP API.

Needs httpx, numpy and Pillow only (never the server, never torch), so it runs on the robot.

Timeouts: ``timeout_s`` bounds every read (a step waits for the agent's decision, LLM calls
included, so give it room) and ``connect_timeout_s`` bounds connecting. Retries: a request
that failed in transport (connection refused or reset, a timeout), a 502/503/504, or a 409
``busy`` (the server is still deciding the previous try of the same step) is retried up to
``retries`` times with exponential backoff. Steps and reports carry their step index, so a
retried step that the server had already decided is answered with the same decision rather
than decided twice; starting an episode is retried only when the request never reached the
server (a connect error), so a retry cannot start two.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import httpx

from himemvln.core import Action, MoveTo, Panorama, Pose, Stop
from himemvln.errors import HiMemVLNError
from himemvln.serve.codec import (
    encode_depth_png,
    encode_npz,
    encode_rgb_image,
    labels_to_json,
)

log = logging.getLogger(__name__)

DEFAULT_TOKEN_ENV = "HIMEMVLN_SERVE_TOKEN"
RETRY_STATUSES = frozenset({502, 503, 504})


class NavigatorServerError(HiMemVLNError, RuntimeError):
    """The server refused a request (4xx) or kept failing (5xx, transport) after retries."""

    def __init__(self, message: str, *, status: int | None = None, code: str | None = None):
        super().__init__(message)
        self.status = status
        self.code = code


@dataclass(frozen=True)
class StepReply:
    """The server's decision for one step (``raw`` is the whole JSON reply)."""

    episode_id: str
    step: int
    action: Action
    done: bool
    end_reason: str | None
    candidates: tuple[Mapping[str, Any], ...] = ()
    reasoning: Mapping[str, Any] = field(default_factory=dict)
    raw: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> StepReply:
        act = data["action"]
        action: Action = (
            MoveTo(float(act["angle"]), float(act["distance"]))
            if act["type"] == "move_to"
            else Stop()
        )
        return cls(
            episode_id=str(data["episode_id"]),
            step=int(data["step"]),
            action=action,
            done=bool(data["done"]),
            end_reason=data.get("end_reason"),
            candidates=tuple(data.get("candidates", ())),
            reasoning=data.get("reasoning") or {},
            raw=data,
        )


def panorama_npz(
    panorama: Panorama,
    *,
    pose: Pose | None = None,
    step: int | None = None,
    depth_format: str = "float32",
    send_semantics: bool = True,
    compress: bool = False,
) -> bytes:
    """The NPZ body of a step. ``depth_format``: ``float32`` metres (lossless) or ``uint16``
    millimetres (half the bytes). Semantic ids and labels go along when the panorama has
    them and ``send_semantics`` — simulation only: a robot has none."""
    if depth_format not in ("float32", "uint16"):
        raise ValueError(f"depth_format {depth_format!r}: use 'float32' or 'uint16'")
    from himemvln.serve.codec import depth_to_millimetres

    depth = panorama.depth if depth_format == "float32" else depth_to_millimetres(panorama.depth)
    semantic = panorama.semantic if send_semantics else None
    meta = _meta(pose, step, panorama.labels if semantic is not None else None)
    return encode_npz(panorama.rgb, depth, semantic=semantic, meta=meta, compress=compress)


def panorama_files(
    panorama: Panorama, *, rgb_format: str = "JPEG", quality: int = 90
) -> list[tuple[str, tuple[str, bytes, str]]]:
    """Multipart files: 12 colour images (JPEG or PNG) and 12 16-bit depth PNGs (mm)."""
    ext, mime = ("jpg", "image/jpeg") if rgb_format.upper() == "JPEG" else ("png", "image/png")
    files = [
        ("rgb", (f"rgb_{k}.{ext}", encode_rgb_image(v, rgb_format, quality), mime))
        for k, v in enumerate(panorama.rgb)
    ]
    files += [
        ("depth", (f"depth_{k}.png", encode_depth_png(v), "image/png"))
        for k, v in enumerate(panorama.depth)
    ]
    return files


def _meta(pose: Pose | None, step: int | None, labels: Mapping[int, Any] | None) -> dict[str, Any]:
    meta: dict[str, Any] = {}
    if pose is not None:
        meta["pose"] = {
            "position": [float(v) for v in pose.position],
            "heading": float(pose.heading),
        }
    if step is not None:
        meta["step"] = int(step)
    if labels:
        meta["labels"] = labels_to_json(labels)
    return meta


class NavigatorClient:
    """A client of one navigator server (a context manager; ``close`` when done)."""

    def __init__(
        self,
        base_url: str,
        *,
        token: str | None = None,
        token_env: str = DEFAULT_TOKEN_ENV,
        timeout_s: float = 120.0,
        connect_timeout_s: float = 5.0,
        retries: int = 3,
        backoff_s: float = 0.5,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        token = token if token is not None else (os.environ.get(token_env, "").strip() or None)
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.retries = max(0, retries)
        self.backoff_s = backoff_s
        self._http = httpx.Client(
            base_url=base_url.rstrip("/"),
            headers=headers,
            timeout=httpx.Timeout(timeout_s, connect=connect_timeout_s),
            transport=transport,
        )
        self._next_step: dict[str, int] = {}

    def __enter__(self) -> NavigatorClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    # -- transport ------------------------------------------------------------------------------
    def _request(self, method: str, url: str, *, idempotent: bool = True, **kwargs: Any) -> Any:
        attempt = 0
        while True:
            try:
                response = self._http.request(method, url, **kwargs)
            except httpx.TransportError as exc:
                never_sent = isinstance(exc, httpx.ConnectError | httpx.ConnectTimeout)
                if attempt >= self.retries or not (idempotent or never_sent):
                    raise NavigatorServerError(
                        f"{method} {url}: {type(exc).__name__}: {exc}"
                    ) from exc
                self._wait(attempt, f"{type(exc).__name__}")
                attempt += 1
                continue
            if response.status_code < 400:
                return response.json()
            code, detail = _error_of(response)
            retry = response.status_code in RETRY_STATUSES or code == "busy"
            if retry and idempotent and attempt < self.retries:
                self._wait(attempt, f"HTTP {response.status_code} {code}")
                attempt += 1
                continue
            raise NavigatorServerError(
                f"{method} {url}: HTTP {response.status_code} ({code}): {detail}",
                status=response.status_code,
                code=code,
            )

    def _wait(self, attempt: int, why: str) -> None:
        delay = self.backoff_s * (2**attempt)
        log.warning("navigator server: %s; retrying in %.2f s", why, delay)
        time.sleep(delay)

    # -- the API --------------------------------------------------------------------------------
    def health(self) -> dict[str, Any]:
        return dict(self._request("GET", "/health"))

    def create_episode(self, instruction: str, *, seed: int = 0, label: str | None = None) -> str:
        settings: dict[str, Any] = {"seed": seed}
        if label is not None:
            settings["label"] = label
        body = {"instruction": instruction, "settings": settings}
        data = self._request("POST", "/v1/episodes", idempotent=False, json=body)
        episode_id = str(data["episode_id"])
        self._next_step[episode_id] = 0
        return episode_id

    def step(
        self,
        episode_id: str,
        panorama: Panorama,
        *,
        pose: Pose | None = None,
        step: int | None = None,
        form: str = "npz",
        depth_format: str = "float32",
        send_semantics: bool = True,
        compress: bool = False,
    ) -> StepReply:
        """Send a panorama, get the decision. ``form``: ``npz`` (one array archive) or
        ``images`` (JPEG colour + 16-bit PNG depth, multipart; no semantics)."""
        index = step if step is not None else self._next_step.get(episode_id, 0)
        url = f"/v1/episodes/{episode_id}/step"
        if form == "npz":
            body = panorama_npz(
                panorama,
                pose=pose,
                step=index,
                depth_format=depth_format,
                send_semantics=send_semantics,
                compress=compress,
            )
            data = self._request(
                "POST", url, content=body, headers={"Content-Type": "application/x-npz"}
            )
        elif form == "images":
            import json

            meta = json.dumps(_meta(pose, index, None))
            data = self._request("POST", url, files=panorama_files(panorama), data={"meta": meta})
        else:
            raise ValueError(f"form {form!r}: use 'npz' or 'images'")
        reply = StepReply.from_json(data)
        self._next_step[episode_id] = reply.step + 1
        return reply

    def executed(
        self, episode_id: str, turned: float, travelled: float, *, step: int | None = None
    ) -> dict[str, Any]:
        """Report the last move as the robot executed it (radians CCW, metres)."""
        index = step if step is not None else self._next_step.get(episode_id, 1) - 1
        body = {"turned": float(turned), "travelled": float(travelled), "step": index}
        return dict(self._request("POST", f"/v1/episodes/{episode_id}/executed", json=body))

    def episode(self, episode_id: str, *, records: bool = False) -> dict[str, Any]:
        params = {"records": "true"} if records else None
        return dict(self._request("GET", f"/v1/episodes/{episode_id}", params=params))

    def delete(self, episode_id: str, *, purge: bool = False) -> dict[str, Any]:
        params = {"purge": "true"} if purge else None
        self._next_step.pop(episode_id, None)
        return dict(self._request("DELETE", f"/v1/episodes/{episode_id}", params=params))


def _error_of(response: httpx.Response) -> tuple[str, str]:
    try:
        data = response.json()
    except ValueError:
        return "http_error", response.text[:500]
    if isinstance(data, dict):
        return str(data.get("code", "http_error")), str(data.get("detail", data))
    return "http_error", str(data)[:500]


__all__ = ["NavigatorClient", "NavigatorServerError", "StepReply", "panorama_files", "panorama_npz"]
