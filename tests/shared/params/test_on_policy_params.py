"""The PPO and A2C declarations: every entry of RL Zoo's own ppo.yml and a2c.yml parses or is refused
naming a key with its reason, values are typed at parse time, normalize takes the Zoo's forms, and
crafted bad values are refused by name (never another exception)."""

from __future__ import annotations

import math
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from steady_shared.params.by_algorithm import ALGORITHMS, from_zoo, params_class, parse_for
from steady_shared.params.normalize import NormalizeSpec, normalize
from steady_shared.params.on_policy import (
    ON_POLICY_NOT_APPLICABLE,
    ON_POLICY_POLICY_KWARGS,
    A2CParams,
    OnPolicyParams,
    PPOParams,
)
from steady_shared.params.sac import HyperparamError, SACParams
from steady_shared.params.td3 import TD3Params
from steady_shared.params.zoo_file import load_raw, load_yaml

ROOT = Path(__file__).resolve().parents[3]
CLASSES: dict[str, type[OnPolicyParams]] = {"ppo": PPOParams, "a2c": A2CParams}


def rl_zoo_yml(algorithm: str) -> Path:
    """RL Zoo's hyperparams/<algorithm>.yml, from the rl_zoo3 wheel `make setup` installs (--no-deps)."""
    try:
        path = Path(str(distribution("rl_zoo3").locate_file(f"rl_zoo3/hyperparams/{algorithm}.yml")))
    except PackageNotFoundError:
        pytest.fail("rl_zoo3 is not installed: run make setup (pip install --no-deps rl_zoo3==2.9.2)")
    assert path.is_file(), path
    return path


def entries(path: Path) -> list[str]:
    loaded = load_yaml(path.read_text(), source=str(path))
    assert isinstance(loaded, dict) and loaded, path
    return [str(name) for name in loaded]


BOTH_BOX_ENTRIES = [
    "Pendulum-v1",
    "MountainCarContinuous-v0",
    "HalfCheetahBulletEnv-v0",
    "AntBulletEnv-v0",
    "Walker2DBulletEnv-v0",
    "HopperBulletEnv-v0",
    "ReacherBulletEnv-v0",
    "BipedalWalker-v3",
    "LunarLanderContinuous-v3",
    "HalfCheetah-v4",
]
BOX_ENTRIES = {"ppo": [*BOTH_BOX_ENTRIES, "MinitaurBulletEnv-v0"], "a2c": BOTH_BOX_ENTRIES}
"""Box-action entries (classic control, PyBullet with normalize: true, MuJoCo) that must parse."""


@pytest.mark.parametrize("algorithm", ["ppo", "a2c"])
def test_every_rl_zoo_entry_parses_or_is_refused_naming_a_key(algorithm: str) -> None:
    path = rl_zoo_yml(algorithm)
    refused: dict[str, str] = {}
    parsed: list[str] = []
    for name in entries(path):
        try:
            params = CLASSES[algorithm].from_zoo(load_raw(path, [], name))
        except HyperparamError as error:
            assert error.key in ON_POLICY_NOT_APPLICABLE or error.key == "policy", error
            assert "cannot be set here" in str(error) or "MlpPolicy" in str(error)
            refused[name] = error.key
            continue
        parsed.append(name)
        assert type(params.n_timesteps) is int and type(params.n_envs) is int
        assert CLASSES[algorithm].from_zoo(params.to_dict()) == params  # stored form reads back
    # Atari, MiniGrid and CarRacing wrap their env (and CarRacing has CNN observations)
    assert set(refused.values()) == {"env_wrapper"}
    assert all(n == "atari" or n.startswith(("MiniGrid-", "CarRacing")) for n in refused), refused
    assert set(BOX_ENTRIES[algorithm]) <= set(parsed)
    assert len(parsed) >= 20


