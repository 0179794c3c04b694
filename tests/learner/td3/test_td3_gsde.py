"""The paper's TD3 + gSDE on SB3's TD3: the robot's numpy actor matches the torch policy to 1e-5
(deterministic and with an exploration matrix), the checkpoint keeps the std and its optimizer, and
the std's own on-policy step takes one step per rollout, with the returns and the direction right."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3 import TD3
from steady_learner.sac.model import build_sac
from steady_learner.td3.algorithm import TD3Algorithm
from steady_learner.td3.exploration_std import ExplorationStd
from steady_learner.td3.export import export_td3_actor
from steady_learner.td3.model import build_td3
from steady_learner.td3.policy import SDE_OPTIMIZER_FILE
from steady_shared.params.td3 import TD3Params
from steady_shared.policies.sac_actor import SACActorPolicy
from steady_shared.protocol.messages import BoxSpace

OBS = BoxSpace.of(np.full(5, -10.0, np.float32), np.full(5, 10.0, np.float32))
ACT = BoxSpace.of(np.array([-2.0, -0.5], np.float32), np.array([2.0, 1.5], np.float32))


def model(*, use_sde: bool = True, **kwargs: object) -> TD3:
    raw: dict[str, object] = {"use_sde": use_sde, "learning_starts": 0, "batch_size": 8, **kwargs}
    return build_td3(TD3Params.from_zoo(raw), OBS, ACT, seed=0, device="cpu")


def torch_action(td3: TD3, obs: np.ndarray, theta: np.ndarray | None) -> np.ndarray:
    """The paper's TD3 + gSDE action in env units, computed with the torch modules."""
    with th.no_grad():
        x = th.as_tensor(obs)
        action = td3.policy.actor(x)
        if theta is not None:
            action = th.clamp(action + td3.policy.latent(x) @ th.as_tensor(theta.copy()), -1.0, 1.0)
    low, high = ACT.low, ACT.high
    return low + 0.5 * (action.numpy() + 1.0) * (high - low)


@pytest.mark.parametrize(
    "policy_kwargs",
    ["dict(net_arch=[16, 8])", "dict(net_arch=[7], activation_fn=nn.Tanh)", "dict(net_arch=[])"],
)
def test_numpy_actor_matches_torch(policy_kwargs: str) -> None:
    td3 = model(policy_kwargs=f"{policy_kwargs[:-1]}, log_std_init=-0.5)")
    arrays, config = export_td3_actor(td3)
    assert config.distribution == "additive_sde" and "log_std" in arrays
    policy = SACActorPolicy.from_arrays(arrays, config, ACT.low, ACT.high)
    np.testing.assert_array_equal(policy.log_std, td3.policy.log_std.detach().numpy())
    rng = np.random.default_rng(3)
    obs = rng.normal(0.0, 3.0, (32, 5)).astype(np.float32)
    noise = policy.new_noise(seed=7)
    noise.resample()
    theta = noise.exploration_matrix
    assert theta.shape == (policy.latent_dim, 2)
    for matrix in (None, theta):
        expected = torch_action(td3, obs, matrix)
        np.testing.assert_allclose(policy.act(obs, matrix), expected, rtol=0, atol=1e-5)
        for row in range(3):  # the single-observation hot path too
            np.testing.assert_allclose(policy.act(obs[row], matrix), expected[row], rtol=0, atol=1e-5)
    clipped = policy.act(obs, theta * 1e3)  # huge noise: clipped to the bounds, never beyond
    assert (clipped >= ACT.low).all() and (clipped <= ACT.high).all()


