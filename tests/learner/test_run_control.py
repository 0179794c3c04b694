"""How a run ends (`run_control`): commands, the budget, repeated stop commands, the final evaluation."""

from steady_learner.run_control import STOP_EVERY_S, RunControl
from steady_shared.protocol.messages import Command


def control(every: int = 0) -> RunControl:
    return RunControl("r", eval_every_steps=every, final_eval_timeout_s=5.0)


def command(name: str, run_id: str = "r", actor_id: str = "") -> Command:
    return Command(run_id=run_id, command=name, reason="because", actor_id=actor_id)


def test_stop_before_the_budget_finishes_early_with_the_reason() -> None:
    run = control()
    run.on_command(command("stop", run_id="other"), num_timesteps=0, total_timesteps=10)
    run.on_command(command("stop", actor_id="a0"), num_timesteps=0, total_timesteps=10)
    assert not run.done(False, 0.0)
    run.on_command(command("estop"), num_timesteps=3, total_timesteps=10)
    assert run.done(False, 1.0) and run.reason(10) == "estop: because"


def test_stop_after_the_budget_changes_nothing() -> None:
    run = control()
    run.on_command(command("stop"), num_timesteps=10, total_timesteps=10)
    assert run.stop_requested == "" and run.reason(10) == "budget of 10 steps reached"


def test_pause_and_resume() -> None:
    run = control()
    run.on_command(command("pause"), num_timesteps=0, total_timesteps=10)
    assert run.paused
    run.on_command(command("resume"), num_timesteps=0, total_timesteps=10)
    assert not run.paused


def test_stops_are_repeated_every_second_and_spare_evaluators_while_they_score() -> None:
    run = control()
    first = run.stops(100.0, evaluating=True, train_actors=["a0", "a1"], total_timesteps=10)
    assert [c.actor_id for c in first] == ["a0", "a1"]
    half = 100.0 + STOP_EVERY_S / 2
    assert run.stops(half, evaluating=True, train_actors=["a0", "a1"], total_timesteps=10) == []
    again = run.stops(100.0 + STOP_EVERY_S, evaluating=True, train_actors=["a0", "a1"], total_timesteps=10)
    assert [c.actor_id for c in again] == ["a0", "a1"]


def test_the_evaluation_ending_stops_everyone_at_once() -> None:
    """Not a second after the training actors' last stop: the run's end waits for nobody."""
    run = control()
    run.stops(100.0, evaluating=True, train_actors=["a0"], total_timesteps=10)
    everyone = run.stops(100.0 + STOP_EVERY_S / 10, evaluating=False, train_actors=[], total_timesteps=10)
    assert [(c.actor_id, c.command, c.reason) for c in everyone] == [
        ("", "stop", "budget of 10 steps reached")
    ]
    assert run.stops(100.0 + STOP_EVERY_S / 5, evaluating=False, train_actors=[], total_timesteps=10) == []


def test_the_final_evaluation_is_waited_for_until_done_or_timed_out() -> None:
    run = control(every=100)
    assert run.done(True, 10.0)
    assert run.final_eval_pending(11.0, 250, set(), evaluators_alive=True)
    assert not run.final_eval_pending(11.0, 250, {200}, evaluators_alive=True)
    assert not run.final_eval_pending(11.0, 250, set(), evaluators_alive=False)
    assert not run.final_eval_pending(11.0, 50, set(), evaluators_alive=True)  # no point reached yet
    assert not run.final_eval_pending(15.0, 250, set(), evaluators_alive=True)  # 5 s timeout
