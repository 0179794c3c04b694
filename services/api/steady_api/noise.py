"""A worker's current exploration matrix, recomputed by the api from the recorded noise stream.

An actor's gSDE noise (`steady_shared.exploration.gsde.GSDENoise`) draws
`theta = standard_normal(shape) * sigma` from `np.random.default_rng(seed)`, one draw per resample and
nothing else from that generator. So
the k-th matrix's standard-normal part is a function of (seed, k) alone, and the api can recompute it
from what it recorded (the worker's seed and the resample count of its latest episode report) without
asking the robot. sigma comes from the `log_std` of the latest published weights, read as the run's
algorithm reads it: SAC weights with `gsde.sde_std` (config `distribution`), PPO/A2C weights through
the actors' own `ActorCriticPolicy.sigma` (config `use_sde`; a policy without gSDE has no matrix).
A PPO/A2C worker draws its matrices from `ActorCriticPolicy.new_noise(seed)`, the same generator.

Caveat, stated in the response: the robot drew its k-th matrix with the sigma in force at that
resample; when weights changed since, the api's sigma is the newer one.

Replaying k draws costs k matrix draws; `NoiseReplay` keeps each worker's generator where it stopped
so that a later request only draws the difference (a reseed, or a count going down, starts over).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from steady_shared.exploration.gsde import sde_std
from steady_shared.params.run import ON_POLICY
from steady_shared.policies.actor_critic import ActorCriticConfig, ActorCriticPolicy
from steady_shared.policies.obs_normalization import split_normalization
from steady_shared.policies.sac_actor import SDE_DISTRIBUTIONS
from steady_shared.protocol.messages import PolicyWeights

MAX_REPLAY_VALUES = 500_000_000
"""Refuse to replay more standard-normal values than this in one request (about 10 s here)."""
CHUNK_VALUES = 1_000_000


class NoiseUnavailable(Exception):
    """The matrix cannot be computed (no weights yet, a strategy without a matrix, too long a replay)."""


@dataclass(frozen=True)
class NoiseShape:
    noise_dim: int
    action_dim: int
    sigma: np.ndarray
    weights_version: int


def noise_shape(weights: PolicyWeights, algorithm: str = "sac") -> NoiseShape:
    """sigma ([noise_dim, action_dim]) from weights published by a run of `algorithm`;
    NoiseUnavailable when the policy has no exploration matrix or the weights do not fit."""
    if algorithm in ON_POLICY:
        sigma = actor_critic_policy(weights).sigma
        return NoiseShape(int(sigma.shape[0]), int(sigma.shape[1]), sigma, weights.version)
    config = weights.config
    distribution = config.get("distribution", "sde_latent")
    if distribution not in SDE_DISTRIBUTIONS:
        raise NoiseUnavailable(f"the policy's distribution {distribution} has no exploration matrix")
    log_std = weights.arrays.get("log_std")
    mu = weights.arrays.get("mu.weight")
    if log_std is None or mu is None or log_std.ndim != 2 or mu.ndim != 2:
        raise NoiseUnavailable("the published weights carry no log_std / mu.weight matrices")
    full_std = bool(config.get("full_std", True))
    noise_dim, action_dim = int(log_std.shape[0]), int(mu.shape[0])
    try:
        sigma = sde_std(
            log_std,
            use_expln=bool(config.get("use_expln", False)),
            full_std=full_std,
            latent_dim=noise_dim,
            action_dim=action_dim,
        )
    except ValueError as error:
        raise NoiseUnavailable(f"the published log_std is unusable: {error}") from None
    return NoiseShape(noise_dim, action_dim, sigma, weights.version)


def actor_critic_policy(weights: PolicyWeights, *, need_sde: bool = True) -> ActorCriticPolicy:
    """The numpy PPO/A2C policy the workers build from `weights` (normalization arrays set aside;
    the action bounds, which sigma does not depend on, are [-1, 1]). NoiseUnavailable when the
    weights are not an actor-critic policy, or (`need_sde`) when it has no gSDE."""
    try:
        _, arrays, config = split_normalization(weights.arrays, weights.config)
        structure = ActorCriticConfig.from_dict(config)
        mu = arrays.get("mu.weight")
        action_dim = int(mu.shape[0]) if isinstance(mu, np.ndarray) and mu.ndim == 2 else 1
        bound = np.ones(action_dim, np.float32)
        policy = ActorCriticPolicy.from_arrays(arrays, structure, -bound, bound)
    except ValueError as error:
        raise NoiseUnavailable(f"the published weights are no usable actor-critic policy: {error}") from None
    if need_sde and not structure.use_sde:
        raise NoiseUnavailable(
            "the policy has no gSDE (use_sde false): its Gaussian noise is drawn afresh every step, "
            "there is no exploration matrix"
        )
    return policy


def policy_std(weights: PolicyWeights, algorithm: str = "sac") -> float | None:
    """The mean std of the policy's exploration (the gSDE sigma, or a PPO/A2C Gaussian's
    exp(log_std)), or None for a policy without a learned std or weights that do not fit."""
    if algorithm in ON_POLICY:
        try:
            policy = actor_critic_policy(weights, need_sde=False)
        except NoiseUnavailable:
            return None
        if policy.config.use_sde:
            return float(np.mean(policy.sigma))
        return float(np.mean(policy.action_std(np.zeros(policy.obs_dim, np.float32))))
    try:
        return float(np.mean(noise_shape(weights, algorithm).sigma))
    except NoiseUnavailable:
        return None


def standard_normal_draw(seed: int, count: int, shape: tuple[int, int]) -> np.ndarray | None:
    """The `count`-th (1-based) standard-normal matrix of `default_rng(seed)`; None for count 0."""
    return NoiseReplay().draw(("", -1), seed, count, shape)


class NoiseReplay:
    """Per-worker generators advanced to the last requested draw."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state: dict[
            tuple[str, int], tuple[int, tuple[int, int], int, np.random.Generator, np.ndarray]
        ] = {}

    def draw(
        self, worker: tuple[str, int], seed: int, count: int, shape: tuple[int, int]
    ) -> np.ndarray | None:
        if count <= 0:
            return None
        size = shape[0] * shape[1]
        with self._lock:
            cached = self._state.get(worker)
            if cached is not None and cached[0] == seed and cached[1] == shape and cached[2] <= count:
                _, _, done, rng, last = cached
            else:
                done, rng, last = 0, np.random.default_rng(seed), np.empty(shape, np.float32)
            todo = count - done
            if todo * size > MAX_REPLAY_VALUES:
                raise NoiseUnavailable(
                    f"replaying {todo} draws of a {shape[0]}x{shape[1]} matrix is too long for one request"
                )
            per_chunk = max(1, CHUNK_VALUES // size)
            while todo > 0:
                n = min(todo, per_chunk)
                block = rng.standard_normal((n, *shape), dtype=np.float32)
                last = block[-1].copy()
                todo -= n
            self._state[worker] = (seed, shape, count, rng, last)
            return last.copy()

    def forget(self, run_id: str) -> None:
        with self._lock:
            for key in [k for k in self._state if k[0] == run_id]:
                del self._state[key]
