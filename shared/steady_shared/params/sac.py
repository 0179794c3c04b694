"""SAC hyperparameters as Steady accepts them, declared once (torch-free): learner, api and CLI all
validate with this module.

Each field of :class:`SACParams` carries its parser (type and range) and its meaning. Names and
value forms are the RL Zoo's (``hyperparams/sac.yml``): plain values, ``lin_<x>`` learning-rate
schedules, ``auto``/``auto_<x>`` entropy coefficients, ``train_freq`` as ``n`` or
``[n, "step"|"episode"]``, ``normalize`` (:mod:`steady_shared.params.normalize`) and ``policy_kwargs``
as a mapping or the Zoo's string ``"dict(log_std_init=-3, net_arch=[400, 300])"`` (read with ``ast``,
never evaluated). :class:`ZooParams` is what every algorithm's declaration shares (PPO and A2C:
:mod:`steady_shared.params.on_policy`).

Values get their type here, at parse time (:mod:`steady_shared.params.zoo_values`): ``n_timesteps: !!float
1e6`` becomes the int 1000000, an integer-valued key given 1500.5 is refused, and strings are never
read as numbers. Unknown keys are refused with the list of known ones; Zoo keys that cannot apply to
a Steady learner (wrappers, other buffers, ...) are refused with the reason.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any, ClassVar, Self

from steady_shared.exploration.strategies import Exploration
from steady_shared.params.normalize import NormalizeSpec, normalize, normalize_spec
from steady_shared.params.zoo_values import (
    NUMBER,
    HyperparamError,
    boolean,
    finite,
    integer,
    mapping_from_text,
    real,
    schedule,
)

__all__ = [
    "ACTIVATIONS",
    "ALWAYS_REFUSED",
    "NOT_APPLICABLE",
    "POLICY_KWARGS",
    "RUN_SPEC_REFUSED",
    "HyperparamError",
    "SACParams",
    "ZooParams",
    "about",
    "check_exploration",
    "describe",
    "known_keys",
    "parse_hyperparams",
    "policy_kwargs_parser",
]

ACTIVATIONS = ("nn.ReLU", "nn.Tanh", "nn.ELU", "nn.LeakyReLU", "nn.SiLU")
"""activation_fn values of policy_kwargs, written as the Zoo writes them (the actor reproduces these)."""
POLICY_KWARGS = ("net_arch", "log_std_init", "use_expln", "clip_mean", "activation_fn", "n_critics")
"""policy_kwargs keys of SB3's SAC MlpPolicy that the actor's numpy policy reproduces (SB3's SAC policy
has no full_std argument: its gSDE std is always a full [latent, action] matrix)."""

_ACTOR_SIDE = (
    "configure it on the actor (the run's env, env_kwargs and wrappers): the learner never sees the env"
)
ALWAYS_REFUSED: dict[str, str] = {
    "env_wrapper": f"an environment wrapper; {_ACTOR_SIDE}",
    "vec_env_wrapper": f"a vectorised-env wrapper; {_ACTOR_SIDE}",
    "frame_stack": f"frame stacking belongs to the environment; {_ACTOR_SIDE}",
    "env_kwargs": f"environment arguments; {_ACTOR_SIDE}",
    "monitor_kwargs": f"the episode monitor runs with the environment; {_ACTOR_SIDE}",
    "callback": "SB3 callbacks hook into learn(), which Steady's learner does not run (it calls train())",
    "seed": "a learner setting: the run's seed (steady-learner --seed)",
    "device": "a learner setting (steady-learner --device)",
    "verbose": "a learner setting: the learner logs through Python logging",
    "tensorboard_log": "a learner setting: the learner writes TensorBoard logs to its run folder",
}
"""Zoo (and SB3 constructor) keys that cannot apply to any Steady learner, with the reason given."""
NOT_APPLICABLE: dict[str, str] = {
    **ALWAYS_REFUSED,
    "n_envs": "each actor steps one environment: add actors (the run's workers) instead",
    "noise_type": "action noise is an exploration strategy: choose normal or ou as the run's exploration",
    "noise_std": "action noise is an exploration strategy: set the strategy's sigma",
    "action_noise": "action noise is an exploration strategy: choose it as the run's exploration",
    "replay_buffer_class": "the learner fills SB3's plain ReplayBuffer from the network (no HER buffer)",
    "replay_buffer_kwargs": "the learner's replay buffer is filled from the network and not configurable",
    "optimize_memory_usage": "the learner's replay buffer is filled from the network and not configurable",
}
"""Zoo (and SB3 constructor) keys that cannot apply to a Steady SAC learner, with the reason given."""

RUN_SPEC_REFUSED = {"n_timesteps": "the budget is the run's total_timesteps; do not set n_timesteps"}
"""Keys a REST run spec sets elsewhere (api and CLI pass this as `refuse`)."""


# -- value parsers: each takes the raw value and returns it typed, or raises ValueError ----------
def ent_coef(value: Any) -> float | str:
    if isinstance(value, str):
        if value != "auto" and not re.fullmatch(f"auto_{NUMBER}", value):
            raise ValueError(f"expected a number >= 0, auto or auto_<x>, got {value!r}")
        if value != "auto" and float(value[5:]) <= 0:
            raise ValueError(f"auto_<x> needs an initial value x > 0, got {value!r}")
        return value
    number = finite(value)
    if number < 0:
        raise ValueError(f"must be >= 0, got {value!r}")
    return number


def target_entropy(value: Any) -> float | str:
    if value == "auto":
        return "auto"
    if isinstance(value, str):
        raise ValueError(f"expected a number or auto, got {value!r}")
    return finite(value)


def train_freq(value: Any) -> int | list[int | str]:
    """``n`` (steps) stays an int; ``[n, unit]`` (a list or tuple) becomes a list."""
    if isinstance(value, list | tuple):
        if len(value) != 2 or value[1] not in ("step", "episode"):
            raise ValueError(f'expected n or [n, "step"|"episode"], got {value!r}')
        return [integer(1, 10**6)(value[0]), str(value[1])]
    return integer(1, 10**6)(value)


def policy(value: Any) -> str:
    if value != "MlpPolicy":
        raise ValueError(f"only MlpPolicy is supported (observations are flat vectors), got {value!r}")
    return "MlpPolicy"


def policy_kwargs_parser(
    parsers: Mapping[str, Callable[[Any], Any]], refused: Mapping[str, str] | None = None
) -> Callable[[Any], dict[str, Any]]:
    """A policy_kwargs parser: a mapping (or the Zoo's ``dict(...)`` string) of `parsers`' keys, each
    typed by its parser; keys in `refused` are refused with their reason, other keys by name."""
    supported = ", ".join(parsers)

    def parse(value: Any) -> dict[str, Any]:
        if isinstance(value, str):
            value = mapping_from_text(value)
        if not isinstance(value, Mapping):
            raise ValueError(f"expected a mapping or dict(...), got {value!r}")
        for key in value:
            if refused and key in refused:
                raise ValueError(f"{key} cannot be set: {refused[key]}")
        unknown = sorted(str(k) for k in value if k not in parsers)
        if unknown:
            raise ValueError(f"unsupported key(s) {', '.join(unknown)}; supported: {supported}")
        kwargs: dict[str, Any] = {}
        for key, raw in value.items():
            try:
                kwargs[key] = parsers[key](raw)
            except ValueError as error:
                raise ValueError(f"{key}: {error}") from None
        return kwargs

    return parse


def net_arch_parser(keys: tuple[str, str], *, both: bool) -> Callable[[Any], Any]:
    """net_arch as a list of layer sizes, or a mapping of `keys` to lists (all of them when `both`)."""

    def parse(value: Any) -> list[int] | dict[str, list[int]]:
        def layers(arch: Any) -> list[int]:
            if not isinstance(arch, list | tuple) or len(arch) > 16:
                raise ValueError(f"expected a list of at most 16 layer sizes in 1..4096, got {value!r}")
            try:
                return [integer(1, 4096)(n) for n in arch]
            except ValueError:
                raise ValueError(
                    f"expected a list of at most 16 layer sizes in 1..4096, got {value!r}"
                ) from None

        if isinstance(value, Mapping):
            given = sorted(map(str, value))
            if (set(value) != set(keys)) if both else not set(value) <= set(keys):
                which = "exactly" if both else "only"
                raise ValueError(f"a mapping must have {which} the keys {' and '.join(keys)}, got {given}")
            return {key: layers(value[key]) for key in keys if key in value}
        return layers(value)

    return parse


def activation(value: Any) -> str:
    if value not in ACTIVATIONS:
        raise ValueError(f"{value!r} is not one of {', '.join(ACTIVATIONS)}")
    return str(value)


policy_kwargs = policy_kwargs_parser(
    {
        "net_arch": net_arch_parser(("pi", "qf"), both=True),
        "log_std_init": real(-20.0, 20.0),
        "use_expln": boolean,
        "clip_mean": real(0.0, 100.0),
        "activation_fn": activation,
        "n_critics": integer(1, 10),
    }
)
"""SAC's policy_kwargs (POLICY_KWARGS keys), from a mapping or the Zoo's ``dict(...)`` string."""


# -- the declaration -------------------------------------------------------------------------------
def about(parse: Callable[[Any], Any], form: str, meaning: str) -> dict[str, Any]:
    """A field's metadata: its parser (type and range), the accepted form and its meaning."""
    return {"parse": parse, "form": form, "meaning": meaning}


NORMALIZE_ABOUT = about(
    normalize,
    "bool, or a mapping / dict(...) of norm_obs, norm_reward, clip_obs, clip_reward, gamma, epsilon",
    "Normalize observations and rewards with running statistics, as SB3's VecNormalize; the entry's "
    "gamma is the return's discount.",
)
"""Metadata of the ``normalize`` field every algorithm declares (a NormalizeSpec, None when off)."""
N_TIMESTEPS_ABOUT = about(integer(1, 10**10), "int 1..1e10", "The training budget in env steps.")
"""Metadata of the ``n_timesteps`` field (the budget) every algorithm declares."""


class ZooParams:
    """What every algorithm's declaration (a frozen dataclass of fields made with :func:`about`)
    shares: parsing a Zoo mapping key by key, describing the keys, building the params."""

    __dataclass_fields__: ClassVar[dict[str, Any]]  # subclasses are dataclasses
    ALGORITHM: ClassVar[str] = ""
    """The name in messages (``SAC``)."""
    REFUSED: ClassVar[Mapping[str, str]] = {}
    """Keys that cannot apply, with the reason."""
    # fields every algorithm declares (declared here for type checkers; the dataclasses define them)
    gamma: float
    use_sde: bool
    normalize: NormalizeSpec | None
    n_timesteps: int

    @classmethod
    def parsers(cls) -> dict[str, Callable[[Any], Any]]:
        """Each key's parser, in declaration order (``policy`` first)."""
        return {"policy": policy} | {f.name: f.metadata["parse"] for f in fields(cls)}

    @classmethod
    def known_keys(cls) -> tuple[str, ...]:
        """Every key :meth:`parse` accepts, in declaration order (``policy`` first)."""
        return tuple(cls.parsers())

    @classmethod
    def describe(cls) -> dict[str, dict[str, Any]]:
        """Each key's default, accepted form and meaning (for the api's schema and the docs)."""
        out: dict[str, dict[str, Any]] = {
            "policy": {
                "default": "MlpPolicy",
                "form": "MlpPolicy",
                "meaning": "The policy class (MlpPolicy only).",
            }
        }
        for f in fields(cls):
            default = {} if f.name == "policy_kwargs" else f.default
            out[f.name] = {"default": default, "form": f.metadata["form"], "meaning": f.metadata["meaning"]}
        return out

    @classmethod
    def parse(cls, raw: Mapping[str, Any], *, refuse: Mapping[str, str] | None = None) -> dict[str, Any]:
        """The given keys of `raw`, each typed and checked; `refuse` adds keys refused with a reason.

        Raises HyperparamError naming the first bad key: unknown keys with the list of known ones, keys
        in REFUSED (or `refuse`) with their reason."""
        if not isinstance(raw, Mapping):
            raise HyperparamError("hyperparams", f"expected a mapping, got {type(raw).__name__}")
        refused = {**cls.REFUSED, **(refuse or {})}
        parsers = cls.parsers()
        typed: dict[str, Any] = {}
        for key, value in raw.items():
            name = str(key)
            if name in refused:
                raise HyperparamError(name, f"cannot be set here: {refused[name]}")
            parser = parsers.get(name)
            if parser is None:
                known = ", ".join(key for key in parsers if key not in refused)
                raise HyperparamError(name, f"unknown {cls.ALGORITHM} hyperparameter (known: {known})")
            try:
                typed[name] = parser(value)
            except ValueError as error:
                raise HyperparamError(name, str(error)) from None
        return typed

    @classmethod
    def from_zoo(cls, raw: Mapping[str, Any]) -> Self:
        """Validate an RL Zoo style mapping (HyperparamError naming the first bad key)."""
        typed = cls.parse(raw)
        typed.pop("policy", None)
        if "normalize" in typed:
            typed["normalize"] = normalize_spec(typed["normalize"], typed.get("gamma"))
        params = cls(**typed)
        params.check()
        return params

    def check(self) -> None:
        """Rules between keys (HyperparamError naming one of them); none by default."""

    def to_dict(self) -> dict[str, Any]:
        """A plain mapping, as stored with the run (:meth:`from_zoo` reads it back)."""
        return asdict(self)


@dataclass(frozen=True)
class OffPolicyParams(ZooParams):
    """What SAC and TD3 share (:class:`SACParams`, :class:`steady_shared.params.td3.TD3Params`): the
    replay, the rollout and training schedule, gSDE, the budget. Frozen: stored with the run."""

    learning_rate: float | str = field(
        default=3e-4,
        metadata=about(
            schedule,
            "number > 0, or lin_<x>",
            "Adam's learning rate; lin_<x> decays linearly from x to 0 over the budget.",
        ),
    )
    buffer_size: int = field(
        default=1_000_000,
        metadata=about(integer(1, 10**8), "int 1..1e8", "Replay buffer capacity in transitions."),
    )
    learning_starts: int = field(
        default=100,
        metadata=about(
            integer(0, 10**10), "int >= 0", "Warm-up env steps (uniform random actions) before training."
        ),
    )
    batch_size: int = field(
        default=256,
        metadata=about(integer(1, 65536), "int 1..65536", "Minibatch size of each gradient step."),
    )
    tau: float = field(
        default=0.005,
        metadata=about(real(0.0, 1.0, low_open=True), "(0, 1]", "Polyak coefficient of the target critics."),
    )
    gamma: float = field(default=0.99, metadata=about(real(0.0, 1.0), "[0, 1]", "Discount factor."))
    train_freq: int | list[int | str] = field(
        default=1,
        metadata=about(
            train_freq,
            'int >= 1, or [n, "step"|"episode"]',
            'A rollout between trainings: n env steps, or n episodes with [n, "episode"].',
        ),
    )
    gradient_steps: int = field(
        default=1,
        metadata=about(
            integer(1, 10**6, minus_one=True),
            "-1 or int >= 1",
            "Gradient steps after each rollout; -1: as many as env steps the rollout collected.",
        ),
    )
    use_sde: bool = field(
        default=False,
        metadata=about(
            boolean,
            "bool",
            "Train a gSDE policy (SB3's default: false); without an --exploration, true explores with "
            "gsde and false with the algorithm's own noise (a given value must agree with the strategy).",
        ),
    )
    sde_sample_freq: int = field(
        default=-1,
        metadata=about(
            integer(1, 10**6, minus_one=True),
            "-1 or int >= 1",
            "Actors redraw the gSDE noise every n steps; -1: at every rollout start, as SB3 (every "
            'train_freq steps; once per episode with [1, "episode"]).',
        ),
    )
    use_sde_at_warmup: bool = field(
        default=False,
        metadata=about(boolean, "bool", "Warm up with gSDE noise instead of uniform random actions."),
    )
    policy_kwargs: dict[str, Any] = field(
        default_factory=dict,
        metadata=about(
            policy_kwargs, "mapping or dict(...)", f"Policy network options: {', '.join(POLICY_KWARGS)}."
        ),
    )
    normalize: NormalizeSpec | None = field(default=None, metadata=NORMALIZE_ABOUT)
    n_timesteps: int = field(default=20_000, metadata=N_TIMESTEPS_ABOUT)

    def train_every(self) -> tuple[int, str]:
        """train_freq as (n, unit) with unit 'step' or 'episode'."""
        if isinstance(self.train_freq, list):
            return int(self.train_freq[0]), str(self.train_freq[1])
        return int(self.train_freq), "step"

    def sb3_resampling(self, strategy: Exploration) -> Exploration:
        """`strategy` with the resample interval SB3's SAC gives it: SB3 draws a new gSDE matrix at the
        start of every rollout (``collect_rollouts``), so a ``sample_freq`` of -1 means every
        ``train_freq`` steps when the rollouts are steps; with rollouts of episodes it stays -1, the
        actors' once per episode. Other strategies (and n >= 1) come back as they are."""
        every, unit = self.train_every()
        if not strategy.use_sde or strategy.sample_freq != -1 or unit != "step":
            return strategy
        return Exploration.parse(strategy.name, {**strategy.params, "sample_freq": every})


@dataclass(frozen=True)
class SACParams(OffPolicyParams):
    """Hyperparameters of one SAC run, with the RL Zoo's names. Frozen: stored with the run."""

    ALGORITHM: ClassVar[str] = "SAC"
    REFUSED: ClassVar[Mapping[str, str]] = NOT_APPLICABLE

    ent_coef: float | str = field(
        default="auto",
        metadata=about(
            ent_coef,
            "number >= 0, auto or auto_<x>",
            "Entropy coefficient; auto: learned from 1.0, auto_<x>: learned from x.",
        ),
    )
    target_update_interval: int = field(
        default=1,
        metadata=about(
            integer(1, 10**6), "int >= 1", "Update the target critics every this many gradient steps."
        ),
    )
    target_entropy: float | str = field(
        default="auto",
        metadata=about(
            target_entropy, "number or auto", "Target entropy of a learned ent_coef; auto: -dim(A)."
        ),
    )


def known_keys() -> tuple[str, ...]:
    """Every SAC key parse_hyperparams accepts, in declaration order (``policy`` first)."""
    return SACParams.known_keys()


def describe() -> dict[str, dict[str, Any]]:
    """Each SAC key's default, accepted form and meaning (for the api's schema and the docs)."""
    return SACParams.describe()


def parse_hyperparams(raw: Mapping[str, Any], *, refuse: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The given SAC keys of `raw`, each typed and checked (:meth:`ZooParams.parse`)."""
    return SACParams.parse(raw, refuse=refuse)


def check_exploration(
    given: Mapping[str, Any], strategy: Exploration, strategy_params: Mapping[str, Any] | None = None
) -> None:
    """The given hyperparameters agree with the run's exploration strategy (HyperparamError if not):
    use_sde must match whether the strategy trains an SDE policy, and a given sde_sample_freq must match
    a `sample_freq` given to the strategy (`strategy_params`, as the user wrote them)."""
    freq = given.get("sde_sample_freq")
    chosen = (strategy_params or {}).get("sample_freq")
    if freq is not None and chosen not in (None, 0) and chosen != freq:
        raise HyperparamError(
            "sde_sample_freq",
            f"{freq} disagrees with the strategy's sample_freq ({chosen}): give one of them",
        )
    use_sde = given.get("use_sde")
    if use_sde is not None and use_sde != strategy.use_sde:
        alternative = "a non-SDE strategy such as gaussian" if not use_sde else "gsde or sde_obs"
        raise HyperparamError(
            "use_sde",
            f"{str(use_sde).lower()} disagrees with the exploration strategy {strategy.name!r}, which "
            f"{'trains' if strategy.use_sde else 'does not train'} an SDE policy: choose {alternative}, "
            "or leave use_sde out (the strategy decides)",
        )
