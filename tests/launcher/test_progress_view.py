"""steady-local's progress line says what the run is doing: collecting, paying the gradient steps it
still owes after the budget (with an ETA), or the final evaluation."""

from __future__ import annotations

import threading

from steady_launcher.progress_view import ProgressView
from steady_shared.protocol.messages import LearnerStatus


def view_with(*statuses: tuple[float, LearnerStatus]) -> ProgressView:
    view = ProgressView.__new__(ProgressView)  # no Zenoh session: the line is plain formatting
    view._lock = threading.Lock()
    view._history = [(t, s.num_timesteps, s.n_updates) for t, s in statuses]
    view.status = statuses[-1][1]
    return view


def status(steps: int, updates: int, owed: float) -> LearnerStatus:
    return LearnerStatus(
        run_id="r",
        seq=0,
        num_timesteps=steps,
        total_timesteps=1000,
        n_updates=updates,
        weights_version=3,
        episodes=2,
        counters={},
        metrics={"learner/owed_updates": owed, "lead/actor_wait_s": 4.0},
    )


def test_collecting_shows_both_rates() -> None:
    line = view_with((0.0, status(100, 50, 0)), (2.0, status(300, 250, 0))).line()
    assert "100 env steps/s, 100 updates/s" in line and "actors waited 4 s" in line


def test_after_the_budget_the_last_gradient_steps_have_an_eta() -> None:
    line = view_with((0.0, status(1000, 500, 400)), (2.0, status(1000, 700, 200))).line()
    assert "budget collected: training its last 200 gradient steps (100/s, about 2 s left)" in line


def test_once_trained_it_says_the_final_evaluation_runs() -> None:
    line = view_with((0.0, status(1000, 900, 0)), (2.0, status(1000, 900, 0))).line()
    assert "budget trained: final evaluation" in line and "0 env steps/s" not in line
