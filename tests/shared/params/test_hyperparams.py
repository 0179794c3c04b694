"""The one hyperparameter declaration: values typed at parse time, bad keys refused by name, every
config in this repository and every entry of RL Zoo's own sac.yml either accepted or refused with its
reason, and the parsed budget fits the protocol (the status message encodes)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from steady_shared.exploration.strategies import Exploration
from steady_shared.params import sac as hyperparams_module
from steady_shared.params.by_algorithm import params_class
from steady_shared.params.normalize import NormalizeSpec
from steady_shared.params.sac import (
    NOT_APPLICABLE,
    HyperparamError,
    SACParams,
    ZooParams,
    check_exploration,
    describe,
    known_keys,
    parse_hyperparams,
)
from steady_shared.params.zoo_file import load_entry, load_raw, load_yaml, parse_override
from steady_shared.protocol.codec import encode
from steady_shared.protocol.messages import LearnerStatus

ROOT = Path(__file__).resolve().parents[3]


def status_for(params: ZooParams) -> bytes:
    """The learner's first status message for these hyperparameters."""
    return encode(
        LearnerStatus(
            run_id="r",
            seq=0,
            num_timesteps=0,
            total_timesteps=params.n_timesteps,
            n_updates=0,
            weights_version=-1,
            episodes=0,
            counters={},
            metrics={},
        )
    )


def test_values_get_their_type_at_parse_time() -> None:
    typed = parse_hyperparams(
        {"n_timesteps": 1e6, "buffer_size": 3e5, "batch_size": 256.0, "tau": 1, "learning_rate": 1}
    )
    assert typed == {"n_timesteps": 1_000_000, "buffer_size": 300_000, "batch_size": 256, "tau": 1.0,
                     "learning_rate": 1.0}  # fmt: skip
    assert [type(typed[k]) for k in ("n_timesteps", "buffer_size", "batch_size", "tau", "learning_rate")] == [
        int, int, int, float, float,
    ]  # fmt: skip
    params = SACParams.from_zoo({"n_timesteps": 1e6})
    assert type(params.n_timesteps) is int
    status_for(params)  # the learner's first status message: it used to raise "expected int, got float"


@pytest.mark.parametrize(
    ("raw", "key", "words"),
    [
        ({"n_timesteps": 1.5e3 + 0.5}, "n_timesteps", "expected an integer, got 1500.5"),
        ({"batch_size": True}, "batch_size", "expected an integer"),
        ({"batch_size": "64"}, "batch_size", "expected an integer"),
        ({"n_timesteps": "1e6"}, "n_timesteps", "expected an integer"),
        ({"n_timesteps": float("inf")}, "n_timesteps", "expected an integer"),
        ({"n_timesteps": 0}, "n_timesteps", "1..10000000000"),
        ({"learning_starts": -1}, "learning_starts", "0.."),
        ({"tau": 0}, "tau", "(0, 1]"),
        ({"gamma": 1.5}, "gamma", "[0, 1]"),
        ({"gamma": float("nan")}, "gamma", "finite"),
        ({"learning_rate": "cos_1e-3"}, "learning_rate", "lin_<x>"),
        ({"learning_rate": "lin_0"}, "learning_rate", "x > 0"),
        ({"learning_rate": -3e-4}, "learning_rate", "> 0"),
        ({"ent_coef": "manual"}, "ent_coef", "auto_<x>"),
        ({"ent_coef": -0.1}, "ent_coef", ">= 0"),
        ({"target_entropy": "high"}, "target_entropy", "auto"),
        ({"train_freq": [1, "week"]}, "train_freq", '"episode"'),
        ({"train_freq": [0, "step"]}, "train_freq", "1.."),
        ({"train_freq": [1, "step", 3]}, "train_freq", "[n,"),
        ({"gradient_steps": 0}, "gradient_steps", "-1 or 1.."),
        ({"sde_sample_freq": -2}, "sde_sample_freq", "-1 or 1.."),
        ({"use_sde": "yes"}, "use_sde", "true or false"),
        ({"use_sde": 1}, "use_sde", "true or false"),
        ({"policy": "CnnPolicy"}, "policy", "MlpPolicy"),
        ({"policy_kwargs": "dict(net_arch=[64, -1])"}, "policy_kwargs", "net_arch"),
        ({"policy_kwargs": "dict(net_arch=[64.5])"}, "policy_kwargs", "net_arch"),
        ({"policy_kwargs": {"net_arch": {"pi": [64]}}}, "policy_kwargs", "pi and qf"),
        ({"policy_kwargs": "dict(optimizer_class=th.optim.SGD)"}, "policy_kwargs", "not a literal"),
        ({"policy_kwargs": "dict(activation_fn=nn.Softsign)"}, "policy_kwargs", "activation_fn"),
        ({"policy_kwargs": "dict(squash_output=True)"}, "policy_kwargs", "squash_output"),
        ({"policy_kwargs": "dict(full_std=False)"}, "policy_kwargs", "full_std"),
        ({"policy_kwargs": "dict(log_std_init=float('nan'))"}, "policy_kwargs", "not a literal"),
        ({"policy_kwargs": "dict(**x)"}, "policy_kwargs", "keyword arguments only"),
        ({"policy_kwargs": "dict(n_critics=0)"}, "policy_kwargs", "n_critics"),
        ({"policy_kwargs": "[1, 2]"}, "policy_kwargs", "dict(...)"),
        ({"policy_kwargs": "dict(net_arch=[64"}, "policy_kwargs", "cannot parse"),
        ({"policy_kwargs": 5}, "policy_kwargs", "mapping"),
    ],
)
def test_bad_values_are_refused_naming_the_key(raw: dict[str, Any], key: str, words: str) -> None:
    with pytest.raises(HyperparamError, match=r"^" + key + ":") as caught:
        parse_hyperparams(raw)
    assert caught.value.key == key
    assert words in str(caught.value)


