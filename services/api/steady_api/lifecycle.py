"""The run state machine. Every change is one conditional `UPDATE ... WHERE state IN (...)`, so the
database decides between concurrent requests: of two simultaneous starts exactly one updates a row.

    created --start--> running --pause--> paused --resume--> running
    created --stop--> finished                       (cancelled before it ran)
    running | paused --stop--> stopping              (actors told to stop, then the learner interrupted)
    running | paused | stopping --estop--> stopping  (emergency stop first, then as stop)
    running | paused | stopping --(learner exits)--> finished | failed
    created | running | paused | stopping --(start failed, learner crashed)--> failed

`finished` and `failed` are terminal; only they may be deleted.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import case, update
from sqlalchemy.orm import Session

from steady_api import models
from steady_api.models import utcnow

STATES = ("created", "running", "paused", "stopping", "finished", "failed")
ACTIVE = ("running", "paused", "stopping")
TERMINAL = ("finished", "failed")

ACTIONS: dict[str, dict[str, str]] = {
    "start": {"created": "running"},
    "pause": {"running": "paused"},
    "resume": {"paused": "running"},
    "stop": {"created": "finished", "running": "stopping", "paused": "stopping"},
    "estop": {"running": "stopping", "paused": "stopping", "stopping": "stopping"},
}
"""action -> {from state: to state}."""


def allowed_actions(state: str) -> list[str]:
    """What a client may do to a run in `state` (`delete` included for terminal states)."""
    actions = [name for name, moves in ACTIONS.items() if state in moves]
    return [*actions, "delete"] if state in TERMINAL else actions


class IllegalTransition(Exception):
    """The run is not in a state the action starts from; nothing was changed."""

    def __init__(self, run_id: str, action: str, state: str) -> None:
        super().__init__(f"cannot {action} run {run_id} in state {state}")
        self.run_id = run_id
        self.action = action
        self.state = state
        self.allowed = allowed_actions(state)


class RunNotFound(Exception):
    pass


def apply(db: Session, run_id: str, action: str, **values: Any) -> tuple[str, str]:
    """Apply `action` to the run atomically; return (previous state, new state).

    `values` are further columns set in the same statement. Commits. Raises RunNotFound or
    IllegalTransition (after which the row is unchanged)."""
    moves = ACTIONS[action]
    run = db.get(models.Run, run_id)
    if run is None:
        raise RunNotFound(run_id)
    previous = run.state
    db.rollback()  # no read snapshot held across the conditional update
    return previous, move(db, run_id, moves, action=action, **values)


def move(db: Session, run_id: str, moves: dict[str, str], *, action: str, **values: Any) -> str:
    """`UPDATE runs SET state = CASE state ... END WHERE id = :id AND state IN (moves)`; commits."""
    now: datetime = utcnow()
    new_state = case(moves, value=models.Run.state)
    statement = (
        update(models.Run)
        .where(models.Run.id == run_id, models.Run.state.in_(list(moves)))
        .values(state=new_state, state_changed_at=now, **values)
        .execution_options(synchronize_session=False)
    )
    result = db.execute(statement)
    db.commit()
    if result.rowcount == 1:  # type: ignore[attr-defined]
        run = db.get(models.Run, run_id)
        assert run is not None
        db.refresh(run)
        return run.state
    run = db.get(models.Run, run_id)
    if run is None:
        raise RunNotFound(run_id)
    db.refresh(run)
    raise IllegalTransition(run_id, action, run.state)


def finish(db: Session, run_id: str, *, failed: bool, error: str | None = None) -> str | None:
    """Mark an active run finished or failed (from the supervisor); None if it was not active."""
    target = "failed" if failed else "finished"
    values: dict[str, Any] = {"finished_at": utcnow(), "learner_online": False}
    if error is not None:
        values["error"] = error
    try:
        return move(db, run_id, dict.fromkeys((*ACTIVE, "created"), target), action="finish", **values)
    except (IllegalTransition, RunNotFound):
        return None
