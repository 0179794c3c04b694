"""The run specification accepted by `POST /api/v1/runs`, validated before anything is stored.

Hyperparameters use the RL Zoo's names (`hyperparams/sac.yml`, `ppo.yml`, `a2c.yml`) and are
checked, without importing torch, by the run's algorithm's declaration (`steady_shared.params.by_algorithm`:
`SACParams`, `PPOParams`, `A2CParams`), the same the learner and the CLI use. Each key is a field of
`SACHyperparams` / `PPOHyperparams` / `A2CHyperparams` here only so that a 422 names it
(`body.hyperparams.tau`) and the OpenAPI schema documents it; its type, range and meaning come from the
shared module. The exploration strategy is validated by `steady_shared.exploration.strategies`, the module the
learner and actors use.

The run's own options (algorithm, train_mode, workers, seed, total_timesteps, control_hz, the
deadlines, barrier, eval, checkpoint_every_steps) are declared in `steady_shared.params.run`, the one
place the learner's, actor's, launcher's and CLI's flags also come from: each field here takes its
default, range and description from there (`_run_field`); its rules between fields stay here.

PPO and A2C: the Zoo's `n_envs` is the run's number of workers. `workers` and `hyperparams.n_envs`
are two names of one number: give either (or both, equal); the learner gets `n_envs = workers`.

Every model forbids unknown keys and is strict (no "5" for 5, no true for 1), so a 422 names the
field and the reason and nothing invalid reaches the database or the data plane. A stored spec that
no longer validates (written by an older api) is read with `read_stored`, which never raises.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Annotated, Any

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    JsonValue,
    SerializerFunctionWrapHandler,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    create_model,
    field_serializer,
    field_validator,
    model_serializer,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError
from steady_shared.exploration.strategies import STRATEGIES, Exploration, ExplorationError
from steady_shared.params.by_algorithm import params_class
from steady_shared.params.run import (
    ALGORITHMS,
    ON_POLICY,
    WORKERS_MAX,
    Barrier,
    TrainMode,
    option,
    options_for,
)
from steady_shared.params.sac import RUN_SPEC_REFUSED, HyperparamError, ZooParams, check_exploration
from steady_shared.params.td3 import TD3Params, check_td3_exploration
from steady_shared.protocol.spaces import RunSpaces

log = logging.getLogger(__name__)

ON_POLICY_STRATEGIES = {"gsde": True, "gaussian": False}
"""Exploration strategies of a PPO/A2C run, with the use_sde each means (the policy's own
distribution: a gSDE matrix per worker, or SB3's diagonal Gaussian)."""

API_REFUSED = RUN_SPEC_REFUSED
"""Hyperparameters the learner takes that a run spec sets elsewhere."""

MAX_SPACES_CHARS = 64_000
"""A run's declared spaces travel on the learner's command line: at most this much JSON."""
DEMOS_PATTERN = r"^[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)*$"
"""A demonstrations name: a relative path of id-syntax parts (Minari's `namespace/name-v0` too); the
validator also refuses `.` and `..` as a part."""
NO_NUL = r"^[^\x00]*$"
"""Free text the database stores or searches for: anything but NUL, which PostgreSQL's text types
cannot hold (refused on every backend alike)."""
ENV_PATTERN = r"^[A-Za-z_][A-Za-z0-9_.\-/]*(:[A-Za-z_][A-Za-z0-9_.]*)?$"
"""A gymnasium id (`Pendulum-v1`, `ns/Env-v0`) or `module:factory`."""
IMPORT_PATTERN = r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$"
CALLABLE_PATTERN = r"^[A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_.]*$"
WRAPPER_PATTERN = (
    r"^([A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_.]*"  # module:Class
    r"|[a-z_]+(,[A-Za-z_][A-Za-z0-9_]*=[A-Za-z0-9_.+-]+)*)$"  # a name: continuity_penalty,weight=0.5
)

STRICT = ConfigDict(extra="forbid", strict=True)


class _Model(BaseModel):
    model_config = STRICT


def _finite(value: float, what: str) -> float:
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite")
    return value


def _checked(declaration: type[ZooParams], key: str) -> Callable[[Any], Any]:
    """The shared rule for one hyperparameter key, as a pydantic validator (ValueError, typed value)."""

    def check(value: Any) -> Any:
        try:
            return declaration.parse({key: value}, refuse=API_REFUSED)[key]
        except HyperparamError as error:
            raise ValueError(str(error).removeprefix(f"{key}: ")) from None

    return check


class _Hyperparams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    @model_serializer(mode="wrap")
    def _only_given(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        data: dict[str, Any] = handler(self)
        return {key: value for key, value in data.items() if key in self.model_fields_set}

    def given(self) -> dict[str, Any]:
        """The hyperparameters the user set, typed (the learner's defaults fill the rest)."""
        return self.model_dump()


def _hyperparam_fields(declaration: type[ZooParams]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, about in declaration.describe().items():
        description = f"{about['form']}. {about['meaning']} Default: {about['default']!r}."
        if key in API_REFUSED:
            description = f"Refused: {API_REFUSED[key]}."
        out[key] = (
            Annotated[Any, BeforeValidator(_checked(declaration, key))],
            Field(default=None, description=description),
        )
    for key, reason in declaration.REFUSED.items():
        out[key] = (
            Annotated[Any, BeforeValidator(_checked(declaration, key))],
            Field(default=None, description=f"Refused: {reason}."),
        )
    return out


def _hyperparams_model(algorithm: str) -> type[_Hyperparams]:
    declaration = params_class(algorithm)
    name = f"{declaration.ALGORITHM}Hyperparams"
    model: type[_Hyperparams] = create_model(
        name,
        __base__=_Hyperparams,
        __doc__=f"{declaration.ALGORITHM} hyperparameters with the RL Zoo's names; every key optional (the "
        f"learner's defaults apply). Rules: steady_shared.params.by_algorithm.",
        **_hyperparam_fields(declaration),
    )
    return model


if TYPE_CHECKING:

    class SACHyperparams(_Hyperparams):
        """SAC hyperparameters with the RL Zoo's names."""

    class TD3Hyperparams(_Hyperparams):
        """TD3 hyperparameters with the RL Zoo's names (and the paper's gSDE keys)."""

    class PPOHyperparams(_Hyperparams):
        """PPO hyperparameters with the RL Zoo's names."""

    class A2CHyperparams(_Hyperparams):
        """A2C hyperparameters with the RL Zoo's names."""

else:
    SACHyperparams = _hyperparams_model("sac")
    TD3Hyperparams = _hyperparams_model("td3")
    PPOHyperparams = _hyperparams_model("ppo")
    A2CHyperparams = _hyperparams_model("a2c")

HYPERPARAMS: dict[str, type[_Hyperparams]] = {
    "sac": SACHyperparams,
    "td3": TD3Hyperparams,
    "ppo": PPOHyperparams,
    "a2c": A2CHyperparams,
}
"""The hyperparameter model of each algorithm."""


def _td3_exploration(value: ExplorationSpec, hyper: Any) -> ExplorationSpec:
    """A TD3 run's strategy: what its hyperparameters imply when none is named (use_sde: gsde,
    noise_type: normal or ou with noise_std as sigma, else none), and a named one must agree."""
    if not isinstance(hyper, _Hyperparams):
        return value if value.name is not None else value.model_copy(update={"name": "none"})
    given = hyper.given()
    try:
        params = TD3Params.from_zoo(given)
        if value.name is None:
            implied = params.implied_exploration()
            chosen = {"sigma": params.noise_std} if params.noise_std is not None else {}
            value = value.model_copy(update={"name": implied.name, "params": {**chosen, **value.params}})
        assert value.name is not None
        strategy = Exploration.parse(value.name, value.params, sde_sample_freq=params.sde_sample_freq)
        check_td3_exploration(params, given, strategy)
    except ExplorationError as error:
        raise ValueError(str(error)) from None
    except HyperparamError as error:
        raise ValueError(f"hyperparams.{error}") from None
    return value


def known_hyperparams(algorithm: str) -> tuple[str, ...]:
    """Hyperparameter keys a run spec of `algorithm` may set (for the "unknown key" message)."""
    declaration = params_class(algorithm)
    return tuple(k for k in declaration.known_keys() if k not in API_REFUSED)


def _unknown_keys(algorithm: str, given: Mapping[Any, Any]) -> list[InitErrorDetails]:
    model = HYPERPARAMS[algorithm]
    known = ", ".join(known_hyperparams(algorithm))
    name = params_class(algorithm).ALGORITHM
    return [
        InitErrorDetails(
            type=PydanticCustomError(
                "unknown_hyperparameter",
                "{message}",
                {"message": f"unknown {name} hyperparameter {str(key)!r} (known: {known})"},
            ),
            loc=(str(key),),
            input=value,
        )
        for key, value in given.items()
        if str(key) not in model.model_fields
    ]


def _refuse(loc: tuple[str, ...], message: str, given: Any) -> None:
    """Raise a validation error located at `loc` (inside the spec) with `message`."""
    raise ValidationError.from_exception_data(
        "RunSpec",
        [
            InitErrorDetails(
                type=PydanticCustomError("value_error", "{message}", {"message": message}),
                loc=loc,
                input=given,
            )
        ],
    )


class ExplorationSpec(_Model):
    """The exploration strategy (`steady_shared.exploration.strategies.STRATEGIES`) and its parameters."""

    name: str | None = Field(
        default=None,
        description=f"One of {', '.join(STRATEGIES)}. Default (null): what the hyperparameters imply, as in "
        "SB3 and the RL Zoo: gsde when use_sde is true, gaussian otherwise.",
    )
    params: dict[str, int | float | bool | str] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _name(cls, value: str | None) -> str | None:
        if value is not None and value not in STRATEGIES:
            raise ValueError(f"unknown exploration strategy {value!r}; choose one of {', '.join(STRATEGIES)}")
        return value


def _run_field(name: str) -> Any:
    """The field of the run option `name` (`steady_shared.params.run`): its default (None for an
    option whose process applies the default), range and description."""
    declared = option(name)
    default = None if declared.api_optional else declared.default
    return Field(default=default, description=declared.description(), ge=declared.low, le=declared.high)


class EvalSpec(_Model):
    """Deterministic evaluation: `episodes` episodes each time the run passes a multiple of
    `every_steps` steps (0: no evaluation), and `final_episodes` with the final weights."""

    every_steps: int = _run_field("eval_every_steps")
    episodes: int = _run_field("eval_episodes")
    final_episodes: int = _run_field("final_eval_episodes")


class RunSpec(_Model):
    """Everything a run needs; stored with the run, frozen once created."""

    name: str = Field(
        min_length=1, max_length=200, pattern=NO_NUL, description="A label; the run id is derived from it."
    )
    run_id: str | None = Field(
        default=None,
        pattern=r"^[A-Za-z0-9_.-]{1,64}$",
        description="Use this run id (e.g. the --run-id of a learner service started by compose); "
        "default: the name made id-safe plus 6 hex digits. 409 if taken.",
    )
    env: str = Field(
        max_length=200, pattern=ENV_PATTERN, description="A gymnasium id, or module:factory for a robot."
    )
    env_kwargs: dict[str, JsonValue] = Field(default_factory=dict)
    env_imports: list[Annotated[str, Field(max_length=200, pattern=IMPORT_PATTERN)]] = Field(
        default_factory=list,
        max_length=16,
        description="Modules the actor imports first (they register envs).",
    )
    wrappers: list[Annotated[str, Field(max_length=200, pattern=WRAPPER_PATTERN)]] = Field(
        default_factory=list,
        max_length=16,
        description="Wrappers applied in order on the actor: module:Class, or a registered name with "
        "its keys (history, continuity_penalty,weight=W, time_feature[,max_steps=N]; the actor checks "
        "the names and keys).",
    )
    spaces: dict[str, JsonValue] | None = Field(
        default=None,
        description="The run's observation and action spaces, declared before any robot says hello: "
        'e.g. {"observation": {"low": -8, "high": 8, "shape": [3]}, "action": {"low": [-2], "high": [2]}} '
        '("inf" / "-inf" for unbounded observation elements). A robot that announces other spaces is '
        "refused. Left out: the first robot the learner accepts fixes them.",
    )
    demos: str | None = Field(
        default=None,
        max_length=200,
        pattern=DEMOS_PATTERN,
        description="SAC/TD3: a Minari dataset the run learns from too, named by its folder in the api's "
        "demos folder (STEADY_DEMOS_DIR; steady-actor --record writes them): its transitions go into the "
        "replay buffer, and with demo_ratio into the demonstration buffer; its spaces become the run's "
        "when spaces are left out (docs/demonstrations.md).",
    )
    algorithm: str = _run_field("algorithm")
    hyperparams: SACHyperparams | PPOHyperparams | A2CHyperparams = Field(
        default_factory=dict,
        validate_default=True,
        description="The algorithm's hyperparameters (SACHyperparams, PPOHyperparams or A2CHyperparams).",
    )
    exploration: ExplorationSpec = Field(default_factory=ExplorationSpec, validate_default=True)
    """Validated even when left out: without a name, the strategy the hyperparameters imply (gsde with
    use_sde true, else gaussian)."""
    # the run options (steady_shared.params.run): default, range and description declared there
    workers: int = _run_field("workers")
    shared_noise: bool = _run_field("shared_noise")
    rollout_timeout_s: float | None = _run_field("rollout_timeout_s")
    min_workers: int | None = _run_field("min_workers")
    barrier: Barrier | None = _run_field("barrier")
    seed: int = _run_field("seed")
    total_timesteps: int = _run_field("total_timesteps")
    control_hz: float = _run_field("control_hz")
    train_mode: TrainMode = _run_field("train_mode")
    sync_at_reset: bool = _run_field("sync_at_reset")
    max_lead_steps: int = _run_field("max_lead_steps")
    demo_ratio: float = _run_field("demo_ratio")
    eval: EvalSpec = Field(default_factory=EvalSpec)
    checkpoint_every_steps: int | None = _run_field("checkpoint_every_steps")

    @field_validator("algorithm")
    @classmethod
    def _algorithm(cls, value: str) -> str:
        if value not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {value!r} (supported: {', '.join(ALGORITHMS)})")
        return value

    @field_validator(
        "hyperparams",
        mode="plain",
        json_schema_input_type=SACHyperparams | TD3Hyperparams | PPOHyperparams | A2CHyperparams,
    )
    @classmethod
    def _hyperparams(cls, value: Any, info: ValidationInfo) -> _Hyperparams:
        """The hyperparameters of the run's algorithm (SAC's when the algorithm itself was refused)."""
        algorithm = info.data.get("algorithm")
        if algorithm not in HYPERPARAMS:
            algorithm = "sac"
        model = HYPERPARAMS[algorithm]
        if isinstance(value, _Hyperparams):
            value = value.given()
        if not isinstance(value, Mapping):
            raise ValueError(f"expected a mapping of hyperparameters, got {type(value).__name__}")
        unknown = _unknown_keys(algorithm, value)
        if unknown:
            raise ValidationError.from_exception_data(model.__name__, unknown)
        return model.model_validate(value)

    @field_serializer("hyperparams")
    def _given_hyperparams(self, value: _Hyperparams) -> dict[str, Any]:
        return value.given()

    @field_validator("demos")
    @classmethod
    def _demos(cls, value: str | None) -> str | None:
        if value is not None and any(part in (".", "..") for part in value.split("/")):
            raise ValueError("a demonstrations name may not have '.' or '..' as a part")
        return value

    @field_validator("spaces")
    @classmethod
    def _spaces(cls, value: dict[str, JsonValue] | None) -> dict[str, JsonValue] | None:
        if value is None:
            return None
        text = RunSpaces.parse(value).dumps()  # SpacesError (a ValueError) names the field
        if len(text) > MAX_SPACES_CHARS:
            raise ValueError(
                f"the spaces take {len(text)} characters as JSON, more than the learner's command line "
                f"takes ({MAX_SPACES_CHARS}): give uniform bounds as one number with a shape"
            )
        return dict(json.loads(text))

    @field_validator("control_hz")
    @classmethod
    def _control_hz(cls, value: float) -> float:
        return _finite(value, "control_hz")

    @field_validator("rollout_timeout_s", "min_workers", "barrier")
    @classmethod
    def _on_policy_only(cls, value: Any, info: ValidationInfo) -> Any:
        if value is not None and info.data.get("algorithm") not in ON_POLICY:
            raise ValueError(f"only a ppo or a2c run has {info.field_name} (this run trains sac)")
        return value

    @field_validator("rollout_timeout_s")
    @classmethod
    def _timeout(cls, value: float | None) -> float | None:
        return None if value is None else _finite(value, "rollout_timeout_s")

    @field_validator("train_mode")
    @classmethod
    def _train_mode(cls, value: str, info: ValidationInfo) -> str:
        if value != "ratio" and info.data.get("algorithm") in ON_POLICY:
            raise ValueError(
                "a ppo or a2c run trains once per round of rollouts; train_mode is a sac setting"
            )
        return value

    @field_validator("sync_at_reset")
    @classmethod
    def _sync_at_reset(cls, value: bool, info: ValidationInfo) -> bool:
        if value and info.data.get("algorithm") in ON_POLICY:
            raise ValueError(
                "ppo and a2c workers wait for new weights after every rollout; sync_at_reset is a sac setting"
            )
        return value

    @model_validator(mode="after")
    def _workers_and_n_envs(self) -> RunSpec:
        """PPO/A2C: `hyperparams.n_envs` and `workers` are one number; the keys' joint rules
        (`params.check()`, e.g. squash_output needs use_sde) with n_envs = workers."""
        if self.algorithm not in ON_POLICY:
            return self
        given = self.hyperparams.given()
        n_envs = given.get("n_envs")
        if n_envs is not None and "workers" not in self.model_fields_set:
            if not 1 <= n_envs <= WORKERS_MAX:
                _refuse(
                    ("hyperparams", "n_envs"), f"at most {WORKERS_MAX} workers per run, got {n_envs}", n_envs
                )
            self.workers = n_envs
        elif n_envs is not None and n_envs != self.workers:
            _refuse(
                ("hyperparams", "n_envs"),
                f"{n_envs} disagrees with workers {self.workers}: n_envs is the number of workers, give one",
                n_envs,
            )
        if self.min_workers is not None and self.min_workers > self.workers:
            _refuse(
                ("min_workers",),
                f"{self.min_workers} is more than the run's {self.workers} worker(s)",
                self.min_workers,
            )
        use_sde = ON_POLICY_STRATEGIES.get(self.exploration_name)
        declaration = params_class(self.algorithm)
        try:
            implied = {} if use_sde is None else {"use_sde": use_sde}
            declaration.from_zoo({**implied, **given, "n_envs": self.workers})
        except HyperparamError as error:
            _refuse(
                ("hyperparams", error.key), str(error).removeprefix(f"{error.key}: "), given.get(error.key)
            )
        return self

    @field_validator("exploration")
    @classmethod
    def _exploration(cls, value: ExplorationSpec, info: ValidationInfo) -> ExplorationSpec:
        algorithm = info.data.get("algorithm")
        hyper = info.data.get("hyperparams")
        if algorithm == "td3":
            return _td3_exploration(value, hyper)
        if value.name is None:  # what the hyperparameters imply (SB3's use_sde default is false)
            use_sde = isinstance(hyper, _Hyperparams) and hyper.given().get("use_sde") is True
            value = value.model_copy(update={"name": "gsde" if use_sde else "gaussian"})
        if algorithm in ON_POLICY and value.name not in ON_POLICY_STRATEGIES:
            raise ValueError(
                f"a {algorithm} run explores with its policy's own distribution: gsde (use_sde true, a "
                f"matrix per worker) or gaussian (use_sde false), not {value.name}"
            )
        if not isinstance(hyper, _Hyperparams):
            return value  # the hyperparameters were refused: that error is reported on its own
        chosen = hyper.given()
        freq = chosen.get("sde_sample_freq")
        assert value.name is not None
        try:
            parsed = Exploration.parse(value.name, value.params, sde_sample_freq=-1 if freq is None else freq)
            check_exploration(chosen, parsed, value.params)
        except ExplorationError as error:
            raise ValueError(str(error)) from None
        except HyperparamError as error:
            raise ValueError(f"hyperparams.{error}") from None
        return value

    def option_values(self) -> dict[str, Any]:
        """The run options' values by option name (`steady_shared.params.run`; None: unset, the
        process's default applies)."""
        values: dict[str, Any] = {}
        for declared in options_for("api"):
            value: Any = self
            for part in str(declared.api).split("."):
                value = getattr(value, part)
            values[declared.name] = value
        return values

    @property
    def exploration_name(self) -> str:
        """The run's strategy (the one the hyperparameters imply when the spec named none)."""
        name = self.exploration.name
        assert name is not None  # filled in by validation
        return name

    def exploration_strategy(self) -> Exploration:
        """The validated strategy with its defaults filled in."""
        freq = self.hyperparams.given().get("sde_sample_freq")
        return Exploration.parse(
            self.exploration_name, self.exploration.params, sde_sample_freq=-1 if freq is None else freq
        )

    def stored(self) -> dict[str, Any]:
        """The JSON form kept in the database (hyperparameters as the user gave them)."""
        data = self.model_dump(mode="json")
        data["hyperparams"] = self.hyperparams.given()
        return data

    @classmethod
    def from_stored(cls, data: dict[str, Any]) -> RunSpec:
        """The stored spec, validated again (StoredSpecError if it no longer is valid)."""
        try:
            return cls.model_validate(data, strict=False)
        except ValidationError as error:
            raise StoredSpecError(_summary(error)) from None

    @classmethod
    def read_stored(cls, data: Any, run_id: str) -> tuple[RunSpec | dict[str, JsonValue], str | None]:
        """The stored spec for display: validated, or (when it no longer validates) the stored mapping
        as it is with the reason, logged. Never raises, so one bad row cannot break a listing."""
        try:
            return cls.from_stored(data if isinstance(data, dict) else {}), None
        except StoredSpecError as error:
            log.warning("run %s: its stored spec no longer validates: %s", run_id, error)
            raw = data if isinstance(data, dict) else {}
            return {str(k): v for k, v in raw.items() if _is_json(v)}, str(error)


class StoredSpecError(ValueError):
    """A run's stored spec does not validate any more; the message says which fields and why."""


def _summary(error: ValidationError) -> str:
    parts = [f"{'.'.join(map(str, e['loc'])) or 'spec'}: {e['msg']}" for e in error.errors()[:5]]
    return "; ".join(part.replace("Value error, ", "") for part in parts)


def _is_json(value: Any) -> bool:
    try:
        JSON_VALUE.validate_python(value)
    except ValidationError:
        return False
    return True


JSON_VALUE: TypeAdapter[JsonValue] = TypeAdapter(JsonValue)
