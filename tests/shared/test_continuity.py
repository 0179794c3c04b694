"""Continuity cost C = 100 * mean_{t,j} ((a[t+1,j] - a[t,j]) / (high[j] - low[j]))**2 and its meter."""

from __future__ import annotations

import numpy as np
import pytest
from steady_shared.continuity import ContinuityMeter, continuity_cost, mean_abs_action_diff

LOW = np.array([-2.0, 0.0, -1.0], dtype=np.float32)
HIGH = np.array([1.0, 3.0, 1.0], dtype=np.float32)


def test_constant_action_costs_zero() -> None:
    actions = np.tile(np.array([0.5, 1.0, -0.3]), (50, 1))
    assert continuity_cost(actions, LOW, HIGH) == 0.0


def test_bang_bang_between_limits_costs_100() -> None:
    actions = np.array([LOW if t % 2 == 0 else HIGH for t in range(31)])
    assert continuity_cost(actions, LOW, HIGH) == pytest.approx(100.0, abs=1e-9)


def test_hand_computed_example() -> None:
    low, high = np.array([-1.0, 0.0]), np.array([1.0, 4.0])
    actions = np.array([[0.0, 0.0], [1.0, 2.0], [1.0, 4.0]])
    # normalised steps: (0.5, 0.5) then (0.0, 0.5); squares 0.25, 0.25, 0, 0.25 -> mean 0.1875
    assert continuity_cost(actions, low, high) == pytest.approx(18.75, abs=1e-12)


def test_normalisation_is_per_dimension() -> None:
    # the same relative move (half the range) costs the same on a narrow and on a wide dimension
    low, high = np.array([0.0, -100.0]), np.array([0.1, 100.0])
    actions = np.array([[0.0, -50.0], [0.05, 50.0]])
    assert continuity_cost(actions, low, high) == pytest.approx(25.0)


@pytest.mark.parametrize("length", [0, 1])
def test_short_episodes_cost_zero(length: int) -> None:
    actions = np.zeros((length, 3))
    assert continuity_cost(actions, LOW, HIGH) == 0.0
    assert continuity_cost(np.array([]), LOW, HIGH) == 0.0
    meter = ContinuityMeter(LOW, HIGH)
    for a in actions:
        meter.update(a)
    assert meter.value == 0.0 and meter.transitions == 0


def test_cost_in_range_for_actions_within_bounds() -> None:
    rng = np.random.default_rng(0)
    actions = rng.uniform(LOW, HIGH, size=(500, 3))
    cost = continuity_cost(actions, LOW, HIGH)
    # independent uniform actions: E[(u - v)^2] = 1/6 of the squared range
    assert 0.0 < cost < 100.0
    assert cost == pytest.approx(100.0 / 6.0, rel=0.1)


def test_meter_equals_function_on_the_same_sequence() -> None:
    rng = np.random.default_rng(7)
    meter = ContinuityMeter(LOW, HIGH)
    for length in (2, 3, 17, 200):
        meter.reset()
        actions = rng.uniform(LOW, HIGH, size=(length, 3)).astype(np.float32)
        for t, a in enumerate(actions):
            meter.update(a)
            assert meter.transitions == t
            assert meter.value == pytest.approx(
                continuity_cost(actions[: t + 1], LOW, HIGH), rel=1e-12, abs=1e-12
            )
        assert meter.value == pytest.approx(continuity_cost(actions, LOW, HIGH), rel=1e-12)


