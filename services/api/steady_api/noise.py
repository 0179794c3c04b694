"""A worker's current exploration matrix, recomputed by the api from the recorded noise stream.

An actor's gSDE noise (`steady_shared.gsde.GSDENoise`) draws `theta = standard_normal(shape) * sigma`
from `np.random.default_rng(seed)`, one draw per resample and nothing else from that generator. So
the k-th matrix's standard-normal part is a function of (seed, k) alone, and the api can recompute it
from what it recorded (the worker's seed and the resample count of its latest episode report) without
asking the robot. sigma comes from the `log_std` of the latest published weights (`gsde.sde_std`).

Caveat, stated in the response: the robot drew its k-th matrix with the sigma in force at that
resample; when weights changed since, the api's sigma is the newer one.

Replaying k draws costs k matrix draws; `NoiseReplay` keeps each worker's generator where it stopped
so that a later request only draws the difference (a reseed, or a count going down, starts over).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from steady_shared.gsde import sde_std
from steady_shared.messages import PolicyWeights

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


def noise_shape(weights: PolicyWeights) -> NoiseShape:
    """sigma ([noise_dim, action_dim]) from published weights; NoiseUnavailable without gSDE/SDE."""
    config = weights.config
    distribution = config.get("distribution", "sde_latent")
    if distribution not in ("sde_latent", "sde_obs"):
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