def test_zoo_values_keep_their_form_and_type() -> None:
    ppo, a2c = rl_zoo_yml("ppo"), rl_zoo_yml("a2c")
    pendulum = PPOParams.from_zoo(load_raw(ppo, [], "Pendulum-v1"))
    assert (pendulum.n_envs, pendulum.n_timesteps, pendulum.n_steps, pendulum.learning_rate) == (
        4,
        100_000,
        1024,
        1e-3,
    )
    assert (pendulum.use_sde, pendulum.sde_sample_freq, pendulum.gamma, pendulum.normalize) == (
        True,
        4,
        0.9,
        None,
    )
    assert type(pendulum.learning_rate) is float and type(pendulum.n_timesteps) is int
    walker = PPOParams.from_zoo(load_raw(ppo, [], "Walker2DBulletEnv-v0"))
    assert walker.clip_range == "lin_0.4" and walker.n_timesteps == 2_000_000 and walker.batch_size == 128
    assert walker.policy_kwargs == {
        "log_std_init": -2.0,
        "ortho_init": False,
        "activation_fn": "nn.ReLU",
        "net_arch": {"pi": [256, 256], "vf": [256, 256]},
    }
    assert walker.normalize == NormalizeSpec(gamma=0.99)  # normalize: true, the entry's gamma
    car = PPOParams.from_zoo(load_raw(ppo, [], "MountainCarContinuous-v0"))
    assert (
        car.normalize == NormalizeSpec(gamma=0.9999)
        and car.n_timesteps == 20_000
        and car.max_grad_norm == 5.0
    )
    a2c_pendulum = A2CParams.from_zoo(load_raw(a2c, [], "Pendulum-v1"))
    assert (a2c_pendulum.learning_rate, a2c_pendulum.n_steps, a2c_pendulum.use_rms_prop) == (
        "lin_7e-4",
        8,
        True,
    )
    assert a2c_pendulum.normalize == NormalizeSpec(gamma=0.9) and a2c_pendulum.normalize_advantage is False
    assert A2CParams.from_zoo(load_raw(a2c, [], "BipedalWalkerHardcore-v3")).n_timesteps == 200_000_000


def test_defaults_are_sb3s() -> None:
    ppo, a2c = PPOParams(), A2CParams()
    assert (ppo.learning_rate, ppo.n_steps, ppo.batch_size, ppo.n_epochs, ppo.gae_lambda) == (
        3e-4,
        2048,
        64,
        10,
        0.95,
    )
    assert (ppo.clip_range, ppo.clip_range_vf, ppo.target_kl, ppo.normalize_advantage) == (
        0.2,
        None,
        None,
        True,
    )
    assert (a2c.learning_rate, a2c.n_steps, a2c.gae_lambda, a2c.normalize_advantage) == (7e-4, 5, 1.0, False)
    assert (a2c.use_rms_prop, a2c.rms_prop_eps, a2c.ent_coef, a2c.vf_coef, a2c.max_grad_norm) == (
        True,
        1e-5,
        0.0,
        0.5,
        0.5,
    )
    assert (ppo.use_sde, ppo.sde_sample_freq, ppo.n_envs, ppo.normalize) == (False, -1, 1, None)


@pytest.mark.parametrize(
    ("raw", "typed"),
    [
        (
            {"clip_range": "lin_0.2", "clip_range_vf": None, "target_kl": 0.05},
            {"clip_range": "lin_0.2", "clip_range_vf": None, "target_kl": 0.05},
        ),
        ({"clip_range_vf": "lin_0.5", "clip_range": 1}, {"clip_range_vf": "lin_0.5", "clip_range": 1.0}),
        (
            {"n_steps": 512.0, "batch_size": 6.4e1, "n_epochs": 1e1, "n_envs": 1.6e1},
            {"n_steps": 512, "batch_size": 64, "n_epochs": 10, "n_envs": 16},
        ),
    ],
)
def test_ppo_values_get_their_type(raw: dict[str, Any], typed: dict[str, Any]) -> None:
    parsed = PPOParams.parse(raw)
    assert parsed == typed
    assert [type(v) for v in parsed.values()] == [type(v) for v in typed.values()]
    PPOParams.from_zoo(raw)