def test_unknown_keys_list_the_known_ones_and_zoo_keys_say_why() -> None:
    with pytest.raises(HyperparamError, match="unknown SAC hyperparameter") as caught:
        parse_hyperparams({"learning_rat": 1e-3})
    assert caught.value.key == "learning_rat"
    for key in known_keys():
        assert key in str(caught.value)
    for key, reason in NOT_APPLICABLE.items():
        with pytest.raises(HyperparamError, match="cannot be set here") as caught:
            parse_hyperparams({key: 1})
        assert caught.value.key == key and reason in str(caught.value)
    with pytest.raises(HyperparamError, match="total_timesteps"):
        parse_hyperparams({"n_timesteps": 10}, refuse={"n_timesteps": "set total_timesteps"})


def test_zoo_forms_schedules_train_freq_and_policy_kwargs() -> None:
    params = SACParams.from_zoo(
        {
            "policy": "MlpPolicy",
            "learning_rate": "lin_7.3e-4",
            "ent_coef": "auto_0.1",
            "train_freq": (2, "episode"),
            "gradient_steps": -1,
            "policy_kwargs": "dict(log_std_init=-3, net_arch=dict(pi=[64], qf=[400, 300]), "
            "activation_fn=nn.ReLU, use_expln=True, clip_mean=2, n_critics=3)",
        }
    )
    assert params.learning_rate == "lin_7.3e-4" and params.ent_coef == "auto_0.1"
    assert params.train_freq == [2, "episode"] and params.train_every() == (2, "episode")
    assert SACParams.from_zoo({"train_freq": 4.0}).train_every() == (4, "step")
    assert params.policy_kwargs == {
        "log_std_init": -3.0,
        "net_arch": {"pi": [64], "qf": [400, 300]},
        "activation_fn": "nn.ReLU",
        "use_expln": True,
        "clip_mean": 2.0,
        "n_critics": 3,
    }
    assert SACParams.from_zoo({"policy_kwargs": "{'net_arch': [16]}"}).policy_kwargs == {"net_arch": [16]}
    assert SACParams.from_zoo({}) == SACParams()


