"""Bounds that follow the run: observations near the observation space, rewards near the scale seen
(issue 18: 9.9e5, inside the absolute bounds, was trained on), saved with checkpoints."""

from __future__ import annotations

import math

import numpy as np
import pytest
from steady_learner.intake.bounds import OutOfBounds
from steady_learner.intake.ingest import Ingest
from steady_learner.intake.run_bounds import RunBounds
from steady_learner.sac.health import WARMUP_CHUNKS, CriticLossWatch
from steady_shared.protocol.codec import encode
from steady_shared.protocol.messages import ActorHello, BoxSpace, TransitionBatch

PENDULUM = BoxSpace.of([-1.0, -1.0, -8.0], [1.0, 1.0, 8.0])
HALF_OPEN = BoxSpace.of([-1.0, -np.inf], [1.0, np.inf])
ACT = BoxSpace.of([-2.0], [2.0])


def batch(obs: list[float], reward: float, n: int = 4, seq: int = 0) -> TransitionBatch:
    observations = np.tile(np.array(obs, np.float32), (n, 1))
    return TransitionBatch(
        run_id="run",
        actor_id="a0",
        seq=seq,
        policy_version=-1,
        observations=observations,
        actions=np.zeros((n, 1), np.float32),
        rewards=np.full(n, reward, np.float32),
        next_observations=observations.copy(),
        terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )


def test_observations_within_one_range_width_of_the_space_pass() -> None:
    bounds = RunBounds()
    bounds.check(batch([2.9, -2.9, 23.9], -16.0), PENDULUM)  # overshoot, but not by a whole range
    with pytest.raises(OutOfBounds, match="outside the observation space") as refused:
        bounds.check(batch([0.0, 0.0, 9.9e5], -1.0), PENDULUM)
    assert refused.value.kind == "outside_observation_space"
    bounds.check(batch([0.5, 9.9e5], -1.0, n=2), HALF_OPEN)  # an unbounded element: absolute bound only
    with pytest.raises(OutOfBounds):
        bounds.check(batch([3.5, 0.0], -1.0, n=2), HALF_OPEN)
    RunBounds(observation_slack=math.inf).check(batch([0.0, 0.0, 9.9e5], -1.0), PENDULUM)


def test_rewards_follow_the_scale_the_run_has_seen_after_its_warm_up() -> None:
    bounds = RunBounds(warmup_transitions=8)
    bounds.check(batch([0, 0, 0], 9.9e5), PENDULUM)  # warm-up: only the absolute bound applies
    bounds.learn(batch([0, 0, 0], -16.0))
    bounds.learn(batch([0, 0, 0], -3.0))
    assert bounds.reward_bound() == 16_000.0
    bounds.check(batch([0, 0, 0], 15_999.0), PENDULUM)  # a sparse success reward far above the shaping
    with pytest.raises(OutOfBounds, match="more than 1000 times the run's reward scale") as refused:
        bounds.check(batch([0, 0, 0], 9.9e5), PENDULUM)
    assert refused.value.kind == "reward_scale"
    small = RunBounds(warmup_transitions=4)
    small.learn(batch([0, 0, 0], 0.0))  # rewards of 0 so far: the scale's floor is 1
    assert small.reward_bound() == 1000.0
    again = RunBounds(warmup_transitions=8)
    again.restore(bounds.to_dict())
    assert again.reward_bound() == 16_000.0 and again.seen == 8
    with pytest.raises(ValueError, match="reward_scale_factor must be > 0"):
        RunBounds(reward_scale_factor=0)


def test_ingest_refuses_poison_inside_the_absolute_bounds_and_keeps_the_sequence() -> None:
    ingest = Ingest("run", max_message_bytes=1 << 20, run_bounds=RunBounds(warmup_transitions=8))
    hello = ActorHello(
        run_id="run",
        actor_id="a0",
        observation_space=PENDULUM,
        action_space=ACT,
        control_hz=0.0,
        exploration="gsde",
        sde_sample_freq=0,
        seed=1,
    )
    assert ingest.admit(encode(hello)).reason == ""
    for seq in range(2):
        assert ingest.accept_batch(encode(batch([0.1, 0.2, 1.0], -5.0, seq=seq))).batch is not None
    assert ingest.accept_batch(encode(batch([0.1, 0.2, 9.9e5], -5.0, seq=2))).batch is None
    assert ingest.accept_batch(encode(batch([0.1, 0.2, 1.0], 9.9e5, seq=3))).batch is None
    assert ingest.accept_batch(encode(batch([0.1, 0.2, 1.0], -6.0, seq=4))).batch is not None
    counters = ingest.counter_values()
    assert counters["transport/rejected/outside_observation_space"] == 1
    assert counters["transport/rejected/reward_scale"] == 1
    assert counters["transport/rejected_transitions"] == 8 and counters.get("transport/lost", 0) == 0
    assert ingest.snapshot().bounds == {"reward_scale": 6.0, "seen": 12.0}


def test_a_critic_loss_a_thousand_times_its_usual_is_an_explosion() -> None:
    watch = CriticLossWatch()
    losses = [2.0, 3.0] * (WARMUP_CHUNKS // 2 + 5)
    assert not any(watch.observe(loss) for loss in losses)
    assert 2.0 < watch.typical < 3.0
    assert not watch.observe(1500.0)  # 600 times: a bad chunk, not an explosion
    assert watch.observe(2.8e11) and watch.observe(3e11) and watch.explosions == 2  # it stays up: counted
    assert not watch.observe(math.nan) and not watch.observe(0.0)
    early = CriticLossWatch()
    assert not early.observe(1.0) and not early.observe(1e9)  # the warm-up: nothing to compare with