BIG = 2**63
COUNTS = (BIG, -1, 0, math.nan, 3e38, "64", True, 1.5, None)
REALS = (-1, math.nan, math.inf, 3e38, "0.9", True, None, BIG)
FLAGS = (1, "true", None)
BAD_BOTH: dict[str, tuple[Any, ...]] = {
    **dict.fromkeys(("n_steps", "n_envs", "n_timesteps", "stats_window_size"), COUNTS),
    **dict.fromkeys(("gamma", "gae_lambda", "ent_coef", "vf_coef", "max_grad_norm"), REALS),
    "learning_rate": (-1, 0, math.nan, 3e38, "lin_0", "lin_3e38", "cos_1e-3", "auto", True, None),
    "sde_sample_freq": (0, -2, BIG, "4", 2.5),
    "use_sde": FLAGS,
    "normalize_advantage": FLAGS,
    "normalize": (
        1,
        "yes",
        "dict(norm_obs=1)",
        {"clip_obs": 3e38},
        {"gamma": 2},
        {"training": False},
        {"x": 1},
        "dict(norm_obs=__import__('os'))",
        [True],
    ),
    "policy_kwargs": (
        "dict(net_arch=[0])",
        {"net_arch": [BIG]},
        {"net_arch": {"pi": [64], "qf": [64]}},
        {"net_arch": [{"pi": [64], "vf": [64]}]},
        {"activation_fn": "nn.Sigmoid"},
        {"log_std_init": 3e38},
        {"log_std_init": math.nan},
        {"ortho_init": 0},
        {"clip_mean": 2.0},
        {"n_critics": 2},
        "dict(optimizer_class=RMSpropTFLike)",
        {"optimizer_kwargs": {"eps": 1e-5}},
        {"features_extractor_class": "x"},
        "os.system('true')",
        3,
        [],
    ),
    "policy": ("CnnPolicy", "MultiInputPolicy", 1),
    **dict.fromkeys(
        (
            "env_wrapper",
            "frame_stack",
            "callback",
            "rollout_buffer_class",
            "noise_type",
            "seed",
            "n_step",
            "",
        ),
        (1,),
    ),
    "buffer_size": (1000,),  # a SAC key
}
BAD_ONE: dict[str, dict[str, tuple[Any, ...]]] = {
    "ppo": {
        "batch_size": COUNTS[:6],
        "n_epochs": COUNTS[:6],
        "clip_range": (-0.2, 0, 3e38, math.nan, "lin_-1", "lin_3e38", None),
        "clip_range_vf": (-1, 0, 3e38, math.nan, "x"),
        "target_kl": (-1, 0, 3e38, math.nan, "0.01"),
        "use_rms_prop": (True,),  # an A2C key
    },
    "a2c": {
        "use_rms_prop": (1,),
        "rms_prop_eps": (0, -1e-5, 3e38, math.nan, "1e-5"),
        "clip_range": (0.2,),  # a PPO key
    },
}
BAD = [
    (algorithm, key, value)
    for algorithm in ("ppo", "a2c")
    for key, values in {**BAD_BOTH, **BAD_ONE[algorithm]}.items()
    for value in values
]


@pytest.mark.parametrize(("algorithm", "key", "value"), BAD)
def test_crafted_bad_values_are_refused_naming_the_key(algorithm: str, key: str, value: Any) -> None:
    with pytest.raises(HyperparamError) as caught:
        CLASSES[algorithm].from_zoo({key: value})
    assert caught.value.key == key and str(caught.value).startswith(f"{key}: ")


@pytest.mark.parametrize(
    ("raw", "key", "words"),
    [
        ({"env_wrapper": "x"}, "env_wrapper", "cannot be set here: an environment wrapper"),
        ({"noise_type": "normal"}, "noise_type", "explore with their policy's own distribution"),
        ({"rollout_buffer_class": "X"}, "rollout_buffer_class", "plain RolloutBuffer"),
        ({"policy_kwargs": "dict(optimizer_class=RMSpropTFLike)"}, "policy_kwargs", "not a literal"),
        (
            {"policy_kwargs": {"optimizer_class": "x"}},
            "policy_kwargs",
            "optimizer_class cannot be set: the optimizer",
        ),
        (
            {"policy_kwargs": {"clip_mean": 2.0}},
            "policy_kwargs",
            "unsupported key(s) clip_mean; supported: net_arch",
        ),
        ({"policy_kwargs": {"net_arch": {"pi": [8], "qf": [8]}}}, "policy_kwargs", "only the keys pi and vf"),
        ({"normalize": {"training": False}}, "normalize", "training cannot be set"),
        ({"normalize": {"norm_obs_keys": ["x"]}}, "normalize", "flat vectors"),
        ({"n_step": 5}, "n_step", "unknown PPO hyperparameter (known: policy, learning_rate, n_steps"),
        ({"batch_size": 1}, "batch_size", "must be > 1 with normalize_advantage"),
        ({"n_steps": 1, "n_envs": 1}, "n_steps", "n_steps * n_envs must be > 1 with normalize_advantage"),
        ({"policy_kwargs": {"squash_output": True}}, "policy_kwargs", "squash_output needs use_sde: true"),
    ],
)
def test_refusals_give_the_reason(raw: dict[str, Any], key: str, words: str) -> None:
    with pytest.raises(HyperparamError, match=None) as caught:
        PPOParams.from_zoo(raw)
    assert caught.value.key == key and words in str(caught.value), str(caught.value)


