"""Settings of the navigator server: where it listens, its limits, and the agent it serves.

The agent half is the same :class:`~himemvln.eval.config.EvalConfig` an evaluation reads
(``--config FILE.yaml`` and ``--set key=value``), so a served episode runs exactly the agent
an evaluation with that file would run.
"""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from himemvln.eval.config import EvalConfig

DEFAULT_TOKEN_ENV = "HIMEMVLN_SERVE_TOKEN"
MIB = 1024 * 1024


class ServeSettings(BaseModel):
    """Everything ``create_app`` needs. Unknown keys are refused, like every config model."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    # The bearer token is read from this environment variable (never from a file or a flag,
    # so it does not end up in shell history or in a process listing).
    token_env: str = DEFAULT_TOKEN_ENV
    log_dir: Path = Path("runs/serve")
    max_request_bytes: int = Field(32 * MIB, ge=1024)
    # JSON bodies (create, executed) are a few hundred bytes; anything larger is refused
    # before it is read, so no client can make the server parse megabytes of JSON.
    max_json_bytes: int = Field(64 * 1024, ge=1024)
    # The step's metadata (pose, step index, labels): its own limit, in a multipart part or
    # in an NPZ member. A simulator house's labels are well under 1 MiB.
    max_meta_bytes: int = Field(2 * MIB, ge=1024)
    # A part of a multipart step: one image or the NPZ.
    max_part_bytes: int = Field(16 * MIB, ge=1024)
    # A panorama decodes to at most this many bytes of arrays (guards against zip bombs).
    max_decoded_bytes: int = Field(256 * MIB, ge=1024)
    idle_timeout_s: float = Field(900.0, gt=0)
    # Connection limits (see serve.server): the request line and headers must arrive within
    # header_timeout_s of the connection (or of the previous response); a body may pause at
    # most body_timeout_s between chunks; an idle keep-alive connection closes after
    # keep_alive_timeout_s; at most max_connections are open at once (others are refused).
    header_timeout_s: float = Field(10.0, gt=0, le=3600)
    body_timeout_s: float = Field(15.0, gt=0, le=3600)
    keep_alive_timeout_s: float = Field(5.0, gt=0, le=3600)
    max_connections: int = Field(64, ge=1, le=100_000)
    # Steps decoded and decided at once (None: one per CPU core); the other steps wait their
    # turn (timings.queue_ms). More than the cores only adds contention and memory.
    max_concurrent_steps: int | None = Field(None, ge=1, le=1024)
    # Host header values accepted (host names or addresses, without the port). None: in the
    # default no-token loopback mode only loopback names (localhost, 127.0.0.1, ::1), so a web
    # page cannot reach the server through DNS rebinding; any host once a token is required.
    allowed_hosts: tuple[str, ...] | None = None
    max_episodes: int = Field(8, ge=1, le=1024)  # live episodes (their memories; models shared)
    min_image_side: int = Field(16, ge=1)
    max_image_side: int = Field(1024, ge=16, le=8192)
    # Float depth above this is refused as "probably millimetres"; depth beyond the agent's
    # range (10 m) is clipped to it, as the simulators do.
    max_depth_m: float = Field(100.0, gt=0)
    agent: EvalConfig = EvalConfig()

    @property
    def decision_slots(self) -> int:
        return self.max_concurrent_steps or max(1, os.cpu_count() or 1)
