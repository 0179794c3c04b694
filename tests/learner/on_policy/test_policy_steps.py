"""PPO / A2C leave intervened steps out of their losses, and nothing else changes: the returns and
advantages are those of the whole round, and the minibatches cover each policy step once."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.logger import configure
from steady_learner.on_policy.fragments import Fragment
from steady_learner.on_policy.policy_steps import keep_policy_steps, policy_steps
from steady_learner.on_policy.rollout_buffer import fill_rollout_buffer, stack_round

from tests.learner.on_policy.test_rollout_buffer import N_ENVS, N_STEPS, sb3_model


def fragments(intervened: np.ndarray) -> list[Fragment]:
    rng = np.random.default_rng(5)
    return [
        Fragment(
            actor_id=f"w{k}",
            incarnation=1,
            version=0,
            observations=rng.normal(size=(N_STEPS, 2)).astype(np.float32),
            actions=rng.uniform(-1, 1, size=(N_STEPS, 1)).astype(np.float32),
            rewards=rng.normal(size=N_STEPS).astype(np.float32),
            next_observations=rng.normal(size=(N_STEPS, 2)).astype(np.float32),
            terminated=np.zeros(N_STEPS, bool),
            truncated=np.zeros(N_STEPS, bool),
            episode_start=True,
            intervened=intervened[:, k],
        )
        for k in range(N_ENVS)
    ]


def marked() -> np.ndarray:
    intervened = np.zeros((N_STEPS, N_ENVS), bool)
    intervened[1, 0] = intervened[3, 0] = intervened[0, 2] = True
    return intervened


@pytest.mark.parametrize("algo", [PPO, A2C])
def test_only_policy_steps_are_yielded_with_the_whole_rounds_advantages(algo: type) -> None:
    model = sb3_model(algo, "Drift", False)
    intervened = marked()
    plain = fill_rollout_buffer(model, stack_round(fragments(np.zeros_like(intervened))))
    masked = fill_rollout_buffer(model, stack_round(fragments(intervened)))
    assert type(plain) is RolloutBuffer and policy_steps(plain) == N_STEPS * N_ENVS
    assert policy_steps(masked) == N_STEPS * N_ENVS - 3
    for name in ("advantages", "returns", "values", "log_probs"):
        np.testing.assert_array_equal(getattr(masked, name), getattr(plain, name), err_msg=name)
    expected = {tuple(row) for row in plain.observations[~intervened].tolist()}
    for batch_size in (None, 4):
        seen = [tuple(row) for b in masked.get(batch_size) for row in b.observations.numpy().tolist()]
        assert len(seen) == len(expected) and set(seen) == expected, batch_size


@pytest.mark.parametrize("algo", [PPO, A2C])
def test_sb3_trains_on_the_masked_round(algo: type) -> None:
    model = sb3_model(algo, "Drift", False)
    model.set_logger(configure(None, []))
    model.rollout_buffer = fill_rollout_buffer(model, stack_round(fragments(marked())))
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.train()
    assert any(
        not np.array_equal(a.numpy(), b.detach().numpy())
        for a, b in zip(before, model.policy.parameters(), strict=True)
    )


def test_a_round_commanded_throughout_has_no_policy_step_and_other_buffers_are_refused() -> None:
    model = sb3_model(PPO, "Drift", False)
    everything = np.ones((N_STEPS, N_ENVS), bool)
    buffer = fill_rollout_buffer(model, stack_round(fragments(everything)))
    assert policy_steps(buffer) == 0 and list(buffer.get(4)) == []
    other = DictRolloutBuffer.__new__(DictRolloutBuffer)
    with pytest.raises(ValueError, match="DictRolloutBuffer"):
        keep_policy_steps(other, everything)
