"""Request and response bodies of the REST api (the run spec itself is in `spec.py`)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Generic, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, JsonValue, ValidationInfo, field_validator
from steady_shared.params.run import WORKERS_MAX

from steady_api.spec import NO_NUL, RunSpec

T = TypeVar("T")

SAFE_ID = r"^[A-Za-z0-9_.-]*[A-Za-z0-9_-][A-Za-z0-9_.-]*$"
"""An id that is also a safe folder name: the protocol's id syntax (at most 64 of `A-Za-z0-9_.-`)
with at least one character that is not a dot, so never `.` or `..`."""
ActorId = Annotated[
    str,
    Field(
        pattern=SAFE_ID,
        max_length=64,
        description="[A-Za-z0-9_.-], 1 to 64 characters, not only dots.",
    ),
]
Seed = Annotated[int, Field(ge=0, le=2**32 - 1)]


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int


class Problem(BaseModel):
    """An error body: `detail` says what went wrong."""

    detail: str


class Conflict(BaseModel):
    """409: nothing was changed. For a state conflict, `state` is the run's current state and
    `allowed_actions` what it allows; other conflicts (a taken run id, no free worker slot) carry
    `detail` only."""

    detail: str
    state: str | None = None
    allowed_actions: list[str] | None = None


# -- users -----------------------------------------------------------------------------------
class UserCreate(_Request):
    name: str = Field(min_length=1, max_length=64, pattern=NO_NUL)
    role: Literal["admin", "operator", "robot"]
    run_id: str | None = Field(
        default=None,
        validate_default=True,
        description="Required for a robot (the one run it may use); not allowed for other roles.",
    )

    @field_validator("run_id")
    @classmethod
    def _robot_run(cls, value: str | None, info: ValidationInfo) -> str | None:
        role = info.data.get("role")
        if role == "robot" and not value:
            raise ValueError("a robot token must be bound to a run")
        if role in ("admin", "operator") and value is not None:
            raise ValueError("only robot tokens are bound to a run")
        return value

    actor_id: ActorId | None = Field(
        default=None,
        description="A robot token's one actor id: it registers only as this id and gets only its Zenoh "
        "login. Neither this nor actor_pool: any free slot of its run, each id it takes then held for "
        "it alone (refused at registration when the api hands out Zenoh logins).",
    )
    actor_pool: list[ActorId] | None = Field(
        default=None,
        min_length=1,
        max_length=WORKERS_MAX,
        description="A robot token's actor ids (a fleet sharing one token): it registers as one of them "
        "at a time, the first free one when it names none, and gets only their Zenoh logins.",
    )

    @field_validator("actor_id", "actor_pool")
    @classmethod
    def _robot_actor(cls, value: Any, info: ValidationInfo) -> Any:
        if value is not None and info.data.get("role") != "robot":
            raise ValueError("only a robot token is bound to actor ids")
        if info.field_name == "actor_pool" and value is not None:
            if info.data.get("actor_id") is not None:
                raise ValueError("give actor_id (one robot) or actor_pool (several), not both")
            if len(set(value)) != len(value):
                raise ValueError("actor_pool names an actor id twice")
        return value


class UserOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    name: str
    role: str
    run_id: str | None
    actor_id: str | None = None
    actor_pool: list[str] | None = None
    created_at: datetime


class UserCreated(UserOut):
    token: str = Field(description="Shown once; only its hash is stored.")


class Me(BaseModel):
    name: str
    role: str
    run_id: str | None
    user_id: int | None
    actor_id: str | None = None
    actor_pool: list[str] | None = None


# -- runs ------------------------------------------------------------------------------------
class RunOut(BaseModel):
    id: str
    name: str
    state: Literal["created", "running", "paused", "stopping", "finished", "failed"]
    spec: RunSpec | dict[str, JsonValue] = Field(
        description="The run spec; as stored (unvalidated) when it no longer validates (see spec_error)."
    )
    spec_error: str | None = Field(
        default=None, description="Why the stored spec no longer validates (the run cannot be started)."
    )
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    state_changed_at: datetime
    allowed_actions: list[str]
    num_timesteps: int
    total_timesteps: int
    n_updates: int
    episodes: int
    weights_version: int
    learner_online: bool
    learner_endpoint: str | None
    workers_online: int
    estopped: bool
    stop_reason: str | None
    error: str | None
    last_status_at: datetime | None
    counters: dict[str, int]
    metrics: dict[str, float]


class ActionRequest(_Request):
    reason: str = Field(default="", max_length=1000, pattern=NO_NUL)


# -- workers ---------------------------------------------------------------------------------
class RefusalReport(_Request):
    actor_id: ActorId
    reason: str = Field(
        min_length=1, max_length=2000, pattern=NO_NUL, description="What the robot refused, and why."
    )


class WorkerOut(BaseModel):
    slot: int
    actor_id: str
    role: Literal["train", "eval"] = Field(
        default="train",
        description="train: a training slot (0..workers-1, one noise stream); eval: an evaluation actor "
        "(numbered after the training slots, no noise stream, its steps not in the run's step count).",
    )
    online: bool
    last_seen: datetime | None
    steps: int
    episodes: int
    continuity_cost: float | None
    last_return: float | None
    noise_seed: int
    noise_resamples: int
    reseeds: int
    refusal: str | None = Field(
        default=None,
        description="Why the robot refused its assignment (its report), until it registers again.",
    )
    refused_at: datetime | None = None
    registered: bool
    registered_at: datetime
    weights_version: int | None = Field(
        default=None, description="Policy version of the worker's latest training episode report."
    )
    rollouts: int | None = Field(
        default=None,
        description="PPO/A2C: the worker's rollouts the learner trained on (its counter "
        "worker/{actor_id}/fragments); None when the learner reports none (SAC).",
    )
    stragglers: int | None = Field(
        default=None,
        description="PPO/A2C: rounds trained without this worker's rollout (worker/{actor_id}/stragglers).",
    )
    stale: int | None = Field(
        default=None,
        description="PPO/A2C: transitions of this worker refused as collected with an older policy "
        "version (worker/{actor_id}/stale).",
    )


class RegisterRequest(_Request):
    actor_id: ActorId | None = Field(
        default=None,
        description="Reuse this id (and its slot) if already registered; default worker-<slot> "
        "(eval-<n> for an evaluation actor).",
    )
    role: Literal["train", "eval"] = Field(
        default="train",
        description="train: claim a training slot; eval: join as an evaluation actor (only when the run's "
        "spec sets eval.every_steps; takes no training slot and no noise stream).",
    )


class ZenohEndpoints(BaseModel):
    mode: str
    connect: list[str]
    listen: list[str]
    user: str | None = Field(
        default=None,
        description="With Zenoh security on: the Zenoh user this actor logs in as (its actor id).",
    )
    password: str | None = Field(
        default=None,
        description="With Zenoh security on: that user's password (steady-actor puts it in "
        "STEADY_ZENOH_PASSWORD, never on a command line).",
    )


class Assignment(BaseModel):
    run_id: str
    actor_id: str
    role: Literal["train", "eval"] = "train"
    slot: int
    noise_seed: int
    spec: RunSpec
    zenoh: ZenohEndpoints
    argv: list[str] = Field(description="steady-actor arguments for this worker.")


class ReseedRequest(_Request):
    seed: Seed | None = Field(default=None, description="New noise seed; default a random one.")


class NoiseOut(BaseModel):
    strategy: str
    seed: int
    resample_count: int
    latent_dim: int
    action_dim: int
    weights_version: int
    sigma: list[list[float]]
    exploration_matrix: list[list[float]] | None = Field(
        description="The current matrix (None before the first draw): the resample_count-th standard "
        "normal draw of default_rng(seed), times sigma."
    )


# -- data ------------------------------------------------------------------------------------
class EpisodeOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    actor_id: str
    seq: int
    episode: int
    policy_version: int
    steps_total: int
    run_step: int
    length: int
    episode_return: float
    continuity_cost: float
    deterministic: bool
    achieved_hz: float
    jitter_p99_ms: float
    dropped_batches: int
    mean_abs_action_diff: float | None
    reward_primary: float | None
    reward_penalty: float | None
    noise_seed: int | None
    noise_resamples: int | None
    weights_timesteps: int | None
    eval_at_step: int | None
    cut: bool | None = Field(
        default=None,
        description="True: a stop, pause, estop or the step limit ended the episode, not the env "
        "(kept out of the curves and evaluations); null from an actor older than protocol version 5.",
    )
    intervened_steps: int | None = Field(
        default=None,
        description="Steps of the episode an intervention source (a person, a script) commanded instead "
        "of the policy; null from an actor older than protocol version 7.",
    )
    received_at: datetime


class EvaluationOut(BaseModel):
    """One evaluation point: the first `eval.episodes` deterministic episodes tagged with it."""

    num_timesteps: int = Field(description="The evaluation point (a multiple of eval.every_steps).")
    episodes: int
    complete: bool = Field(description="True once the point has eval.episodes episodes.")
    mean_return: float
    std_return: float = Field(description="Population standard deviation, as the learner's.")
    mean_continuity_cost: float
    mean_abs_action_diff: float | None


class Series(BaseModel):
    series: dict[str, list[Annotated[list[float], Field(min_length=2, max_length=2)]]] = Field(
        description="name -> [[step, value], ...] in step order, at most max_points per name."
    )
    available: list[str] = Field(description="Every series name this run has data for.")
    downsampling: str


class CheckpointOut(BaseModel):
    name: str
    size: int
    num_timesteps: int | None
    created_at: datetime


class Health(BaseModel):
    status: str
    checks: dict[str, Any] = Field(default_factory=dict)


Responses = dict[int | str, dict[str, Any]]
"""The `responses=` argument of a route."""

_DESCRIPTIONS = {
    401: "Missing or invalid token.",
    403: "The token's role may not do this (or a robot token of another run).",
    404: "No such id.",
    409: "Not allowed in the run's current state; nothing changed.",
    500: "The learner could not be started.",
}


def responses(*codes: int) -> Responses:
    """Documented error responses for a route (409 uses the Conflict body, the rest Problem)."""
    return {
        code: {"model": Conflict if code == 409 else Problem, "description": _DESCRIPTIONS.get(code, "")}
        for code in codes
    }