def test_meter_reset_starts_a_new_episode() -> None:
    meter = ContinuityMeter(LOW, HIGH)
    meter.update(LOW)
    meter.update(HIGH)
    assert meter.value == pytest.approx(100.0)
    meter.reset()
    meter.update(HIGH)  # no transition from the previous episode's last action
    assert meter.value == 0.0
    meter.update(HIGH)
    assert meter.value == 0.0 and meter.transitions == 1


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match=r"shape \[T, 3\]"):
        continuity_cost(np.zeros((4, 2)), LOW, HIGH)
    with pytest.raises(ValueError, match=r"shape \[T, 3\]"):
        continuity_cost(np.zeros(4), LOW, HIGH)
    with pytest.raises(ValueError, match="NaN or inf"):
        continuity_cost(np.array([[0.0, np.nan, 0.0], [0.0, 0.0, 0.0]]), LOW, HIGH)
    with pytest.raises(ValueError, match="finite"):
        continuity_cost(np.zeros((2, 3)), LOW, np.array([1.0, np.inf, 1.0]))
    with pytest.raises(ValueError, match="strictly below"):
        ContinuityMeter(LOW, np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="same shape"):
        ContinuityMeter(LOW, HIGH[:2])
    meter = ContinuityMeter(LOW, HIGH)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        meter.update(np.zeros(2))
    with pytest.raises(ValueError, match="NaN or inf"):
        meter.update(np.array([0.0, np.inf, 0.0]))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("position", [0, 2])
def test_the_meter_refuses_a_non_finite_action_anywhere_even_first(bad: float, position: int) -> None:
    for before in ([], [np.zeros(3)]):  # the first action of an episode, and one with a predecessor
        meter = ContinuityMeter(LOW, HIGH)
        for a in before:
            meter.update(a)
        action = np.zeros(3, dtype=np.float32)
        action[position] = bad
        with pytest.raises(ValueError, match="NaN or inf"):
            meter.update(action)
        with pytest.raises(ValueError, match="NaN or inf"):
            meter.update(action, intervened=True)
        assert meter.transitions == 0  # refused: nothing counted


def test_the_meter_takes_huge_finite_actions_and_other_sequences() -> None:
    meter = ContinuityMeter(LOW, HIGH)
    meter.update([1e308, -1e308, 1e308])  # their sum overflows: checked value by value, accepted
    meter.update((0.0, 0.0, 0.0))
    assert meter.transitions == 1 and meter.value == np.inf  # a step beyond float64, as numpy gives
    meter.reset()
    meter.update(np.array([0.5, 0.5, 0.5], dtype=np.float32))
    meter.update(np.array([[0.0, 0.0, 0.0]]).reshape(3))
    assert meter.value == pytest.approx(continuity_cost(np.array([[0.5] * 3, [0.0] * 3]), LOW, HIGH))


def test_mean_abs_action_diff_on_normalised_actions() -> None:
    low, high = np.array([-1.0, 0.0]), np.array([1.0, 10.0])
    constant = np.tile([0.3, 4.0], (6, 1))
    assert mean_abs_action_diff(constant, low, high) == 0.0
    bang = np.array([low, high] * 5)
    assert mean_abs_action_diff(bang, low, high) == pytest.approx(2.0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(low, high, size=(50, 2))
    meter = ContinuityMeter(low, high)
    for a in actions:
        meter.update(a)
    assert meter.mean_abs_diff == pytest.approx(mean_abs_action_diff(actions, low, high), rel=1e-12)
    assert mean_abs_action_diff(actions[:1], low, high) == 0.0


def test_an_intervened_step_breaks_the_sequence_and_is_charged_nothing() -> None:
    low, high = np.array([-1.0]), np.array([1.0])
    meter = ContinuityMeter(low, high)
    actions = [0.0, 0.5, -1.0, 1.0, 0.9, 0.8]
    intervened = [False, False, True, True, False, False]
    for a, flag in zip(actions, intervened, strict=True):
        meter.update(np.array([a]), intervened=flag)
    # the pairs (0.0, 0.5) and (0.9, 0.8): both ends policy steps
    expected = continuity_cost(np.array([[0.0], [0.5]]), low, high) + continuity_cost(
        np.array([[0.9], [0.8]]), low, high
    )
    assert meter.transitions == 2
    assert meter.value == pytest.approx(expected / 2, rel=1e-12)
    assert meter.mean_abs_diff == pytest.approx((0.25 + 0.05) / 2 * 2, rel=1e-12)
