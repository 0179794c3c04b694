"""The training step fails safe: a replay buffer poisoned with 3e38 (finite, so accepted) makes SAC's
losses non-finite; the guard puts the last good state back each time and training goes on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from steady_learner.sac.guard import TrainingGuard
from steady_learner.sac.model import build_sac
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.sac import SACParams
from steady_shared.protocol.messages import BoxSpace


def tiny_sac(logs: Path, strategy: str = "gsde"):  # type: ignore[no-untyped-def]
    params = SACParams.from_zoo(
        {"learning_starts": 0, "batch_size": 32, "buffer_size": 1000, "policy_kwargs": {"net_arch": [16]}}
    )
    model = build_sac(
        params,
        Exploration.parse(strategy),
        BoxSpace.of(np.full(3, -1.0, np.float32), np.full(3, 1.0, np.float32)),
        BoxSpace.of(np.full(1, -2.0, np.float32), np.full(1, 2.0, np.float32)),
        seed=0,
        tensorboard_log=None,
        device="cpu",
    )
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(str(logs), ["csv"]))  # csv checks that the logger's maps agree
    model._total_timesteps = 10_000
    return model


def fill(model, n: int, value: float | None) -> None:  # type: ignore[no-untyped-def]
    """n transitions into the replay buffer: random, or every observation and reward = value."""
    rng = np.random.default_rng(0)
    buffer = model.replay_buffer
    for _ in range(n):
        obs = rng.uniform(-1, 1, (1, 3)).astype(np.float32)
        reward = rng.uniform(-1, 1, 1).astype(np.float32)
        if value is not None:
            obs[:] = value
            reward[:] = value
        buffer.add(obs, obs, rng.uniform(-1, 1, (1, 1)).astype(np.float32), reward, np.array([False]), [{}])


def parameters(model) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    return [p.detach().numpy().copy() for p in model.policy.parameters()] + [
        model.log_ent_coef.detach().numpy().copy()
    ]


@pytest.mark.parametrize("strategy", ["gsde", "gaussian"])
def test_a_poisoned_buffer_never_makes_the_model_non_finite(tmp_path: Path, strategy: str) -> None:
    model = tiny_sac(tmp_path, strategy)
    fill(model, 200, None)
    guard = TrainingGuard(model)
    assert guard.train(8, 32)
    guard.snapshot()  # the learner snapshots after each publish
    good = parameters(model)
    fill(model, 800, 3e38)  # most of the buffer is now poison
    results = [guard.train(8, 32) for _ in range(10)]
    assert not all(results) and guard.bad_chunks == results.count(False) > 0
    assert guard.bad_updates == 8 * guard.bad_chunks
    model.logger.dump(step=1)  # what the learner's progress log does next
    for tensor in model.policy.parameters():
        assert torch.isfinite(tensor).all()
    assert torch.isfinite(model.log_ent_coef).all()
    if not results[-1]:
        for before, after in zip(good, parameters(model), strict=True):
            np.testing.assert_array_equal(before, after)  # exactly the snapshot
    # the optimizers were restored too: a clean buffer trains on normally from the good state
    model.replay_buffer.reset()
    fill(model, 200, None)
    assert all(guard.train(8, 32) for _ in range(3))
    assert guard.finite() == ""


def test_a_snapshot_is_not_changed_by_training_after_it(tmp_path: Path) -> None:
    model = tiny_sac(tmp_path)
    fill(model, 200, None)
    guard = TrainingGuard(model)
    assert guard.train(4, 32)
    guard.snapshot()
    saved = parameters(model)
    adam = {k: v.clone() for k, v in model.actor.optimizer.state_dict()["state"][0].items()}
    assert guard.train(16, 32)
    guard.restore()
    for before, after in zip(saved, parameters(model), strict=True):
        np.testing.assert_array_equal(before, after)
    restored = model.actor.optimizer.state_dict()["state"][0]
    for key, value in adam.items():
        torch.testing.assert_close(restored[key], value)
    assert guard.train(4, 32) and guard.train(4, 32)  # restore twice from the same snapshot works
    guard.restore()
    for before, after in zip(saved, parameters(model), strict=True):
        np.testing.assert_array_equal(before, after)
