"""A PPO/A2C worker's exploration matrix, recomputed by the api from weights exported from a real SB3
PPO(use_sde=True) and the worker's recorded seed and draw count, against the shared numpy policy's own
draw (`ActorCriticPolicy.new_noise`, what the worker draws with)."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import httpx
import numpy as np
import pytest
from stable_baselines3 import PPO
from steady_api.noise import NoiseUnavailable, noise_shape, policy_std
from steady_learner.on_policy.export import export_actor_critic
from steady_shared.policies.actor_critic import ActorCriticPolicy
from steady_shared.policies.obs_normalization import ObsNormalizer, to_weights
from steady_shared.protocol.messages import PolicyWeights

from .conftest import ApiServer, ZenohPeer, make_run, wait_until

LOW, HIGH = np.array([-2.0], np.float32), np.array([2.0], np.float32)


def tiny_ppo(*, use_sde: bool, full_std: bool = True, use_expln: bool = False) -> PPO:
    policy_kwargs: dict[str, Any] = {"net_arch": {"pi": [8, 6], "vf": [5]}, "log_std_init": -0.7}
    if use_sde:
        policy_kwargs.update(full_std=full_std, use_expln=use_expln)
    return PPO(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        use_sde=use_sde,
        n_steps=8,
        batch_size=8,
        policy_kwargs=policy_kwargs,
        device="cpu",
        seed=3,
    )


def weights_of(model: PPO, run_id: str = "run", version: int = 1) -> tuple[PolicyWeights, ActorCriticPolicy]:
    arrays, config = export_actor_critic(model)
    # a trained log_std is not uniform: make it so, to catch a sigma taken from the wrong entries
    arrays["log_std"] = (
        arrays["log_std"] + np.linspace(-0.5, 0.5, arrays["log_std"].size).reshape(arrays["log_std"].shape)
    ).astype(np.float32)
    policy = ActorCriticPolicy.from_arrays(arrays, config, LOW, HIGH)
    message = PolicyWeights(
        run_id=run_id, version=version, num_timesteps=64, n_updates=10, arrays=arrays, config=config.to_dict()
    )
    return message, policy


def expected_matrix(policy: ActorCriticPolicy, seed: int, draws: int) -> np.ndarray:
    noise = policy.new_noise(seed)
    for _ in range(draws):
        noise.resample()
    return noise.exploration_matrix


@pytest.mark.parametrize(("full_std", "use_expln"), [(True, False), (False, True)])
def test_sigma_is_the_shared_policys(full_std: bool, use_expln: bool) -> None:
    message, policy = weights_of(tiny_ppo(use_sde=True, full_std=full_std, use_expln=use_expln))
    shape = noise_shape(message, "ppo")
    assert (shape.noise_dim, shape.action_dim, shape.weights_version) == (6, 1, 1)
    np.testing.assert_array_equal(shape.sigma, policy.sigma)
    assert policy_std(message, "ppo") == pytest.approx(float(np.mean(policy.sigma)))


def test_normalization_arrays_are_set_aside() -> None:
    message, policy = weights_of(tiny_ppo(use_sde=True))
    normalizer = ObsNormalizer(np.zeros(3, np.float32), np.ones(3, np.float32), 10.0, 1e-8)
    arrays, config = to_weights(message.arrays, message.config, normalizer)
    assert set(arrays) > set(message.arrays)
    with_stats = PolicyWeights(
        run_id="run", version=2, num_timesteps=64, n_updates=10, arrays=arrays, config=config
    )
    np.testing.assert_array_equal(noise_shape(with_stats, "a2c").sigma, policy.sigma)


def test_a_gaussian_policy_has_no_matrix_but_a_std() -> None:
    message, policy = weights_of(tiny_ppo(use_sde=False))
    with pytest.raises(NoiseUnavailable, match="no gSDE"):
        noise_shape(message, "ppo")
    assert policy_std(message, "ppo") == pytest.approx(float(np.mean(np.exp(policy.arrays["log_std"]))))


def test_weights_that_are_no_actor_critic_are_named() -> None:
    message, _ = weights_of(tiny_ppo(use_sde=True))
    partial = dataclasses.replace(message, arrays={"mu.weight": message.arrays["mu.weight"]})
    with pytest.raises(NoiseUnavailable, match="no usable actor-critic policy: missing actor-critic array"):
        noise_shape(partial, "ppo")
    assert policy_std(partial, "ppo") is None


@pytest.fixture(scope="module")
def api(shared_api: ApiServer) -> ApiServer:
    return shared_api


@pytest.fixture
def ppo_run(admin: httpx.Client, api: ApiServer) -> Iterator[tuple[str, ZenohPeer]]:
    run_id = make_run(
        admin, name="ppo-noise", algorithm="ppo", workers=2, seed=11, hyperparams={"use_sde": True}
    )["id"]
    admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
    peer = ZenohPeer(api, run_id)
    try:
        yield run_id, peer
    finally:
        peer.close()


def test_the_route_replays_a_ppo_workers_matrix(admin: httpx.Client, ppo_run: tuple[str, ZenohPeer]) -> None:
    run_id, peer = ppo_run
    assignment = admin.post(f"/api/v1/runs/{run_id}/workers/register", json={}).json()
    seed = assignment["noise_seed"]
    message, policy = weights_of(tiny_ppo(use_sde=True), run_id=run_id, version=3)
    peer.put(peer.keys.weights(), message)
    peer.episode("worker-0", noise_seed=seed, noise_resamples=7, policy_version=3)

    def noise() -> dict[str, Any] | None:
        response = admin.get(f"/api/v1/runs/{run_id}/workers/0/noise")
        body: dict[str, Any] = response.json()
        return body if response.status_code == 200 and body["resample_count"] == 7 else None

    got = wait_until(noise, 20, "the weights and the report to be recorded")
    assert (got["seed"], got["latent_dim"], got["action_dim"], got["weights_version"]) == (seed, 6, 1, 3)
    np.testing.assert_array_equal(np.array(got["sigma"], np.float32), policy.sigma)
    np.testing.assert_array_equal(
        np.array(got["exploration_matrix"], np.float32), expected_matrix(policy, seed, 7)
    )
    worker = admin.get(f"/api/v1/runs/{run_id}/workers").json()[0]
    assert worker["weights_version"] == 3 and worker["rollouts"] is None  # no learner counters yet


def test_reseed_reaches_the_ppo_worker_and_restarts_its_stream(
    admin: httpx.Client, ppo_run: tuple[str, ZenohPeer]
) -> None:
    run_id, peer = ppo_run
    admin.post(f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": "arm"}).raise_for_status()
    message, policy = weights_of(tiny_ppo(use_sde=True), run_id=run_id, version=1)
    peer.put(peer.keys.weights(), message)
    worker = admin.post(f"/api/v1/runs/{run_id}/workers/0/reseed", json={"seed": 77}).json()
    assert (worker["noise_seed"], worker["noise_resamples"], worker["reseeds"]) == (77, 0, 1)
    wait_until(
        lambda: any(c.command == "reseed" and c.actor_id == "arm" and c.seed == 77 for _, c in peer.commands),
        10,
        "the reseed command on Zenoh",
    )
    # the worker's next reports count draws from the new seed: the route replays that stream
    peer.episode("arm", noise_seed=77, noise_resamples=2, policy_version=1)

    def matrix() -> list[list[float]] | None:
        body = admin.get(f"/api/v1/runs/{run_id}/workers/0/noise").json()
        return body.get("exploration_matrix") if body.get("resample_count") == 2 else None

    got = wait_until(matrix, 20, "the report after the reseed")
    np.testing.assert_array_equal(np.array(got, np.float32), expected_matrix(policy, 77, 2))
