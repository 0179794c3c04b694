"""Watches the learners of active runs and finishes the stop sequence, on one background thread.

- A learner that exits ends its run: `finished` when it exited normally (budget done, or interrupted
  on request), `failed` otherwise, with the tail of its log as the error.
- A `stopping` run first waits for its actors to leave (their liveliness tokens gone, at most
  `stop_drain_s`), re-publishing the stop (or emergency stop) every second for actors that missed it;
  then the learner is interrupted (it checkpoints and exits); after `KILL_AFTER_S` it is killed.
- With an external executor (compose), the learner's liveliness decides: a stopping run whose learner
  left, or a run whose learner left after its budget, is finished.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from steady_api import lifecycle, models
from steady_api.bridge import ZenohBridge
from steady_api.events import EventHub
from steady_api.executor import ExternalExecutor, LocalExecutor
from steady_api.settings import ApiSettings

log = logging.getLogger(__name__)

KILL_AFTER_S = 60.0
START_GRACE_S = 30.0
REPEAT_STOP_S = 1.0
EXTERNAL_GONE_S = 2.0


class Supervisor:
    def __init__(
        self,
        settings: ApiSettings,
        sessions: sessionmaker[Session],
        executor: LocalExecutor | ExternalExecutor,
        bridge: ZenohBridge | None,
        hub: EventHub,
    ) -> None:
        self.settings = settings
        self.sessions = sessions
        self.executor = executor
        self.bridge = bridge
        self.hub = hub
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="supervisor", daemon=True)
        self._signalled: dict[str, float] = {}
        self._repeated: dict[str, float] = {}
        self._learner_gone: dict[str, float] = {}

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _run(self) -> None:
        while not self._stop.wait(self.settings.supervise_every_s):
            try:
                self.tick()
            except Exception:
                log.exception("supervising runs failed")

    def tick(self) -> None:
        with self.sessions() as db:
            runs = db.scalars(select(models.Run).where(models.Run.state.in_(lifecycle.ACTIVE))).all()
            online = dict(
                db.execute(
                    select(models.Worker.run_id, func.count())
                    .where(models.Worker.online.is_(True))
                    .group_by(models.Worker.run_id)
                ).all()
            )
        for run in runs:
            self._check(run, int(online.get(run.id, 0)))

    def _finish(self, run: models.Run, *, failed: bool, detail: str) -> None:
        with self.sessions() as db:
            state = lifecycle.finish(db, run.id, failed=failed, error=detail if failed else None)
        if state is not None:
            log.info("run %s %s: %s", run.id, state, detail.splitlines()[0] if detail else "")
            self.hub.publish("state", run.id, {"state": state, "previous": run.state, "detail": detail})
        for table in (self._signalled, self._repeated, self._learner_gone):
            table.pop(run.id, None)

    def _check(self, run: models.Run, workers_online: int) -> None:
        now = time.monotonic()
        if isinstance(self.executor, LocalExecutor):
            if run.learner_pid is None and run.state == "running":
                age = (models.utcnow() - run.state_changed_at).total_seconds()
                if age < START_GRACE_S:
                    return  # the start request is still spawning the learner
            ended = self.executor.poll(run.id, run.learner_pid, Path(run.run_dir))
            if ended is not None:
                self._finish(run, failed=not ended.ok, detail=ended.detail)
                return
        else:
            self._check_external(run, now)
        if run.state != "stopping":
            return
        command = "estop" if run.estopped else "stop"
        if (
            self.bridge is not None
            and workers_online
            and now - self._repeated.get(run.id, 0.0) >= REPEAT_STOP_S
        ):
            self.bridge.command(run.id, command, run.stop_reason or "stop requested")
            self._repeated[run.id] = now
        signalled = self._signalled.get(run.id)
        if signalled is None:
            waited = (models.utcnow() - run.state_changed_at).total_seconds()
            if workers_online == 0 or waited >= self.settings.stop_drain_s:
                self.executor.stop(run.id, run.learner_pid)
                self._signalled[run.id] = now
        elif now - signalled >= KILL_AFTER_S:
            log.warning(
                "run %s: learner still running %.0f s after the interrupt: killing it", run.id, KILL_AFTER_S
            )
            self.executor.stop(run.id, run.learner_pid, kill=True)
            self._signalled[run.id] = now

    def _check_external(self, run: models.Run, now: float) -> None:
        if run.learner_online:
            self._learner_gone.pop(run.id, None)
            return
        gone = self._learner_gone.setdefault(run.id, now)
        if now - gone < EXTERNAL_GONE_S:
            return
        budget_done = run.last_status_at is not None and run.num_timesteps >= run.total_timesteps
        if run.state == "stopping" or budget_done:
            self._finish(run, failed=False, detail="the learner left")