def test_policy_kwargs_strings_are_never_evaluated(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    for text in (
        f"__import__('pathlib').Path({str(marker)!r}).touch()",
        f"dict(net_arch=__import__('pathlib').Path({str(marker)!r}).touch())",
        f"dict(net_arch=[open({str(marker)!r}, 'w')])",
    ):
        with pytest.raises(HyperparamError, match="policy_kwargs"):
            parse_hyperparams({"policy_kwargs": text})
    assert not marker.exists()


def test_every_key_is_described() -> None:
    described = describe()
    assert tuple(described) == known_keys()
    for about in described.values():
        assert about["form"] and about["meaning"].endswith(".")


def test_use_sde_must_agree_with_the_exploration_strategy() -> None:
    check_exploration({"use_sde": True}, Exploration.parse("gsde"))
    check_exploration({}, Exploration.parse("gaussian"))
    check_exploration({"use_sde": False}, Exploration.parse("ou"))
    with pytest.raises(HyperparamError, match=r"^use_sde: false disagrees .*'gsde'.*gaussian"):
        check_exploration({"use_sde": False}, Exploration.parse("gsde"))
    with pytest.raises(HyperparamError, match=r"^use_sde: true disagrees .*'gaussian'"):
        check_exploration({"use_sde": True}, Exploration.parse("gaussian"))


def test_yaml_reads_1e6_as_a_number_and_overrides_as_yaml(tmp_path: Path) -> None:
    assert load_yaml("a: 1e6\nb: !!float 1e6\nc: lin_7.3e-4\nd: -3e-4\ne: [1, episode]\nf: 2e") == {
        "a": 1e6,
        "b": 1e6,
        "c": "lin_7.3e-4",
        "d": -3e-4,
        "e": [1, "episode"],
        "f": "2e",
    }
    assert parse_override("n_timesteps=1e6") == ("n_timesteps", 1e6)
    assert parse_override("policy_kwargs=dict(net_arch=[16])") == ("policy_kwargs", "dict(net_arch=[16])")
    with pytest.raises(HyperparamError, match="key=value"):
        parse_override("batch_size")
    with pytest.raises(HyperparamError, match="not valid YAML"):
        parse_override("train_freq=[1, episode")
    path = tmp_path / "sac.yml"
    path.write_text("Pendulum-v1:\n  n_timesteps: 2e4\nOther-v0:\n  tau: 0.5\n")
    assert load_raw(path, ["batch_size=64"], "Pendulum-v1") == {"n_timesteps": 2e4, "batch_size": 64}
    with pytest.raises(HyperparamError, match=r"no entry 'Missing-v0'.*Pendulum-v1, Other-v0"):
        load_entry(path, "Missing-v0")
    with pytest.raises(HyperparamError, match="cannot read"):
        load_entry(tmp_path / "missing.yml", None)
    path.write_text("- 1\n")
    with pytest.raises(HyperparamError, match="mapping"):
        load_entry(path, None)


def zoo_entries(path: Path) -> list[tuple[str, dict[str, Any]]]:
    loaded = load_yaml(path.read_text(), source=str(path))
    assert isinstance(loaded, dict) and loaded, path
    return [(str(name), entry) for name, entry in loaded.items()]


CONFIGS = sorted([*ROOT.glob("configs/*.yml"), *ROOT.glob("bench/**/*.yml")])


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_entry_of_every_config_here_loads(path: Path) -> None:
    """Files named ppo*/a2c*/td3* hold PPO/A2C/TD3 entries (steady-local --algo); every other one SAC's."""
    algorithm = next((name for name in ("ppo", "a2c", "td3") if path.stem.startswith(name)), "sac")
    entries = zoo_entries(path)
    for name, _ in entries:
        params = params_class(algorithm).from_zoo(load_raw(path, [], name))
        assert type(params.n_timesteps) is int, (path, name)
        status_for(params)


def rl_zoo_sac_yml() -> Path:
    """RL Zoo's hyperparams/sac.yml, from the rl_zoo3 wheel that `make setup` installs (--no-deps)."""
    try:
        path = Path(str(distribution("rl_zoo3").locate_file("rl_zoo3/hyperparams/sac.yml")))
    except PackageNotFoundError:
        pytest.fail("rl_zoo3 is not installed: run make setup (pip install --no-deps rl_zoo3==2.9.2)")
    assert path.is_file(), path
    return path


ZOO_REFUSED = {
    "CarRacing-v3": "env_wrapper",
    "FetchReach-v1": "policy",
    "donkey-generated-track-v0": "env_wrapper",
    "NeckEnvRelative-v2": "env_wrapper",
}
"""RL Zoo SAC entries Steady refuses, with the key named: env wrappers belong to the robot's
environment; FetchReach is a goal env (MultiInputPolicy, HER buffer)."""


def test_rl_zoo_sac_yml_entries_parse_or_are_refused_with_a_reason() -> None:
    path = rl_zoo_sac_yml()
    refused: dict[str, str] = {}
    parsed = 0
    for name, _ in zoo_entries(path):
        try:
            params = SACParams.from_zoo(load_raw(path, [], name))
        except HyperparamError as error:
            assert error.key in NOT_APPLICABLE or error.key == "policy", error
            assert "cannot be set here" in str(error) or "MlpPolicy" in str(error)
            refused[name] = error.key
            continue
        parsed += 1
        assert type(params.n_timesteps) is int
        status_for(params)
    assert refused == ZOO_REFUSED
    assert parsed >= 20  # every other entry, e.g. the Bullet, MuJoCo and donkey-free custom entries


def test_rl_zoo_entries_keep_their_values() -> None:
    path = rl_zoo_sac_yml()
    hopper = SACParams.from_zoo(load_raw(path, [], "HopperBulletEnv-v0"))
    assert (hopper.n_timesteps, hopper.learning_rate, hopper.train_freq, hopper.gradient_steps) == (
        1_000_000,
        "lin_7.3e-4",
        8,
        8,
    )
    assert hopper.policy_kwargs == {"log_std_init": -3.0, "net_arch": [400, 300], "use_expln": True}
    humanoid = SACParams.from_zoo(load_raw(path, [], "HumanoidBulletEnv-v0"))
    assert humanoid.normalize == NormalizeSpec(norm_obs=True, norm_reward=False)  # it was refused
    car = load_raw(path, [], "CarRacing-v3")
    car = {k: v for k, v in car.items() if k not in NOT_APPLICABLE}
    assert SACParams.from_zoo(car).use_sde_at_warmup is True


JUNK = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats()
    | st.text(max_size=30)
    | st.sampled_from(
        ["lin_1e-3", "auto_0.1", "auto", "dict(net_arch=[8])", "dict(**{})", "nn.ReLU", "\x00"]
    ),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.tuples(inner, inner)
        | st.dictionaries(
            st.sampled_from([*hyperparams_module.POLICY_KWARGS, "pi", "qf", "x"]), inner, max_size=4
        )
    ),
    max_leaves=10,
)


