"""The run specification accepted by `POST /api/v1/runs`, validated before anything is stored.

Hyperparameters use the RL Zoo's names (`hyperparams/sac.yml`) and are checked against the chosen
algorithm here, in the api, without importing torch: `SACHyperparams` mirrors the keys of
`steady_learner.params.SACParams` (a test keeps the two in step) and the same value rules. The
exploration strategy is validated by `steady_shared.exploration`, the module the learner and actors use.

Every model forbids unknown keys and is strict (no "5" for 5, no true for 1), so a 422 names the
field and the reason and nothing invalid reaches the database or the data plane.
"""

from __future__ import annotations

import ast
import math
import re
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    JsonValue,
    SerializerFunctionWrapHandler,
    ValidationInfo,
    field_validator,
    model_serializer,
)
from steady_shared.exploration import STRATEGIES, Exploration, ExplorationError

ALGORITHMS = ("sac",)
"""Algorithms the api can run today."""
PLANNED_ALGORITHMS = ("ppo", "a2c")
"""Algorithms the design names that are refused with "not supported yet"."""

POLICY_KWARGS = ("net_arch", "log_std_init", "use_expln", "clip_mean", "activation_fn", "n_critics")
"""policy_kwargs keys the learner accepts (`steady_learner.params.POLICY_KWARGS`)."""
ACTIVATIONS = ("nn.ReLU", "nn.Tanh", "nn.ELU", "nn.LeakyReLU", "nn.SiLU")
"""activation_fn values the learner accepts, written as the Zoo writes them."""
ROBOT_SIDE_KEYS = ("env_wrapper", "normalize", "frame_stack", "callback", "n_envs", "vec_env_wrapper")
"""Zoo keys that configure the environment side: refused with a pointer to `wrappers`/`env_kwargs`."""

ENV_PATTERN = r"^[A-Za-z_][A-Za-z0-9_.\-/]*(:[A-Za-z_][A-Za-z0-9_.]*)?$"
"""A gymnasium id (`Pendulum-v1`, `ns/Env-v0`) or `module:factory`."""
IMPORT_PATTERN = r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$"
CALLABLE_PATTERN = r"^[A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_.]*$"
WRAPPER_PATTERN = (
    r"^([A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_.]*"  # module:Class
    r"|[a-z_]+(,[A-Za-z_][A-Za-z0-9_]*=[A-Za-z0-9_.+-]+)*)$"  # a name: continuity_penalty,weight=0.5
)

STRICT = ConfigDict(extra="forbid", strict=True)

UInt31 = Annotated[int, Field(ge=0, le=2**31 - 1)]


class _Model(BaseModel):
    model_config = STRICT


def _finite(value: float, what: str) -> float:
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite")
    return value


def _sample_freq(value: int, what: str) -> int:
    if value == 0 or value < -1:
        raise ValueError(f"{what} must be -1 (once per episode) or >= 1, got {value}")
    return value


def parse_policy_kwargs(value: dict[str, Any] | str) -> dict[str, Any]:
    """policy_kwargs as a mapping, from a mapping or the Zoo's string `"dict(net_arch=[64, 64])"`
    (parsed with `ast`, never evaluated); ValueError naming the bad key."""
    if isinstance(value, str):
        try:
            tree = ast.parse(value.strip(), mode="eval").body
        except SyntaxError as error:
            raise ValueError(f"cannot parse {value!r}: {error.msg}") from None
        if isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id == "dict":
            if tree.args:
                raise ValueError("dict(...) takes keyword arguments only")
            value = {str(kw.arg): _literal_or_activation(kw.value) for kw in tree.keywords}
        elif isinstance(tree, ast.Dict):
            try:
                value = ast.literal_eval(tree)
            except ValueError:
                raise ValueError(f"{value!r} is not a literal mapping") from None
        else:
            raise ValueError(f"expected dict(...) or a mapping, got {value!r}")
    if not isinstance(value, dict):
        raise ValueError(f"expected a mapping, got {value!r}")
    unknown = sorted(str(k) for k in value if k not in POLICY_KWARGS)
    if unknown:
        raise ValueError(f"unsupported key(s) {', '.join(unknown)}; supported: {', '.join(POLICY_KWARGS)}")
    if "net_arch" in value:
        arch = value["net_arch"]
        layers = arch
        if isinstance(arch, dict):
            if set(arch) != {"pi", "qf"}:
                raise ValueError("net_arch: a mapping must have exactly the keys pi and qf")
            layers = [*arch["pi"], *arch["qf"]]
        if (
            not isinstance(layers, list)
            or not all(isinstance(n, int) and not isinstance(n, bool) and 0 < n <= 4096 for n in layers)
            or len(layers) > 16
        ):
            raise ValueError(f"net_arch: expected a list of at most 16 ints in 1..4096, got {arch!r}")
    if "activation_fn" in value and value["activation_fn"] not in ACTIVATIONS:
        raise ValueError(f"activation_fn: {value['activation_fn']!r} is not one of {', '.join(ACTIVATIONS)}")
    for key in ("log_std_init", "clip_mean"):
        if key in value:
            number = value[key]
            if isinstance(number, bool) or not isinstance(number, int | float) or not math.isfinite(number):
                raise ValueError(f"{key}: expected a finite number, got {number!r}")
    if "clip_mean" in value and value["clip_mean"] < 0:
        raise ValueError(f"clip_mean: must be >= 0, got {value['clip_mean']!r}")
    if "use_expln" in value and not isinstance(value["use_expln"], bool):
        raise ValueError(f"use_expln: expected true or false, got {value['use_expln']!r}")
    if "n_critics" in value:
        n = value["n_critics"]
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 10:
            raise ValueError(f"n_critics: expected an int in 1..10, got {n!r}")
    return dict(value)


