"""Gradient-step debt in ratio and episodic modes follows SB3's train_freq/gradient_steps semantics."""

from steady_learner.schedule import UpdateSchedule


def test_ratio_mode_pays_per_step_after_learning_starts() -> None:
    schedule = UpdateSchedule(mode="ratio", updates_per_step=0.5, learning_starts=100)
    schedule.on_steps(0, 80)
    assert schedule.owed == 0
    schedule.on_steps(80, 120)  # 20 steps past learning_starts
    assert schedule.owed == 10
    schedule.on_episode(200, 120)  # episodes do not matter in ratio mode
    assert schedule.take(4) == 4 and schedule.owed == 6


def test_episodic_mode_pays_whole_episodes_once_training_started() -> None:
    schedule = UpdateSchedule(mode="episodic", updates_per_step=1.0, learning_starts=100)
    schedule.on_steps(0, 100)
    schedule.on_episode(100, 100)  # SB3 trains only when num_timesteps > learning_starts
    assert schedule.owed == 0
    schedule.on_steps(100, 300)
    schedule.on_episode(200, 300)
    assert schedule.owed == 200
    assert schedule.take(16) == 16


def test_fractions_stay_owed() -> None:
    schedule = UpdateSchedule(mode="ratio", updates_per_step=0.25, learning_starts=0)
    schedule.on_steps(0, 3)
    assert schedule.take(10) == 0
    schedule.on_steps(3, 5)
    assert schedule.take(10) == 1 and schedule.owed == 0.25