@settings(max_examples=400, deadline=None)
@given(raw=st.dictionaries(st.sampled_from([*known_keys(), *NOT_APPLICABLE, "x"]), JUNK, max_size=5))
def test_only_hyperparam_error_ever_escapes(raw: dict[str, Any]) -> None:
    try:
        typed = parse_hyperparams(raw)
    except HyperparamError as error:
        assert error.key in raw
        return
    typed.pop("policy", None)
    SACParams(**typed)


@settings(max_examples=300, deadline=None)
@given(text=st.text(max_size=200) | st.builds(lambda s: f"dict({s})", st.text(max_size=100)))
def test_any_policy_kwargs_string_is_parsed_or_refused(text: str) -> None:
    try:
        parse_hyperparams({"policy_kwargs": text})
    except HyperparamError as error:
        assert error.key == "policy_kwargs"


def test_sde_sample_freq_must_agree_with_the_strategys_sample_freq() -> None:
    gsde = Exploration.parse("gsde", {"sample_freq": 8})
    check_exploration({"sde_sample_freq": 8}, gsde, {"sample_freq": 8})
    check_exploration({"sde_sample_freq": 4}, Exploration.parse("gsde"), {})
    with pytest.raises(HyperparamError, match=r"^sde_sample_freq: 4 disagrees .*sample_freq \(8\)"):
        check_exploration({"sde_sample_freq": 4}, gsde, {"sample_freq": 8})


def test_sb3_resampling_follows_sb3s_rollout_start() -> None:
    """SB3's SAC redraws the gSDE matrix at every rollout start: sde_sample_freq -1 is every train_freq
    steps with step rollouts (the Zoo's HalfCheetah entry: every 8), once per episode with episode
    rollouts; an explicit n and the strategies without a matrix are left alone."""
    gsde = Exploration.parse("gsde", sde_sample_freq=-1)
    assert SACParams.from_zoo({"train_freq": 8}).sb3_resampling(gsde).sample_freq == 8
    assert SACParams.from_zoo({}).sb3_resampling(gsde).sample_freq == 1
    episodic = SACParams.from_zoo({"train_freq": [1, "episode"]})
    assert episodic.sb3_resampling(gsde) is gsde
    explicit = Exploration.parse("gsde", {"sample_freq": 4})
    assert SACParams.from_zoo({"train_freq": 8}).sb3_resampling(explicit) is explicit
    obs = Exploration.parse("sde_obs", sde_sample_freq=-1)
    assert SACParams.from_zoo({"train_freq": 3}).sb3_resampling(obs).params == {"sample_freq": 3}
    for name in ("gaussian", "param_noise", "ou"):
        strategy = Exploration.parse(name)
        assert SACParams.from_zoo({"train_freq": 8}).sb3_resampling(strategy) is strategy
