"""How a run ends: the api's lifecycle commands (stop, estop, pause, resume), the budget, the stop
commands sent to actors, and the wait for a final evaluation."""

from __future__ import annotations

import logging

from steady_shared.protocol.messages import Command

log = logging.getLogger(__name__)

STOP_EVERY_S = 1.0
"""Stop commands are repeated this often once the run is done (late joiners, lost commands)."""


class RunControl:
    """The run's lifecycle state, fed by commands (inbox thread) and read by the main thread."""

    def __init__(self, run_id: str, *, eval_every_steps: int, final_eval_timeout_s: float) -> None:
        self.run_id = run_id
        self.eval_every_steps = eval_every_steps
        self.final_eval_timeout_s = final_eval_timeout_s
        self.paused = False
        self.stop_requested = ""
        """Why a command asked the run to finish early ("" while none did)."""
        self._done_at: float | None = None
        self._stop_sent_at = -1e9
        self._stop_targets: list[str] = []

    def on_command(self, command: Command, *, num_timesteps: int, total_timesteps: int) -> None:
        """Stop and estop finish the run the same graceful way as the budget (actors stop, their data
        is drained, checkpoint); pause / resume suspend and restart training (ingest goes on)."""
        if command.run_id != self.run_id or command.actor_id:
            return
        if command.command in ("stop", "estop") and not self.stop_requested:
            if num_timesteps < total_timesteps:
                self.stop_requested = f"{command.command}: {command.reason or 'requested'}"
                log.info("finishing early: %s", self.stop_requested)
        elif command.command in ("pause", "resume"):
            self.paused = command.command == "pause"
            log.info("training %s", "paused" if self.paused else "resumed")

    @property
    def estopped(self) -> bool:
        """An estop command finished the run (no final evaluation follows)."""
        return self.stop_requested.startswith("estop")

    def done(self, budget_reached: bool, now: float) -> bool:
        """True once the budget is reached or a command asked to stop (remembering when)."""
        finished = budget_reached or bool(self.stop_requested)
        if finished and self._done_at is None:
            self._done_at = now
        return finished

    def reason(self, total_timesteps: int) -> str:
        return self.stop_requested or f"budget of {total_timesteps} steps reached"

    def final_eval_pending(
        self, now: float, num_timesteps: int, completed: set[int], evaluators_alive: bool
    ) -> bool:
        """While an evaluation actor is still scoring the final weights (bounded by a timeout):
        `completed` are the evaluation points done, `evaluators_alive` whether an evaluation actor of
        the run is alive."""
        every = self.eval_every_steps
        if not every or self.stop_requested or not evaluators_alive:
            return False
        final_point = (num_timesteps // every) * every
        if final_point == 0 or final_point in completed:
            return False
        assert self._done_at is not None
        return now - self._done_at < self.final_eval_timeout_s

    def stops(
        self, now: float, *, evaluating: bool, train_actors: list[str], total_timesteps: int
    ) -> list[Command]:
        """The stop commands due now: every actor, or while the final evaluation runs, only the
        training actors. The same stops are repeated every `STOP_EVERY_S`; new targets (the final
        evaluation ended: now everyone) are stopped at once, so the run does not wait a second more."""
        targets = train_actors if evaluating else [""]
        if now - self._stop_sent_at < STOP_EVERY_S and targets == self._stop_targets:
            return []
        self._stop_sent_at, self._stop_targets = now, targets
        reason = self.reason(total_timesteps)
        return [Command(run_id=self.run_id, command="stop", reason=reason, actor_id=a) for a in targets]