def _literal_or_activation(node: ast.expr) -> Any:
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "nn":
        return f"nn.{node.attr}"
    try:
        return ast.literal_eval(node)
    except ValueError:
        raise ValueError(f"{ast.unparse(node)!r} is not a literal value") from None


class SACHyperparams(_Model):
    """SAC hyperparameters with the RL Zoo's names; every field optional (the learner's defaults
    apply). Unknown keys are refused by name."""

    policy: Literal["MlpPolicy"] | None = None
    learning_rate: float | str | None = Field(default=None, description="A number > 0 or lin_<x>.")
    buffer_size: int | None = Field(default=None, ge=1, le=10**8)
    learning_starts: int | None = Field(default=None, ge=0)
    batch_size: int | None = Field(default=None, ge=1, le=65536)
    tau: float | None = Field(default=None, gt=0, le=1)
    gamma: float | None = Field(default=None, ge=0, le=1)
    train_freq: int | list[int | str] | None = Field(default=None, description='n, or [n, "step"|"episode"]')
    gradient_steps: int | None = Field(default=None, ge=-1, description="-1 or >= 1.")
    ent_coef: float | str | None = Field(default=None, description="A number >= 0, auto or auto_<x>.")
    target_update_interval: int | None = Field(default=None, ge=1)
    target_entropy: float | str | None = Field(default=None, description="A number or auto.")
    use_sde: bool | None = None
    sde_sample_freq: int | None = Field(default=None, ge=-1, description="-1 or >= 1.")
    use_sde_at_warmup: bool | None = None
    policy_kwargs: dict[str, JsonValue] | str | None = None
    n_timesteps: int | None = Field(default=None, description="Refused: set the run's total_timesteps.")

    @field_validator("learning_rate")
    @classmethod
    def _learning_rate(cls, value: float | str | None) -> float | str | None:
        if isinstance(value, str):
            if not re.fullmatch(r"lin_[0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?", value):
                raise ValueError(f"expected a number or lin_<x>, got {value!r}")
            if float(value[4:]) <= 0:
                raise ValueError(f"lin_<x> needs x > 0, got {value!r}")
        elif value is not None and (not math.isfinite(value) or value <= 0):
            raise ValueError(f"must be a finite number > 0, got {value!r}")
        return value

    @field_validator("tau", "gamma")
    @classmethod
    def _finite_float(cls, value: float | None, info: ValidationInfo) -> float | None:
        return None if value is None else _finite(value, str(info.field_name))

    @field_validator("train_freq")
    @classmethod
    def _train_freq(cls, value: int | list[int | str] | None) -> int | list[int | str] | None:
        if value is None:
            return None
        if isinstance(value, int):
            if value < 1:
                raise ValueError(f"must be >= 1, got {value}")
            return value
        if (
            len(value) != 2
            or isinstance(value[0], bool)
            or not isinstance(value[0], int)
            or value[0] < 1
            or value[1] not in ("step", "episode")
        ):
            raise ValueError(f'expected n >= 1 or [n, "step"|"episode"], got {value!r}')
        return value

    @field_validator("gradient_steps")
    @classmethod
    def _gradient_steps(cls, value: int | None) -> int | None:
        if value == 0:
            raise ValueError("must be -1 or >= 1, got 0")
        return value

    @field_validator("ent_coef")
    @classmethod
    def _ent_coef(cls, value: float | str | None) -> float | str | None:
        if isinstance(value, str):
            if value != "auto" and not re.fullmatch(r"auto_[0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?", value):
                raise ValueError(f"expected a number, auto or auto_<x>, got {value!r}")
        elif value is not None and (not math.isfinite(value) or value < 0):
            raise ValueError(f"must be a finite number >= 0, got {value!r}")
        return value

    @field_validator("target_entropy")
    @classmethod
    def _target_entropy(cls, value: float | str | None) -> float | str | None:
        if isinstance(value, str) and value != "auto":
            raise ValueError(f"expected a number or auto, got {value!r}")
        if isinstance(value, float):
            _finite(value, "target_entropy")
        return value

    @field_validator("sde_sample_freq")
    @classmethod
    def _sde_sample_freq(cls, value: int | None) -> int | None:
        return None if value is None else _sample_freq(value, "sde_sample_freq")

    @field_validator("policy_kwargs")
    @classmethod
    def _policy_kwargs(cls, value: dict[str, Any] | str | None) -> dict[str, Any] | str | None:
        if value is not None:
            parse_policy_kwargs(value)
        return value

    @field_validator("n_timesteps")
    @classmethod
    def _n_timesteps(cls, value: int | None) -> int | None:
        if value is not None:
            raise ValueError("the budget is the run's total_timesteps; do not set n_timesteps")
        return value

    @model_serializer(mode="wrap")
    def _only_given(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        data: dict[str, Any] = handler(self)
        return {key: value for key, value in data.items() if value is not None}

    def given(self) -> dict[str, Any]:
        """The hyperparameters the user set, as they set them (the learner's defaults fill the rest)."""
        return self.model_dump(exclude_unset=True, exclude_none=True)


class ExplorationSpec(_Model):
    """The exploration strategy (`steady_shared.exploration.STRATEGIES`) and its parameters."""

    name: str = Field(default="gsde", description=f"One of {', '.join(STRATEGIES)}.")
    params: dict[str, int | float | bool | str] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _name(cls, value: str) -> str:
        if value not in STRATEGIES:
            raise ValueError(f"unknown exploration strategy {value!r}; choose one of {', '.join(STRATEGIES)}")
        return value


class EvalSpec(_Model):
    """Deterministic evaluation: `episodes` episodes each time the run passes a multiple of
    `every_steps` steps (0: no evaluation)."""

    every_steps: int = Field(default=0, ge=0, le=10**10)
    episodes: int = Field(default=5, ge=1, le=1000)


class RunSpec(_Model):
    """Everything a run needs; stored with the run, frozen once created."""

    name: str = Field(min_length=1, max_length=200, description="A label; the run id is derived from it.")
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
    algorithm: str = Field(default="sac", description="sac (ppo and a2c: not supported yet).")
    hyperparams: SACHyperparams = Field(default_factory=SACHyperparams)
    exploration: ExplorationSpec = Field(default_factory=ExplorationSpec)
    workers: int = Field(default=1, ge=1, le=256, description="Worker slots (one noise stream each).")
    seed: UInt31 = 0
    total_timesteps: int = Field(default=20_000, ge=1, le=10**10)
    control_hz: float = Field(default=0.0, ge=0, le=10_000, description="Actors' control rate, 0: free.")
    train_mode: Literal["ratio", "episodic"] = "ratio"
    sync_at_reset: bool = Field(default=False, description="Actors wait at reset for fresh weights.")
    eval: EvalSpec = Field(default_factory=EvalSpec)
    checkpoint_every_steps: int | None = Field(default=None, ge=1, le=10**10)

    @field_validator("algorithm")
    @classmethod
    def _algorithm(cls, value: str) -> str:
        if value in PLANNED_ALGORITHMS:
            raise ValueError(f"algorithm {value!r} is not supported yet (supported: {', '.join(ALGORITHMS)})")
        if value not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {value!r} (supported: {', '.join(ALGORITHMS)})")
        return value

    @field_validator("control_hz")
    @classmethod
    def _control_hz(cls, value: float) -> float:
        return _finite(value, "control_hz")

    @field_validator("exploration")
    @classmethod
    def _exploration(cls, value: ExplorationSpec, info: ValidationInfo) -> ExplorationSpec:
        hyper = info.data.get("hyperparams")
        freq = hyper.sde_sample_freq if isinstance(hyper, SACHyperparams) else None
        try:
            parsed = Exploration.parse(value.name, value.params, sde_sample_freq=-1 if freq is None else freq)
        except ExplorationError as error:
            raise ValueError(str(error)) from None
        if isinstance(hyper, SACHyperparams):
            if hyper.use_sde is not None and hyper.use_sde != parsed.use_sde:
                raise ValueError(
                    f"strategy {value.name!r} {'uses' if parsed.use_sde else 'does not use'} SDE but "
                    f"hyperparams.use_sde is {str(hyper.use_sde).lower()}"
                )
            given = value.params.get("sample_freq")
            if freq is not None and given not in (None, 0) and given != freq:
                raise ValueError(
                    f"params.sample_freq ({given}) disagrees with hyperparams.sde_sample_freq ({freq})"
                )
        return value

    def exploration_strategy(self) -> Exploration:
        """The validated strategy with its defaults filled in."""
        freq = self.hyperparams.sde_sample_freq
        return Exploration.parse(
            self.exploration.name, self.exploration.params, sde_sample_freq=-1 if freq is None else freq
        )

    def stored(self) -> dict[str, Any]:
        """The JSON form kept in the database (hyperparameters as the user gave them)."""
        data = self.model_dump(mode="json")
        data["hyperparams"] = self.hyperparams.given()
        return data

    @classmethod
    def from_stored(cls, data: dict[str, Any]) -> RunSpec:
        return cls.model_validate(data, strict=False)