def test_rules_between_keys_follow_sb3() -> None:
    """SB3 asserts batch_size > 1 and n_steps * n_envs > 1 only with normalize_advantage."""
    PPOParams.from_zoo({"batch_size": 1, "normalize_advantage": False})
    PPOParams.from_zoo({"n_steps": 1, "n_envs": 2})
    A2CParams.from_zoo({"n_steps": 1})  # A2C's default: no advantage normalization
    with pytest.raises(HyperparamError, match="n_steps"):
        A2CParams.from_zoo({"n_steps": 1, "normalize_advantage": True})
    assert PPOParams.from_zoo({"use_sde": True, "policy_kwargs": {"squash_output": True}}).policy_kwargs == {
        "squash_output": True
    }


def test_policy_kwargs_the_numpy_actor_critic_reproduces() -> None:
    kwargs = PPOParams.from_zoo(
        {
            "policy_kwargs": "dict(net_arch=dict(pi=[64, 64], vf=[32]), activation_fn=nn.Tanh,"
            " log_std_init=-1, ortho_init=False, use_expln=True, full_std=False, squash_output=True)",
            "use_sde": True,
        }
    ).policy_kwargs
    assert kwargs == {
        "net_arch": {"pi": [64, 64], "vf": [32]},
        "activation_fn": "nn.Tanh",
        "log_std_init": -1.0,
        "ortho_init": False,
        "use_expln": True,
        "full_std": False,
        "squash_output": True,
    }
    assert set(kwargs) == set(ON_POLICY_POLICY_KWARGS)
    assert PPOParams.parse({"policy_kwargs": {"net_arch": {"pi": [8]}}})["policy_kwargs"] == {
        "net_arch": {"pi": [8]}
    }


@pytest.mark.parametrize(
    ("value", "spec"),
    [
        (False, None),
        (None, None),
        (True, NormalizeSpec()),
        ("dict(norm_obs=True, norm_reward=False)", NormalizeSpec(norm_reward=False)),
        ("{'norm_obs': False, 'norm_reward': True}", NormalizeSpec(norm_obs=False)),  # CarRacing-v3's form
        (
            {"clip_obs": 5, "clip_reward": 1e1, "epsilon": 1e-6, "gamma": 0.5},
            NormalizeSpec(clip_obs=5.0, epsilon=1e-6, gamma=0.5),
        ),
    ],
)
def test_normalize_forms(value: Any, spec: NormalizeSpec | None) -> None:
    for cls in (PPOParams, A2CParams, SACParams):
        assert cls.from_zoo({"normalize": value}).normalize == spec
    assert normalize(spec.to_dict() if spec else False) == (spec.to_dict() if spec else False)


def test_normalize_takes_the_entrys_gamma_as_the_zoo_does() -> None:
    """ExperimentManager._preprocess_normalization: normalize_kwargs["gamma"] = hyperparams["gamma"]."""
    assert PPOParams.from_zoo({"normalize": {"gamma": 0.5}, "gamma": 0.9}).normalize == NormalizeSpec(
        gamma=0.9
    )
    assert A2CParams.from_zoo({"normalize": {"gamma": 0.5}}).normalize == NormalizeSpec(gamma=0.5)
    assert SACParams.from_zoo({"gamma": 0.98, "normalize": True}).normalize == NormalizeSpec(gamma=0.98)
    sac = SACParams.from_zoo({"normalize": "dict(norm_reward=False)", "gamma": 0.95})
    assert SACParams.from_zoo(sac.to_dict()) == sac