def test_td3_without_gsde_exports_a_deterministic_actor() -> None:
    td3 = model(use_sde=False)
    arrays, config = export_td3_actor(td3)
    assert config.distribution == "deterministic" and "log_std" not in arrays
    policy = SACActorPolicy.from_arrays(arrays, config, ACT.low, ACT.high)
    obs = np.random.default_rng(0).normal(size=(4, 5)).astype(np.float32)
    np.testing.assert_allclose(policy.act(obs), torch_action(td3, obs, None), rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="SDE"):
        policy.act(obs, np.zeros((8, 2), np.float32))
    with pytest.raises(ValueError, match="squashed_gaussian"):
        policy.gaussian_action(obs[0], np.zeros(2, np.float32))


def test_export_refuses_a_model_that_is_not_steadys_td3() -> None:
    from steady_shared.exploration.strategies import Exploration
    from steady_shared.params.sac import SACParams

    sac = build_sac(
        SACParams(), Exploration.parse("gsde"), OBS, ACT, seed=0, tensorboard_log=None, device="cpu"
    )
    with pytest.raises(ValueError, match="GSDETD3Policy"):
        export_td3_actor(sac)  # type: ignore[arg-type]


def test_checkpoint_keeps_the_std_its_value_function_and_optimizer(tmp_path: Path) -> None:
    """The learner's checkpoint: model.zip, which plain SB3 `TD3.load` reads (std and value function
    included), and the std's optimizer state beside it, restored by a new learner."""
    from steady_learner.main import build_algorithm
    from steady_learner.settings import build_parser, settings_from_args

    settings = settings_from_args(
        build_parser().parse_args(["--run-id", "r", "--algo", "td3", "--device", "cpu"])
    )
    overrides = ["use_sde=true", "train_freq=4", "learning_starts=0", "policy_kwargs=dict(net_arch=[8])"]
    algorithm, _ = build_algorithm(settings, None, overrides, None)
    assert isinstance(algorithm, TD3Algorithm)
    algorithm.build(OBS, ACT)
    policy = algorithm._policy()
    std = ExplorationStd(algorithm.td3_params)
    rows = np.random.default_rng(1).normal(size=(4, 5)).astype(np.float32)
    std.add(
        "a", rows, rows + 0.1, np.zeros((4, 2), np.float32), np.ones(4, np.float32), *[np.zeros(4, bool)] * 2
    )
    assert std.update(policy, th.device("cpu"))
    state = algorithm.save(tmp_path)
    assert (tmp_path / SDE_OPTIMIZER_FILE).exists()

    plain = TD3.load(tmp_path / "model.zip", device="cpu")
    for name, tensor in policy.state_dict().items():
        th.testing.assert_close(plain.policy.state_dict()[name], tensor, rtol=0, atol=0)
    again, _ = build_algorithm(settings, None, overrides, None)
    assert isinstance(again, TD3Algorithm)
    again.restore(tmp_path, OBS, ACT, state, 4)
    saved, restored = policy.sde_optimizer.state_dict(), again._policy().sde_optimizer.state_dict()
    assert saved["state"].keys() == restored["state"].keys() and len(saved["state"]) > 0
    th.testing.assert_close(restored["state"][0]["exp_avg"], saved["state"][0]["exp_avg"], rtol=0, atol=0)
    th.testing.assert_close(again._policy().log_std, policy.log_std, rtol=0, atol=0)


