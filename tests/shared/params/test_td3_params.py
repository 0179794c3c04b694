"""TD3's hyperparameters: SB3's defaults, the RL Zoo's own td3.yml entries read as the Zoo means them
(noise_type / noise_std become the run's action-noise strategy), the paper's gSDE keys, and every
contradiction refused with the key named."""

from __future__ import annotations

from importlib.metadata import distribution
from pathlib import Path

import pytest
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.by_algorithm import from_zoo
from steady_shared.params.td3 import TD3Params, check_td3_exploration
from steady_shared.params.zoo_file import load_raw
from steady_shared.params.zoo_values import HyperparamError

from .test_hyperparams import zoo_entries


def rl_zoo_td3_yml() -> Path:
    path = Path(str(distribution("rl_zoo3").locate_file("rl_zoo3/hyperparams/td3.yml")))
    assert path.is_file(), path
    return path


def test_defaults_are_sb3s() -> None:
    params = TD3Params.from_zoo({})
    assert (params.learning_rate, params.batch_size, params.tau, params.gamma) == (1e-3, 256, 0.005, 0.99)
    assert (params.policy_delay, params.target_policy_noise, params.target_noise_clip) == (2, 0.2, 0.5)
    assert (params.train_freq, params.gradient_steps, params.learning_starts) == (1, 1, 100)
    assert params.use_sde is False and params.implied_exploration() == Exploration.parse("none")


def test_every_rl_zoo_td3_entry_parses_and_explores_as_in_the_zoo() -> None:
    path = rl_zoo_td3_yml()
    entries = zoo_entries(path)
    assert len(entries) >= 10
    for name, raw in entries:
        params = TD3Params.from_zoo(load_raw(path, [], name))
        assert type(params.n_timesteps) is int
        strategy = params.implied_exploration()
        assert strategy.name == {"normal": "normal", "ornstein-uhlenbeck": "ou"}[raw["noise_type"]], name
        assert strategy.params["sigma"] == pytest.approx(float(raw["noise_std"])), name
    cheetah = TD3Params.from_zoo(load_raw(path, [], "HalfCheetahBulletEnv-v0"))
    assert (cheetah.train_every(), cheetah.gradient_steps, cheetah.learning_rate) == ((1, "step"), 1, 7e-4)
    assert cheetah.policy_kwargs == {"net_arch": [400, 300]} and cheetah.buffer_size == 200_000


def test_the_bench_entries_load_with_the_papers_gsde_column() -> None:
    path = Path(__file__).parents[3] / "bench" / "configs" / "td3_zoo.yml"
    paper_gsde = ["use_sde=true", "learning_rate=6e-4", "train_freq=64", "gradient_steps=64", "lr_sde=1.5e-3"]
    paper_gsde.append("policy_kwargs=dict(net_arch=[400, 300], log_std_init=-3.62)")
    gsde = TD3Params.from_zoo(load_raw(path, paper_gsde, "HalfCheetahBulletEnv-v0"))
    assert gsde.use_sde and gsde.lr_sde == 1.5e-3 and gsde.policy_kwargs["log_std_init"] == -3.62
    assert gsde.batch_size == 100 and gsde.buffer_size == 200_000
    strategy = gsde.sb3_resampling(gsde.implied_exploration())
    assert (strategy.name, strategy.sample_freq) == ("gsde", 64)  # redrawn every 64-step rollout, as SB3 0.x


@pytest.mark.parametrize(
    ("raw", "key"),
    [
        ({"use_sde": True, "noise_type": "normal"}, "noise_type"),
        ({"noise_std": 0.1}, "noise_std"),
        ({"noise_type": "uniform"}, "noise_type"),
        ({"policy_kwargs": {"log_std_init": -3}}, "policy_kwargs"),
        ({"policy_kwargs": {"use_expln": True}}, "policy_kwargs"),
        ({"ent_coef": "auto"}, "ent_coef"),
        ({"action_noise": "normal"}, "action_noise"),
        ({"lr_sde": 0}, "lr_sde"),
        ({"policy_delay": 2**63}, "policy_delay"),
        ({"target_policy_noise": 3e38}, "target_policy_noise"),
    ],
)
def test_bad_td3_hyperparameters_name_the_key(raw: dict[str, object], key: str) -> None:
    with pytest.raises(HyperparamError) as caught:
        TD3Params.from_zoo(raw)
    assert caught.value.key == key


def test_a_td3_entry_read_as_sac_names_the_algorithm() -> None:
    with pytest.raises(HyperparamError, match="TD3's, not SAC's"):
        from_zoo("sac", {"noise_type": "normal", "noise_std": 0.1, "policy_delay": 2})


def test_a_chosen_strategy_must_fit_td3_and_its_hyperparameters() -> None:
    normal = TD3Params.from_zoo({"noise_type": "normal", "noise_std": 0.2})
    check_td3_exploration(normal, {"noise_type": "normal"}, Exploration.parse("normal", {"sigma": 0.2}))
    with pytest.raises(HyperparamError, match="noise_type"):
        check_td3_exploration(normal, {}, Exploration.parse("normal", {"sigma": 0.3}))
    with pytest.raises(HyperparamError, match="noise_type"):
        check_td3_exploration(normal, {}, Exploration.parse("ou"))
    for name in ("gaussian", "sde_obs", "lowpass"):
        with pytest.raises(ValueError, match="deterministic"):
            check_td3_exploration(TD3Params(), {}, Exploration.parse(name))
    with pytest.raises(HyperparamError, match="use_sde"):
        check_td3_exploration(TD3Params(), {"use_sde": False}, Exploration.parse("gsde"))
