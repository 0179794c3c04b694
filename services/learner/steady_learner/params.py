"""SAC hyperparameters, named and written as in the RL Zoo.

`SACParams.from_zoo` accepts a mapping as found in an RL Zoo `hyperparams/sac.yml` entry: plain values,
`lin_<x>` linear schedules, `"auto"`/`"auto_<x>"` entropy coefficients, `train_freq` as an int or
`[n, "step"|"episode"]`, and `policy_kwargs` either as a mapping or as the Zoo's string
`"dict(log_std_init=-3, net_arch=[400, 300])"`. The string is parsed with `ast`, never evaluated.
Unknown keys are refused by name, and so are Zoo keys that belong to the robot side (env wrappers,
normalisation, frame stacking), which the learner cannot apply.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import torch.nn as nn
from steady_shared.exploration import Exploration

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "nn.ReLU": nn.ReLU,
    "nn.Tanh": nn.Tanh,
    "nn.ELU": nn.ELU,
    "nn.LeakyReLU": nn.LeakyReLU,
    "nn.SiLU": nn.SiLU,
}
"""activation_fn names accepted in policy_kwargs (the Zoo writes them as `nn.ReLU`)."""

POLICY_KWARGS = {
    "net_arch",
    "log_std_init",
    "use_expln",
    "clip_mean",
    "activation_fn",
    "n_critics",
}
"""policy_kwargs keys SAC's MlpPolicy takes that the actor's numpy policy reproduces. (SB3's SAC policy
has no full_std argument: its gSDE std is always a full [latent, action] matrix.)"""

ROBOT_SIDE_KEYS = {"env_wrapper", "normalize", "frame_stack", "callback", "n_envs", "vec_env_wrapper"}
"""Zoo keys that describe the environment side: the learner never sees the environment."""


class ParamsError(ValueError):
    """A hyperparameter was unknown or had a value SAC cannot use; the message names it."""


def _linear_schedule(initial: float) -> Callable[[float], float]:
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def _as_float(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ParamsError(f"{key}: expected a number, got {value!r}")
    try:
        return float(value)
    except ValueError:
        raise ParamsError(f"{key}: expected a number, got {value!r}") from None


def _as_int(key: str, value: Any, *, minimum: int) -> int:
    number = _as_float(key, value)
    if number != int(number) or number < minimum:
        raise ParamsError(f"{key}: expected an integer >= {minimum}, got {value!r}")
    return int(number)


def _parse_policy_kwargs(value: Any) -> dict[str, Any]:
    if isinstance(value, str):
        try:
            tree = ast.parse(value.strip(), mode="eval").body
        except SyntaxError as error:
            raise ParamsError(f"policy_kwargs: cannot parse {value!r}: {error.msg}") from None
        if isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id == "dict":
            if tree.args:
                raise ParamsError("policy_kwargs: dict(...) takes keyword arguments only")
            value = {kw.arg: _literal_or_activation(kw.value) for kw in tree.keywords}
        elif isinstance(tree, ast.Dict):
            value = ast.literal_eval(tree)
        else:
            raise ParamsError(f"policy_kwargs: expected dict(...) or a mapping, got {value!r}")
    if not isinstance(value, Mapping):
        raise ParamsError(f"policy_kwargs: expected a mapping, got {value!r}")
    kwargs = dict(value)
    unknown = set(kwargs) - POLICY_KWARGS
    if unknown:
        raise ParamsError(
            f"policy_kwargs: unsupported key(s) {', '.join(sorted(map(str, unknown)))}; "
            f"supported: {', '.join(sorted(POLICY_KWARGS))}"
        )
    if "net_arch" in kwargs:
        arch = kwargs["net_arch"]
        if isinstance(arch, Mapping):
            if set(arch) != {"pi", "qf"}:
                raise ParamsError("policy_kwargs.net_arch: a mapping must have exactly the keys pi and qf")
            layers = [*arch["pi"], *arch["qf"]]
        else:
            layers = arch
        if not isinstance(layers, list) or not all(isinstance(n, int) and n > 0 for n in layers):
            raise ParamsError(f"policy_kwargs.net_arch: expected a list of positive ints, got {arch!r}")
    if "activation_fn" in kwargs:
        name = kwargs["activation_fn"]
        if name not in ACTIVATIONS:
            raise ParamsError(
                f"policy_kwargs.activation_fn: {name!r} is not one of {', '.join(sorted(ACTIVATIONS))}"
            )
    for key in ("log_std_init", "clip_mean"):
        if key in kwargs:
            kwargs[key] = _as_float(f"policy_kwargs.{key}", kwargs[key])
    for key in ("use_expln",):
        if key in kwargs and not isinstance(kwargs[key], bool):
            raise ParamsError(f"policy_kwargs.{key}: expected true or false, got {kwargs[key]!r}")
    return kwargs


def _literal_or_activation(node: ast.expr) -> Any:
    """A literal, or an activation written as `nn.Name` (kept as its string name)."""
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "nn":
        return f"nn.{node.attr}"
    try:
        return ast.literal_eval(node)
    except ValueError:
        raise ParamsError(f"policy_kwargs: {ast.unparse(node)!r} is not a literal value") from None


@dataclass(frozen=True)
class SACParams:
    """Hyperparameters of one SAC run, with the RL Zoo's names. Frozen: stored with the run."""

    learning_rate: float | str = 3e-4
    """A constant, or `lin_<x>` for a linear decay from x to 0 over the budget."""
    buffer_size: int = 1_000_000
    learning_starts: int = 100
    """Steps of warm-up (uniform random actions, or gSDE if use_sde_at_warmup) before training."""
    batch_size: int = 256
    tau: float = 0.005
    gamma: float = 0.99
    train_freq: int | list[int | str] = 1
    """With gradient_steps, sets the update-to-data ratio; `[1, "episode"]` means episodic training."""
    gradient_steps: int = 1
    """-1 means as many gradient steps as env steps collected."""
    ent_coef: float | str = "auto"
    target_update_interval: int = 1
    target_entropy: float | str = "auto"
    use_sde: bool = True
    sde_sample_freq: int = -1
    """Noise resample interval n for the actors; -1 = once per episode."""
    use_sde_at_warmup: bool = False
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    n_timesteps: int = 20_000
    """The training budget in env steps (counts the transitions the learner accepted)."""

    @classmethod
    def from_zoo(cls, raw: Mapping[str, Any]) -> SACParams:
        """Validate an RL Zoo style mapping; raise ParamsError naming the first bad key."""
        known = {f.name for f in fields(cls)}
        values: dict[str, Any] = {}
        for key, value in raw.items():
            if key == "policy":
                if value != "MlpPolicy":
                    raise ParamsError(f"policy: only MlpPolicy is supported, got {value!r}")
                continue
            if key in ROBOT_SIDE_KEYS:
                raise ParamsError(f"{key}: this is an environment-side setting; configure it on the actor")
            if key not in known:
                raise ParamsError(f"unknown SAC hyperparameter {key!r}")
            values[key] = value
        params = cls(**values)
        params.validate()
        return params

    def validate(self) -> None:
        """Raise ParamsError for the first value SAC cannot use."""
        lr = self.learning_rate
        if isinstance(lr, str):
            if not lr.startswith("lin_"):
                raise ParamsError(f"learning_rate: expected a number or lin_<x>, got {lr!r}")
            _as_float("learning_rate", lr[4:])
        elif _as_float("learning_rate", lr) <= 0:
            raise ParamsError(f"learning_rate: must be > 0, got {lr!r}")
        _as_int("buffer_size", self.buffer_size, minimum=1)
        _as_int("learning_starts", self.learning_starts, minimum=0)
        _as_int("batch_size", self.batch_size, minimum=1)
        _as_int("target_update_interval", self.target_update_interval, minimum=1)
        _as_int("n_timesteps", self.n_timesteps, minimum=1)
        if not 0 < _as_float("tau", self.tau) <= 1:
            raise ParamsError(f"tau: must be in (0, 1], got {self.tau!r}")
        if not 0 <= _as_float("gamma", self.gamma) <= 1:
            raise ParamsError(f"gamma: must be in [0, 1], got {self.gamma!r}")
        self.train_every()
        if _as_int("gradient_steps", self.gradient_steps, minimum=-1) == 0:
            raise ParamsError("gradient_steps: must be -1 or >= 1, got 0")
        ent = self.ent_coef
        if isinstance(ent, str):
            if not (ent == "auto" or ent.startswith("auto_")):
                raise ParamsError(f"ent_coef: expected a number, auto or auto_<x>, got {ent!r}")
            if ent.startswith("auto_"):
                _as_float("ent_coef", ent[5:])
        else:
            _as_float("ent_coef", ent)
        if self.target_entropy != "auto":
            _as_float("target_entropy", self.target_entropy)
        for key in ("use_sde", "use_sde_at_warmup"):
            if not isinstance(getattr(self, key), bool):
                raise ParamsError(f"{key}: expected true or false, got {getattr(self, key)!r}")
        freq = _as_int("sde_sample_freq", self.sde_sample_freq, minimum=-1)
        if freq == 0:
            raise ParamsError("sde_sample_freq: must be -1 (once per episode) or >= 1, got 0")
        _parse_policy_kwargs(self.policy_kwargs)

    def train_every(self) -> tuple[int, str]:
        """train_freq as (n, unit) with unit 'step' or 'episode'."""
        freq = self.train_freq
        if isinstance(freq, list | tuple):
            if len(freq) != 2 or freq[1] not in ("step", "episode"):
                raise ParamsError(f"train_freq: expected n or [n, 'step'|'episode'], got {freq!r}")
            return _as_int("train_freq", freq[0], minimum=1), str(freq[1])
        return _as_int("train_freq", freq, minimum=1), "step"

    def updates_per_step(self) -> float:
        """Gradient steps per received env step implied by train_freq and gradient_steps."""
        n, unit = self.train_every()
        if self.gradient_steps == -1 or unit == "episode":
            return 1.0 if self.gradient_steps == -1 else float(self.gradient_steps)
        return self.gradient_steps / n

    def sb3_policy_kwargs(self) -> dict[str, Any]:
        """policy_kwargs ready for SB3 (activation names turned into classes, use_sde implied)."""
        kwargs = _parse_policy_kwargs(self.policy_kwargs)
        if "activation_fn" in kwargs:
            kwargs["activation_fn"] = ACTIVATIONS[kwargs["activation_fn"]]
        return kwargs

    def sb3_kwargs(self, exploration: Exploration | None = None) -> dict[str, Any]:
        """Keyword arguments for `stable_baselines3.SAC` (everything but policy and env).

        The exploration strategy decides `use_sde` (gSDE and SDE strategies train an SDE policy, all
        others SAC's unstructured one) and `sde_sample_freq`; without one, the hyperparameters do."""
        use_sde = exploration.use_sde if exploration is not None else bool(self.use_sde)
        freq = exploration.sample_freq if exploration is not None and use_sde else int(self.sde_sample_freq)
        lr: float | Callable[[float], float]
        if isinstance(self.learning_rate, str):
            lr = _linear_schedule(float(self.learning_rate[4:]))
        else:
            lr = float(self.learning_rate)
        n, unit = self.train_every()
        return {
            "learning_rate": lr,
            "buffer_size": int(self.buffer_size),
            "learning_starts": int(self.learning_starts),
            "batch_size": int(self.batch_size),
            "tau": float(self.tau),
            "gamma": float(self.gamma),
            "train_freq": (n, unit),
            "gradient_steps": int(self.gradient_steps),
            "ent_coef": self.ent_coef,
            "target_update_interval": int(self.target_update_interval),
            "target_entropy": self.target_entropy,
            "use_sde": use_sde,
            "sde_sample_freq": freq if use_sde else -1,
            "use_sde_at_warmup": self.use_sde_at_warmup and use_sde,
            "policy_kwargs": self.sb3_policy_kwargs(),
        }

    def to_dict(self) -> dict[str, Any]:
        """A plain mapping, as stored with the run."""
        return asdict(self)


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one `key=value` command-line override; the value is read as YAML."""
    import yaml

    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ParamsError(f"hyperparameter override {text!r} must look like key=value")
    try:
        return key.strip(), yaml.safe_load(value)
    except yaml.YAMLError as error:
        raise ParamsError(f"hyperparameter override {text!r}: {error}") from None


def load_params(path: str | None, overrides: list[str], env_id: str | None = None) -> SACParams:
    """Read a YAML file (either a bare mapping or a Zoo file keyed by env id), then apply overrides."""
    import yaml

    raw: dict[str, Any] = {}
    if path:
        try:
            with open(path, encoding="utf-8") as handle:
                loaded = yaml.safe_load(handle) or {}
        except (OSError, yaml.YAMLError) as error:
            raise ParamsError(f"cannot read hyperparameters from {path}: {error}") from None
        if not isinstance(loaded, dict):
            raise ParamsError(f"{path}: expected a mapping of hyperparameters")
        is_zoo_file = bool(loaded) and all(isinstance(v, dict) for v in loaded.values())
        if is_zoo_file:
            if env_id not in loaded:
                raise ParamsError(
                    f"{path} has no entry {env_id!r}; its entries are: {', '.join(map(str, loaded))}"
                )
            loaded = loaded[env_id]
        raw.update(loaded)
    for text in overrides:
        key, value = parse_override(text)
        raw[key] = value
    return SACParams.from_zoo(raw)