def test_one_std_step_per_rollout_oldest_rows_first() -> None:
    td3 = model(policy_kwargs="dict(net_arch=[8])")
    std = ExplorationStd(TD3Params.from_zoo({"use_sde": True, "train_freq": 32}))
    rng = np.random.default_rng(2)
    for actor in ("a", "b", "a"):  # 60 rows in three batches of 20
        obs = rng.normal(size=(20, 5)).astype(np.float32)
        std.add(
            actor,
            obs,
            obs,
            np.zeros((20, 2), np.float32),
            np.zeros(20, np.float32),
            *[np.zeros(20, bool)] * 2,
        )
    assert std.due()
    assert std.update(td3.policy, td3.device)  # rows 0-31: batch one and 12 rows of batch two
    assert not std.due() and std.updates == 1  # 28 rows wait for the next rollout
    obs = rng.normal(size=(4, 5)).astype(np.float32)
    std.add("b", obs, obs, np.zeros((4, 2), np.float32), np.zeros(4, np.float32), *[np.zeros(4, bool)] * 2)
    assert std.due() and std.update(td3.policy, td3.device) and not std.due()

    episodic = ExplorationStd(
        TD3Params.from_zoo({"use_sde": True, "train_freq": [2, "episode"], "gradient_steps": -1})
    )
    ends, none = np.array([False, True, False], bool), np.zeros(3, bool)
    episodic.add("a", obs[:3], obs[:3], np.zeros((3, 2), np.float32), np.zeros(3, np.float32), ends, none)
    assert not episodic.due()
    episodic.add("a", obs[:3], obs[:3], np.zeros((3, 2), np.float32), np.zeros(3, np.float32), none, ends)
    assert episodic.due()


def test_returns_bootstrap_where_the_trajectory_stops_without_termination() -> None:
    td3 = model(policy_kwargs="dict(net_arch=[8])", gamma=0.5)
    std = ExplorationStd(TD3Params.from_zoo({"use_sde": True, "gamma": 0.5}))
    obs = np.arange(30, dtype=np.float32).reshape(6, 5)
    nxt = np.roll(obs, -1, axis=0)
    nxt[2] += 100.0  # a gap after row 2: row 3 does not continue it
    rows = {
        "observations": obs,
        "next_observations": nxt,
        "rewards": np.array([1, 2, 3, 4, 5, 6], np.float32),
        "terminated": np.array([0, 1, 0, 0, 0, 0], bool),
        "truncated": np.array([0, 0, 0, 0, 1, 0], bool),
    }
    with th.no_grad():
        v = td3.policy.vf_net(th.as_tensor(nxt)).flatten().numpy().astype(np.float64)
    returns = std._returns(rows, td3.policy, td3.device)
    expected = np.empty(6)
    expected[5] = 6 + 0.5 * v[5]  # the end of what arrived
    expected[4] = 5 + 0.5 * v[4]  # truncated
    expected[3] = 4 + 0.5 * expected[4]
    expected[2] = 3 + 0.5 * v[2]  # the gap
    expected[1] = 2.0  # terminated
    expected[0] = 1 + 0.5 * expected[1]
    np.testing.assert_allclose(returns, expected, rtol=1e-6)


@pytest.mark.parametrize(("sign", "direction"), [(1.0, 1.0), (-1.0, -1.0)])
def test_the_std_grows_when_wider_actions_pay_and_shrinks_when_they_cost(
    sign: float, direction: float
) -> None:
    """Every row terminates (return = reward): a reward of +z^2 for the noise z the robot added widens
    sigma, -z^2 narrows it (the REINFORCE gradient on log sigma is E[r (z^2 - 1)])."""
    td3 = model(policy_kwargs="dict(net_arch=[8], log_std_init=-1.0)", gamma=0.9)
    std = ExplorationStd(TD3Params.from_zoo({"use_sde": True, "train_freq": 256, "lr_sde": 0.05}))
    rng = np.random.default_rng(4)
    before = td3.policy.log_std.detach().clone()
    for _ in range(20):
        obs = rng.normal(size=(256, 5)).astype(np.float32)
        dist = td3.policy.exploration_distribution(th.as_tensor(obs))
        z = rng.standard_normal((256, 2)).astype(np.float32)
        actions = (dist.mean + dist.stddev * th.as_tensor(z)).detach().numpy()
        rewards = sign * (z**2).sum(axis=1)
        done = np.ones(256, bool)
        std.add("a", obs, obs, actions, rewards.astype(np.float32), done, np.zeros(256, bool))
        assert std.update(td3.policy, td3.device)
    change = float((td3.policy.log_std.detach() - before).mean())
    assert direction * change > 0.01, change
