"""The batch screen agrees with the exact checks it stands in front of: on every batch, it passes exactly
those the three exact checks pass (crafted values at and beyond every bound, per-element windows,
SAC and on-policy action rules), and the reward magnitude it reports is the batch's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from steady_learner.intake.bounds import OutOfBounds, ValueBounds
from steady_learner.intake.ingest import ACTION_TOLERANCE
from steady_learner.intake.run_bounds import RunBounds
from steady_learner.intake.screen import BatchScreen
from steady_shared.protocol.codec import ProtocolError, check_batch_against_spaces
from steady_shared.protocol.messages import BoxSpace, TransitionBatch

PENDULUM = BoxSpace.of([-1.0, -1.0, -8.0], [1.0, 1.0, 8.0])  # windows [-3, 3], [-3, 3], [-24, 24]
HALF_OPEN = BoxSpace.of([-1.0, -np.inf, -np.inf], [1.0, np.inf, np.inf])
SYMMETRIC = BoxSpace.of([-2.0, -2.0], [2.0, 2.0])
SKEWED = BoxSpace.of([-1.0, 0.0], [3.0, 0.5])


def make(observations: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> TransitionBatch:
    n = observations.shape[0]
    return TransitionBatch(
        run_id="run",
        actor_id="a0",
        seq=0,
        policy_version=-1,
        observations=observations.astype(np.float32),
        actions=actions.astype(np.float32),
        rewards=rewards.astype(np.float32),
        next_observations=np.roll(observations, 1, axis=0).astype(np.float32),
        terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )


def exact_verdict(
    batch: TransitionBatch, obs: BoxSpace, act: BoxSpace, bounds: ValueBounds, run: RunBounds
) -> bool:
    tolerance = ACTION_TOLERANCE if bounds.actions_in_space else math.inf
    try:
        check_batch_against_spaces(batch, obs, act, action_tolerance=tolerance)
        bounds.check(batch)
        run.check(batch, obs)
    except (ProtocolError, OutOfBounds):
        return False
    return True


def screen_of(obs: BoxSpace, act: BoxSpace, bounds: ValueBounds, run: RunBounds) -> BatchScreen:
    return BatchScreen(
        obs,
        act,
        observation_window=run.observation_window(obs),
        max_abs_observation=bounds.max_abs_observation,
        max_abs_action=bounds.max_abs_action,
        action_tolerance=ACTION_TOLERANCE if bounds.actions_in_space else math.inf,
    )


def crafted_values(rng: np.random.Generator, shape: tuple[int, ...], edges: list[float]) -> np.ndarray:
    """Mostly ordinary values, with a few at, just inside and just beyond the given edges."""
    values = rng.uniform(0.0, 0.4, shape)  # inside every interval of the cases below
    for _ in range(int(rng.random() < 0.3) + int(rng.random() < 0.05)):
        edge = float(rng.choice(edges))
        nudge = float(rng.choice([0.0, 1e-7, -1e-7, 1e-3, -1e-3])) * max(1.0, abs(edge))
        values[tuple(int(rng.integers(0, d)) for d in shape)] = edge + nudge
    return values


@pytest.mark.parametrize(
    ("obs", "act", "bounds"),
    [
        (PENDULUM, SYMMETRIC, ValueBounds()),
        (HALF_OPEN, SKEWED, ValueBounds(max_abs_observation=50.0, max_abs_reward=10.0)),
        (HALF_OPEN, SYMMETRIC, ValueBounds(max_abs_action=5.0)),  # on-policy: actions bounded in size
        (PENDULUM, SKEWED, ValueBounds(max_abs_observation=20.0, max_abs_action=1.5)),
    ],
)
def test_the_screen_passes_exactly_what_the_exact_checks_pass(
    obs: BoxSpace, act: BoxSpace, bounds: ValueBounds
) -> None:
    rng = np.random.default_rng(17)
    run = RunBounds(warmup_transitions=0)
    run.reward_scale = 2.0  # reward bound 2,000 (factor 1,000)
    screen = screen_of(obs, act, bounds, run)
    obs_edges = [3.0, -3.0, 24.0, -24.0, 20.0, -20.0, 50.0, -50.0, 1e6, -1e6, 2.0e6, 3e38, -3e38]
    act_edges = [-1.0, 3.0, 0.0, 0.5, 2.0, -2.0, 1.5, -1.5, 5.0, -5.0, 2.0001, -1.0001, 3e38]
    reward_edges = [10.0, -10.0, 2000.0, -2000.0, 1e6, -1e6, 3e38]
    bound = min(bounds.max_abs_reward, run.reward_bound())
    seen = {True: 0, False: 0}
    for _ in range(800):
        n = int(rng.integers(1, 9))
        batch = make(
            crafted_values(rng, (n, *obs.shape), obs_edges),
            crafted_values(rng, (n, *act.shape), act_edges),
            crafted_values(rng, (n,), reward_edges),
        )
        expected = exact_verdict(batch, obs, act, bounds, run)
        largest = screen.passes(batch, bound)
        assert (largest is not None) == expected, batch
        if largest is not None:
            assert largest == float(np.abs(batch.rewards).max())
        seen[expected] += 1
    assert min(seen.values()) > 100  # both verdicts were exercised


def test_a_batch_of_other_shapes_is_left_to_the_exact_checks() -> None:
    bounds, run = ValueBounds(), RunBounds()
    screen = screen_of(PENDULUM, SYMMETRIC, bounds, run)
    wide = make(np.zeros((4, 4)), np.zeros((4, 2)), np.zeros(4))
    assert screen.passes(wide, 1e6) is None
    assert not exact_verdict(wide, PENDULUM, SYMMETRIC, bounds, run)


def test_nan_never_passes_the_screen() -> None:
    # the codec refuses NaN before; the screen must not let one through if it ever got one
    screen = screen_of(HALF_OPEN, SYMMETRIC, ValueBounds(), RunBounds())
    for field in ("observations", "actions", "rewards"):
        arrays = {"observations": np.zeros((3, 3)), "actions": np.zeros((3, 2)), "rewards": np.zeros(3)}
        arrays[field].flat[1] = np.nan
        assert screen.passes(make(**arrays), 1e6) is None, field
