"""PPO and A2C hyperparameters in the learner: Zoo entries read with load_params_for become SB3
constructor arguments that build (and briefly train) stable-baselines3's PPO and A2C as the Zoo
would, and the policies they build are ones the robots' numpy actor-critic exports."""

from __future__ import annotations

import warnings
from importlib.metadata import distribution
from pathlib import Path

import gymnasium as gym
import pytest
import torch
from stable_baselines3 import A2C, PPO
from steady_learner.common.params import ParamsError, load_params_for, sb3_kwargs
from steady_learner.on_policy.export import export_actor_critic
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.on_policy import A2CParams, PPOParams
from steady_shared.params.sac import SACParams

ROOT = Path(__file__).resolve().parents[3]
ZOO = Path(str(distribution("rl_zoo3").locate_file("rl_zoo3/hyperparams")))
SB3 = {"ppo": PPO, "a2c": A2C}


def on_policy(
    algorithm: str, path: Path | None, overrides: list[str], env_id: str | None = None
) -> PPOParams | A2CParams:
    params = load_params_for(algorithm, None if path is None else str(path), overrides, env_id)
    assert isinstance(params, PPOParams | A2CParams), params
    return params


def build(algorithm: str, params: PPOParams | A2CParams) -> PPO | A2C:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SB3's truncated-minibatch advice for one env
        return SB3[algorithm](
            "MlpPolicy", gym.make("Pendulum-v1"), seed=0, device="cpu", **sb3_kwargs(params)
        )


def clipped(schedule: object, progress_remaining: float) -> float:
    """A PPO clip schedule's value (SB3 keeps it as a Schedule once the model is set up)."""
    assert callable(schedule), schedule
    return float(schedule(progress_remaining))


@pytest.mark.parametrize("algorithm", ["ppo", "a2c"])
@pytest.mark.parametrize("path", ["zoo", "configs"])
def test_pendulum_entries_build_sb3_as_the_zoo_does(algorithm: str, path: str) -> None:
    file = ZOO / f"{algorithm}.yml" if path == "zoo" else ROOT / "configs" / f"{algorithm}.yml"
    params = on_policy(algorithm, file, [], "Pendulum-v1")
    assert type(params) is {"ppo": PPOParams, "a2c": A2CParams}[algorithm]
    kwargs = sb3_kwargs(params)
    assert not {"n_envs", "n_timesteps", "normalize", "policy"} & set(kwargs)
    model = build(algorithm, params)
    assert (model.n_steps, model.gamma, model.use_sde, model.sde_sample_freq) == (
        params.n_steps,
        params.gamma,
        True,
        params.sde_sample_freq,
    )
    if algorithm == "ppo":
        assert isinstance(model, PPO)
        assert (model.n_epochs, model.batch_size, clipped(model.clip_range, 1.0)) == (10, 64, 0.2)
        assert model.lr_schedule(0.5) == pytest.approx(1e-3)
        assert type(model.policy.optimizer) is torch.optim.Adam
    else:
        # lin_7e-4 decays linearly to 0 over the budget; RMSprop with the Zoo's eps
        assert model.lr_schedule(1.0) == pytest.approx(7e-4) and model.lr_schedule(0.5) == pytest.approx(
            3.5e-4
        )
        assert type(model.policy.optimizer) is torch.optim.RMSprop
        assert model.policy.optimizer.defaults["eps"] == 1e-5
        assert model.policy.log_std.detach().mean().item() == pytest.approx(-2.0)  # log_std_init=-2
        assert params.normalize is not None and params.normalize.gamma == 0.9
    arrays, config = export_actor_critic(model)
    assert config.use_sde and arrays["log_std"].shape == (64, 1)  # gSDE: [latent_pi, action_dim]


@pytest.mark.parametrize("algorithm", ["ppo", "a2c"])
def test_the_tiny_entries_train_a_round(algorithm: str) -> None:
    params = on_policy(algorithm, ROOT / "configs" / f"{algorithm}.yml", [], "Pendulum-tiny")
    model = build(algorithm, params)
    model.learn(total_timesteps=params.n_steps)
    assert model.num_timesteps == params.n_steps and model._n_updates >= 1


def test_linear_clip_range_and_value_clipping_become_schedules() -> None:
    params = load_params_for(
        "ppo",
        None,
        ["clip_range=lin_0.4", "clip_range_vf=lin_1.0", "n_steps=64", "batch_size=32", "target_kl=0.02"],
    )
    assert isinstance(params, PPOParams)
    model = build("ppo", params)
    assert isinstance(model, PPO)
    assert clipped(model.clip_range, 1.0) == pytest.approx(0.4)
    assert clipped(model.clip_range, 0.25) == pytest.approx(0.1)
    assert clipped(model.clip_range_vf, 0.5) == pytest.approx(0.5)
    assert model.target_kl == 0.02


@pytest.mark.parametrize(
    "policy_kwargs",
    [
        "dict(net_arch=dict(pi=[16, 16], vf=[8]), activation_fn=nn.ReLU, log_std_init=-1, ortho_init=False)",
        "dict(net_arch=[8], activation_fn=nn.Tanh, full_std=False, use_expln=True)",
        "dict(net_arch=dict(pi=[8]), squash_output=True)",
        "dict(net_arch=[], activation_fn=nn.ELU)",
    ],
)
def test_accepted_policy_kwargs_build_policies_the_robots_reproduce(policy_kwargs: str) -> None:
    params = load_params_for("ppo", None, [f"policy_kwargs={policy_kwargs}", "use_sde=true", "n_steps=64"])
    assert isinstance(params, PPOParams)
    _, config = export_actor_critic(build("ppo", params))
    assert config.use_sde


def test_load_params_for_dispatches_and_names_what_is_wrong(tmp_path: Path) -> None:
    path = tmp_path / "zoo.yml"
    path.write_text("Pendulum-v1:\n  n_envs: 4\n  n_timesteps: !!float 1e4\n")
    assert on_policy("ppo", path, ["n_envs=2"], "Pendulum-v1").n_envs == 2
    assert load_params_for("a2c", str(path), [], "Pendulum-v1").n_timesteps == 10_000
    assert type(load_params_for("sac", None, ["gamma=0.9"])) is SACParams
    with pytest.raises(ParamsError, match="n_envs: cannot be set here"):
        load_params_for("sac", str(path), [], "Pendulum-v1")
    with pytest.raises(ParamsError, match="algorithm: expected one of sac, td3, ppo, a2c, got 'dqn'"):
        load_params_for("dqn", str(path), [], "Pendulum-v1")
    with pytest.raises(ParamsError, match="has no entry 'Hopper-v4'"):
        load_params_for("ppo", str(path), [], "Hopper-v4")


@pytest.mark.parametrize("algorithm", ["ppo", "a2c"])
def test_on_policy_kwargs_refuse_an_exploration_strategy(algorithm: str) -> None:
    """SAC's strategy decides use_sde; PPO's and A2C's hyperparameters do, so one given is an error."""
    params = on_policy(algorithm, None, ["use_sde=true", "sde_sample_freq=4"])
    assert sb3_kwargs(params)["sde_sample_freq"] == 4
    with pytest.raises(ValueError, match="not from an exploration strategy"):
        sb3_kwargs(params, Exploration.parse("gsde", {}, sde_sample_freq=8))
    sac = load_params_for("sac", None, ["use_sde=false"])
    assert sb3_kwargs(sac, Exploration.parse("gsde", {}, sde_sample_freq=8))["sde_sample_freq"] == 8
