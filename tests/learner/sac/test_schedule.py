"""Gradient steps owed follow SB3's train_freq / gradient_steps semantics: checked against the closed
form for several (n, k, unit), and against SB3's own `learn()` loop on the same episodes."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import SAC
from steady_learner.sac.schedule import UpdateSchedule
from steady_shared.params.sac import SACParams

LENGTHS = [7, 13, 5, 9, 11, 3, 8, 6, 12, 4] * 6
"""Episode lengths of the test stream (varied, so per-episode and per-step rollouts differ)."""


def schedule(n: int, unit: str, k: int, *, starts: int, total: int, mode: str = "ratio") -> UpdateSchedule:
    params = SACParams.from_zoo(
        {"train_freq": [n, unit], "gradient_steps": k, "learning_starts": starts, "n_timesteps": total}
    )
    return UpdateSchedule.for_run(params, mode)


def feed(sched: UpdateSchedule, lengths: list[int], total: int, batch: int = 1) -> int:
    """Deliver the episodes' steps `batch` at a time (cut at the budget, as the learner does); return
    every gradient step the schedule asked for."""
    done = steps = 0
    ends: list[int] = []
    for length in lengths:
        ends.append((ends[-1] if ends else 0) + length)
    episode = 0
    while steps < total:
        after = min(steps + batch, total)
        sched.on_steps(steps, after)
        while episode < len(ends) and ends[episode] <= after:
            sched.on_episode(lengths[episode], int(ends[episode]))  # the step it ended at, as the learner
            episode += 1
        if after == total and (episode == len(ends) or ends[episode - 1] != after if episode else True):
            open_steps = after - (ends[episode - 1] if episode else 0)
            if open_steps:
                sched.on_episode(open_steps, after)  # the budget cut an episode: reported as one
        steps = after
        done += sched.take(10**9)
    return done


def closed_form(n: int, unit: str, k: int, starts: int, lengths: list[int], total: int) -> int:
    """What SB3 does: after each rollout with num_timesteps > learning_starts, k updates (or the
    rollout's env steps for k = -1); the rollout in progress when the budget ends is paid too."""
    if unit == "step":
        rollouts = -(-total // n)
        return sum(
            (k if k > 0 else min(n, total - (j - 1) * n)) for j in range(1, rollouts + 1) if j * n > starts
        )
    owed, t, in_rollout, steps_in = 0, 0, 0, 0
    for length in lengths:
        length = min(length, total - t)
        if length <= 0:
            break
        t += length
        in_rollout += 1
        steps_in += length
        if in_rollout == n or t == total:
            if t > starts:
                owed += k if k > 0 else steps_in
            in_rollout = steps_in = 0
    return owed


CASES = [
    (1, "step", 1, 0),
    (1, "step", 1, 100),
    (4, "step", 1, 10),
    (8, "step", 8, 10),
    (8, "step", -1, 10),
    (3, "step", 5, 0),
    (1, "episode", 1, 0),
    (1, "episode", 64, 30),
    (1, "episode", -1, 30),
    (2, "episode", 3, 0),
    (3, "episode", -1, 20),
    (4, "episode", 10, 50),
]


@pytest.mark.parametrize(("n", "unit", "k", "starts"), CASES)
@pytest.mark.parametrize("total", [200, 317])
@pytest.mark.parametrize("batch", [1, 16])
def test_owed_updates_match_the_closed_form(
    n: int, unit: str, k: int, starts: int, total: int, batch: int
) -> None:
    for mode in ("ratio", "episodic"):
        sched = schedule(n, unit, k, starts=starts, total=total, mode=mode)
        assert feed(sched, LENGTHS, total, batch) == closed_form(n, unit, k, starts, LENGTHS, total), mode
        assert sched.owed == 0 and sched.held == 0


def test_k_updates_per_n_episodes_not_per_step() -> None:
    """Item 9: [1, "episode"] with gradient_steps 64 is 64 per episode (the Zoo's donkey entry), not
    64 per env step; [2, "episode"] with 3 is 3 per two episodes."""
    sched = schedule(1, "episode", 64, starts=0, total=10_000)
    sched.on_steps(0, 500)
    assert sched.owed == 0
    sched.on_episode(500, 500)
    assert sched.owed == 64
    sched = schedule(2, "episode", 3, starts=0, total=10_000)
    sched.on_steps(0, 300)
    sched.on_episode(100, 100)
    assert sched.owed == 0
    sched.on_episode(200, 300)
    assert sched.owed == 3
    sched = schedule(1, "episode", -1, starts=0, total=10_000)
    sched.on_steps(0, 250)
    sched.on_episode(250, 250)
    assert sched.owed == 250


def test_episodic_mode_holds_step_rollouts_until_an_episode_ends() -> None:
    sched = schedule(4, "step", 2, starts=0, total=10_000, mode="episodic")
    sched.on_steps(0, 40)
    assert (sched.owed, sched.held) == (0, 20)
    sched.on_episode(40, 40)
    assert (sched.owed, sched.held) == (20, 0)


def test_updates_per_step_override_and_fractions_stay_owed() -> None:
    params = SACParams.from_zoo({"learning_starts": 100, "n_timesteps": 10_000})
    sched = UpdateSchedule.for_run(params, "ratio", updates_per_step=0.25)
    sched.on_steps(0, 80)
    assert sched.owed == 0
    sched.on_steps(80, 106)  # 6 steps past learning_starts
    assert sched.take(10) == 1 and sched.owed == 0.5
    sched.on_episode(50, 106)  # episodes do not matter with a fixed ratio
    assert sched.owed == 0.5


class FixedEpisodes(gym.Env[np.ndarray, np.ndarray]):
    """Episodes of the given lengths in turn (truncated), with a 1-d observation and action."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, lengths: list[int]) -> None:
        self.lengths = lengths
        self.episode = -1
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action: np.ndarray) -> Any:
        self.t += 1
        truncated = self.t >= self.lengths[self.episode % len(self.lengths)]
        return np.zeros(1, np.float32), 0.0, False, truncated, {}


@pytest.mark.parametrize(
    ("n", "unit", "k", "starts"),
    [
        (8, "step", 8, 10),
        (4, "step", -1, 10),
        (1, "episode", 64, 30),
        (1, "episode", -1, 0),
        (3, "episode", 2, 20),
    ],
)
def test_sb3_learn_does_the_same_number_of_gradient_steps(n: int, unit: str, k: int, starts: int) -> None:
    """SB3's own learn() loop on the same episodes, with train() counting instead of training."""
    ends = np.cumsum(LENGTHS)
    # a rollout boundary past 80 steps, where SB3's learn() stops too
    total = 96 if unit == "step" else int(next(e for i, e in enumerate(ends) if (i + 1) % n == 0 and e >= 80))
    model = SAC(
        "MlpPolicy",
        FixedEpisodes(LENGTHS),
        train_freq=(n, unit),
        gradient_steps=k,
        learning_starts=starts,
        policy_kwargs={"net_arch": [4]},
        buffer_size=1000,
        seed=0,
        device="cpu",
    )
    done: list[int] = []
    model.train = lambda gradient_steps, batch_size=64: done.append(gradient_steps)  # type: ignore[method-assign]
    model.learn(total_timesteps=total)
    assert model.num_timesteps == total
    ours = feed(schedule(n, unit, k, starts=starts, total=total), LENGTHS, total)
    assert ours == sum(done) > 0
