"""The request and response models of the navigator server's HTTP API (pydantic).

Requests forbid unknown keys (a typo is an error that names the key, not a silently ignored
field) and non-finite numbers. Responses built from the agent's records ignore keys they do not
know, so the agent's log can grow without breaking clients.

Angles are radians counter-clockwise from the panorama's heading (view 0), in [0, 2pi);
distances are metres; poses are in the Habitat frame of ARCHITECTURE.md (y up, heading 0 looks
along -z, headings CCW). :mod:`himemvln.serve.ros2` converts ROS odometry to that frame.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

EPISODE_ID_PATTERN = r"^[0-9a-f]{32}$"
MAX_LABELS = 100_000  # the codec's default limit: semantic ids in one panorama

EpisodeStatus = Literal["active", "stopped", "truncated", "deleted", "expired", "interrupted"]
EndReason = Literal["stopped", "truncated"]


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class _Response(BaseModel):
    model_config = ConfigDict(extra="ignore")


# -- requests ---------------------------------------------------------------------------------
class EpisodeSettings(_Request):
    """Per-episode settings a client may choose."""

    seed: int = Field(0, ge=0, le=2**31 - 1, description="episode seed (as `eval` derives it)")
    label: str | None = Field(
        None, max_length=200, description="free text kept in the log, e.g. the robot's run name"
    )


class CreateEpisodeRequest(_Request):
    instruction: str = Field(min_length=1, max_length=4000)
    settings: EpisodeSettings = EpisodeSettings()


class PoseModel(_Request):
    """The simulator's pose or the robot's odometry, Habitat frame (metres, radians CCW)."""

    position: tuple[float, float, float]
    heading: float


class LabelModel(_Request):
    """What a semantic instance id stands for (simulation only)."""

    category: str = Field(min_length=1, max_length=100)
    room: str | None = Field(None, max_length=100)
    instance: int | None = None


class StepMeta(_Request):
    """Everything of a step request that is not an image: sent as the JSON form field
    ``meta`` of a multipart request, or as the 0-d string array ``meta`` inside an NPZ."""

    pose: PoseModel | None = None
    labels: dict[int, LabelModel] = Field(
        default_factory=dict,
        description="semantic id -> label, for the optional `semantic` array (simulation only)",
    )
    step: int | None = Field(
        None,
        ge=0,
        description="the decision step this panorama is for (0 first). When given, a retried "
        "request for the last step gets the same answer again instead of a second decision",
    )

    @field_validator("labels", mode="before")
    @classmethod
    def _bounded_labels(cls, value: Any) -> Any:
        # Counted on the parsed JSON, before a label model is built for each entry.
        if isinstance(value, dict) and len(value) > MAX_LABELS:
            raise ValueError(f"{len(value):,} labels, over the limit of {MAX_LABELS:,}")
        return value


class ExecutedRequest(_Request):
    """What the robot actually did with the last move (it may have been cut short)."""

    turned: float = Field(ge=-12.6, le=12.6, description="radians CCW from the panorama heading")
    travelled: float = Field(ge=0.0, le=100.0, description="metres moved forward")
    step: int | None = Field(None, ge=0, description="the decision step of the move")


# -- responses --------------------------------------------------------------------------------
class ErrorBody(_Response):
    detail: str
    code: str


class CreateEpisodeResponse(_Response):
    episode_id: str
    instruction: str
    settings: EpisodeSettings
    created_at: float
    idle_timeout_s: float
    max_decision_steps: int


class ActionModel(_Response):
    """``move_to``: turn to ``heading + angle`` (the panorama's heading), then go ``distance``
    metres forward (``forward_steps`` steps of 0.25 m). ``stop``: the episode is over."""

    type: Literal["move_to", "stop"]
    angle: float | None = None
    distance: float | None = None
    forward_steps: int | None = None


class CandidateModel(_Response):
    id: int
    angle: float
    distance: float
    direction: str
    text: str = ""
    novelty: float | None = None
    priority: float | None = None
    points_back: bool = False


class ReasoningModel(_Response):
    subgoals: list[str] = Field(default_factory=list)
    current_subgoal: int = 0
    progress: float = 0.0
    thought: str = ""


class DecisionModel(_Response):
    choice: int | None = Field(None, description="the chosen candidate id; null for STOP")
    parse_status: str = "no_llm"
    fallback_reason: str | None = None
    error: str | None = None
    llm_calls: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    llm_latency_s: float = 0.0


class LocalizationModel(_Response):
    node: int
    is_revisit: bool
    similarity: float
    threshold: float
    visit_count: int
    num_nodes: int


class LocalerSummary(_Response):
    """The Short-Term Localer: where the visual memory places the robot, and its prompt text."""

    enabled: bool = False
    text: str | None = None
    localization: LocalizationModel | None = None
    revisits: int = 0


class GlobalerSummary(_Response):
    """The Long-Term Globaler: the navigation schema, CameFrom, the origin, the last moves."""

    enabled: bool = False
    text: str | None = None
    navigation_schema: dict[str, Any] | None = None
    came_from: str | None = None
    origin: dict[str, Any] | None = None
    moves: int = 0


class StepTimings(_Response):
    """Milliseconds of the step up to the reply being built (the reply is what the log
    stores): ``total = read + server + queue + agent``; ``server`` includes ``decode``, the
    hop to a worker thread, the checkpoint and building the reply, not the log write or the
    hand-off after it (the reply's ``Server-Timing`` header covers the whole step); ``queue``
    is the wait for a free decision slot under load."""

    read_ms: float = Field(0.0, description="receiving the request body (transfer)")
    decode_ms: float = Field(description="parsing, decoding and validating the panorama")
    agent_ms: float = Field(description="the agent's decision (perception, memory, navigator)")
    server_ms: float = Field(
        description="the server's own work up to the reply built: all but transfer, queue and "
        "agent (the log write after it is in the Server-Timing header's `server`)"
    )
    queue_ms: float = Field(
        0.0, description="waiting for one of the server's decision slots (--max-concurrent-steps)"
    )
    server_cpu_ms: float = Field(
        0.0,
        description="CPU time of the server's own work in its worker thread (decode, "
        "checkpoint, reply): server_ms less the waits for a CPU on a loaded machine",
    )
    total_ms: float
    agent: dict[str, float] = Field(default_factory=dict, description="the agent's parts, s")


class StepResponse(_Response):
    episode_id: str
    step: int
    action: ActionModel
    candidates: list[CandidateModel]
    reasoning: ReasoningModel
    decision: DecisionModel
    localer: LocalerSummary
    globaler: GlobalerSummary
    timings: StepTimings
    semantics: bool = Field(description="whether semantic labels came with the panorama")
    done: bool = Field(description="the episode is over; no further step is accepted")
    end_reason: EndReason | None = None
    replayed: bool = Field(False, description="a retried request answered from the log")


class ExecutedResponse(_Response):
    episode_id: str
    step: int
    turned: float
    travelled: float


class HistoryEntry(_Response):
    step: int
    pose: PoseModel | None = None
    response: StepResponse
    executed: ExecutedRequest | None = None
    executed_assumed: bool = Field(
        False, description="no report came before the next step: the move counted as decided"
    )
    record: dict[str, Any] | None = Field(
        None, description="the agent's full record (prompts included): only with ?records=true"
    )


class EpisodeState(_Response):
    episode_id: str
    instruction: str
    settings: EpisodeSettings
    status: EpisodeStatus
    live: bool = Field(description="held by this server process (its memory is in RAM)")
    steps: int
    created_at: float
    last_active: float
    awaiting_executed: bool = False
    history: list[HistoryEntry] = Field(default_factory=list)
    summary: dict[str, Any] | None = Field(
        None, description="counters and memory state written when the episode ended"
    )


class DeleteResponse(_Response):
    episode_id: str
    status: EpisodeStatus
    purged: bool


class Health(_Response):
    status: Literal["ok"] = "ok"
    version: str
    active_episodes: int
    max_episodes: int
    navigator: str
    auth_required: bool
    uptime_s: float
