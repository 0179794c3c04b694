"""The run's final evaluation (`--final-eval-episodes`): deterministic episodes with the final weights,
run by the actors once the budget is trained on.

When the run is done (budget, or a stop command; never after an estop), the learner picks the
evaluators among the actors alive that speak protocol version 5: the evaluation actors if there are
any, else the training actors, and splits the episodes between them. When the final step is a point
of the run's periodic evaluation and an evaluation actor is alive, that point's evaluation (its
`eval_episodes`) is the final one instead. Each gets an `evaluate` command
at once (so it stops collecting while the learner pays the gradient steps it still owes), repeated
every second, and, once the final weights are published, with their version: the actor installs them
and reports its episodes with `eval_at_step` = their step count. The evaluation is complete when all
its episodes are in, and abandoned when its evaluators are gone or `timeout_s` has passed.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Any

from steady_shared.protocol.messages import Command

log = logging.getLogger(__name__)

REPEAT_S = 1.0
"""The evaluate commands are repeated this often (late subscribers, lost commands)."""


class FinalEvaluation:
    """One run's final evaluation: who runs it, with which weights, and whether it is done."""

    def __init__(self, run_id: str, episodes: int, timeout_s: float) -> None:
        self.run_id = run_id
        self.episodes = episodes
        self.timeout_s = timeout_s
        self.evaluators: dict[str, int] = {}
        """Actor id -> the episodes it runs."""
        self.weights_version = -1
        self.point: int | None = None
        """The final weights' step count: the `eval_at_step` of the evaluation's episodes."""
        self.outcome = ""
        """Why it ended without a result ("" while pending or when complete)."""
        self._planned_at: float | None = None
        self._sent_at = -1e9

    @property
    def planned(self) -> bool:
        return self._planned_at is not None

    def plan(self, eval_actors: list[str], train_actors: list[str], now: float) -> None:
        """Pick the evaluators (once): the evaluation actors if any, else the training actors, at
        most one per episode; the episodes are split as evenly as they go."""
        if self.planned:
            return
        self._planned_at = now
        candidates = sorted(eval_actors) or sorted(train_actors)
        chosen = candidates[: self.episodes]
        if not chosen:
            self.outcome = "no actor alive that runs a final evaluation (protocol version 5)"
            log.warning("final evaluation not run: %s", self.outcome)
            return
        share, extra = divmod(self.episodes, len(chosen))
        self.evaluators = {actor: share + (i < extra) for i, actor in enumerate(chosen)}
        log.info(
            "final evaluation: %d deterministic episodes by %s",
            self.episodes,
            ", ".join(f"{a} ({n})" for a, n in self.evaluators.items()),
        )

    def periodic(self, point: int, now: float) -> None:
        """The run's last periodic evaluation point is its final step (an evaluation actor scores it
        with the final weights): that evaluation is the final one, and no evaluate command goes out."""
        if not self.planned:
            self._planned_at, self.point = now, point
            log.info("final evaluation: the evaluation actors' point at %d steps", point)

    def final_weights(self, version: int, num_timesteps: int) -> None:
        """The final weights are published: the evaluators may start."""
        self.weights_version, self.point = version, num_timesteps

    def pending(self, now: float, completed: Iterable[int], alive: set[str]) -> bool:
        """True while the evaluation is planned and neither complete nor abandoned."""
        if not self.planned or self.outcome or not self.evaluators:
            return False
        if self.point is not None and self.point in set(completed):
            return False
        assert self._planned_at is not None
        if not any(actor in alive for actor in self.evaluators):
            self.outcome = "its evaluators left before it was complete"
        elif now - self._planned_at >= self.timeout_s:
            self.outcome = f"not complete after {self.timeout_s:.0f} s"
        if self.outcome:
            log.warning("final evaluation abandoned: %s", self.outcome)
            return False
        return True

    def commands(self, now: float) -> list[Command]:
        """The evaluate commands due now (every `REPEAT_S`)."""
        if now - self._sent_at < REPEAT_S:
            return []
        self._sent_at = now
        what = (
            "final evaluation" if self.weights_version >= 0 else "final evaluation (training the last steps)"
        )
        return [
            Command(
                run_id=self.run_id,
                command="evaluate",
                reason=what,
                actor_id=actor,
                episodes=episodes,
                weights_version=self.weights_version,
            )
            for actor, episodes in self.evaluators.items()
        ]

    def result(self, completed: dict[int, dict[str, Any]]) -> dict[str, Any]:
        """What summary.json says about it."""
        if self.point is not None and self.point in completed:
            return {**completed[self.point], "weights_version": self.weights_version, "complete": True}
        return {
            "complete": False,
            "episodes_asked": self.episodes,
            "why": self.outcome or ("not run" if not self.planned else "the run ended first"),
        }
