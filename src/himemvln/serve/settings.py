"""Settings of the navigator server: where it listens, its limits, and the agent it serves.

The agent half is the same :class:`~himemvln.eval.config.EvalConfig` an evaluation reads
(``--config FILE.yaml`` and ``--set key=value``), so a served episode runs exactly the agent
an evaluation with that file would run.
"""

from __future__ import annotations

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
    # A panorama decodes to at most this many bytes of arrays (guards against zip bombs).
    max_decoded_bytes: int = Field(256 * MIB, ge=1024)
    idle_timeout_s: float = Field(900.0, gt=0)
    max_episodes: int = Field(8, ge=1, le=1024)  # live episodes (each holds one agent)
    min_image_side: int = Field(16, ge=1)
    max_image_side: int = Field(1024, ge=16, le=8192)
    # Float depth above this is refused as "probably millimetres"; depth beyond the agent's
    # range (10 m) is clipped to it, as the simulators do.
    max_depth_m: float = Field(100.0, gt=0)
    agent: EvalConfig = EvalConfig()