def test_dispatch_by_algorithm() -> None:
    assert ALGORITHMS == ("sac", "td3", "ppo", "a2c")
    assert [params_class(a) for a in ALGORITHMS] == [SACParams, TD3Params, PPOParams, A2CParams]
    assert parse_for("ppo", {"n_envs": 4.0, "clip_range": "lin_0.1"}) == {
        "n_envs": 4,
        "clip_range": "lin_0.1",
    }
    with pytest.raises(HyperparamError, match="n_envs: cannot be set here: each actor steps one environment"):
        parse_for("sac", {"n_envs": 4})
    with pytest.raises(HyperparamError, match="n_timesteps: cannot be set here: the budget"):
        parse_for(
            "a2c", {"n_timesteps": 10}, refuse={"n_timesteps": "the budget is the run's total_timesteps"}
        )
    bads: list[Any] = ["dqn", "PPO", "", None, 1]
    for bad in bads:
        with pytest.raises(HyperparamError) as caught:
            params_class(bad)
        assert caught.value.key == "algorithm" and "sac, td3, ppo, a2c" in str(caught.value)


@pytest.mark.parametrize("algorithm", ["ppo", "a2c"])
def test_an_entry_of_another_algorithm_is_named_as_such(algorithm: str) -> None:
    """RL Zoo's own PPO / A2C entries read as SAC's fail naming the algorithm they are and how to
    choose it."""
    path = rl_zoo_yml(algorithm)
    for entry in BOX_ENTRIES[algorithm]:
        raw = load_raw(str(path), [], entry)
        from_zoo(algorithm, raw)  # it is a good entry of its own algorithm
        if set(raw) <= {"policy", "normalize", "n_timesteps"}:
            continue  # A2C's HalfCheetah-v4: keys every algorithm has, so a good SAC entry too
        for reading in (from_zoo, parse_for):
            with pytest.raises(HyperparamError) as caught:
                reading("sac", raw)
            message = str(caught.value)
            hint = message.split(" (these hyperparameters are ", 1)[1]
            fits, chosen = hint.split(", not SAC's: choose the algorithm, ", 1)
            assert f"{algorithm.upper()}'s" in fits, (entry, message)
            assert algorithm in chosen.split(", with --algo for steady-local")[0], (entry, message)
            assert message.startswith(f"{caught.value.key}: "), message  # still names the first bad key
    with pytest.raises(HyperparamError) as caught:  # PPO's own keys are not A2C's
        from_zoo("a2c", load_raw(str(rl_zoo_yml("ppo")), [], "Pendulum-v1"))
    assert "are PPO's, not A2C's: choose the algorithm, ppo, with --algo" in str(caught.value)
    with pytest.raises(HyperparamError) as caught:  # fits no algorithm: only the first bad key
        from_zoo("sac", {"n_envs": 4, "bogus": 1})
    assert "are " not in str(caught.value).split("(known")[0] and "--algo" not in str(caught.value)


def test_every_key_is_described() -> None:
    for cls in (PPOParams, A2CParams):
        described = cls.describe()
        assert tuple(described) == cls.known_keys() and described["policy"]["default"] == "MlpPolicy"
        assert all(about["meaning"] and about["form"] for about in described.values())
    assert "clip_range" in PPOParams.known_keys() and "clip_range" not in A2CParams.known_keys()
    assert "use_rms_prop" in A2CParams.known_keys() and "use_rms_prop" not in PPOParams.known_keys()


JUNK = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats()
    | st.text(max_size=30)
    | st.sampled_from(
        ["lin_1e-3", "dict(net_arch=[8])", "dict(pi=[8])", "nn.ReLU", "{'norm_obs': 1}", "\x00"]
    ),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.sampled_from([*ON_POLICY_POLICY_KWARGS, "pi", "vf", "norm_obs", "gamma"]), inner, max_size=4
        )
    ),
    max_leaves=10,
)


@settings(max_examples=300, deadline=None)
@given(
    algorithm=st.sampled_from(["ppo", "a2c"]),
    raw=st.dictionaries(
        st.sampled_from([*PPOParams.known_keys(), *A2CParams.known_keys(), "n_envs", "x"]), JUNK, max_size=4
    ),
)
def test_junk_is_typed_or_refused_by_name(algorithm: str, raw: dict[str, Any]) -> None:
    try:
        params = CLASSES[algorithm].from_zoo(raw)
    except HyperparamError as error:
        assert error.key in raw or error.key in ("n_steps", "batch_size", "policy_kwargs"), error
        return
    assert CLASSES[algorithm].from_zoo(params.to_dict()) == params
