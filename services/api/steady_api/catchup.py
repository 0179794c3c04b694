"""Catching up on the episode reports a run's learner recorded while the api was down.

The api records episodes as they arrive over Zenoh; while it is down nobody stores them for it, but
the learner writes every report it accepts to the run folder's `episodes.csv`
(`steady_shared.episode_csv`). From its start, every `EVERY_S`, the api looks at each active run
whose file holds more rows than its table (and more than the api read last time) and queues the
reports into the recorder, after the run's live subscription is declared: a report both received
live and read back is stored once (the recorder looks each one up, `Recorder._recorded_before`), and
the table ends equal to the learner's record. Repeating matters: the learner may write a report the
api missed a little after the api read the file (its main thread writes them between training
chunks), and a report dropped by a full recorder queue is caught up the same way. A caught-up
report's `run_step` is the run's step count when the learner recorded it (every training actor's
latest `steps_total` in the file's order, as the api would have counted on arrival), its
`received_at` the time the api read it back.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from pathlib import Path

from sqlalchemy import func, select
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker
from steady_shared.episode_csv import read_reports
from steady_shared.protocol.codec import encode
from steady_shared.protocol.keys import Keys

from steady_api import models
from steady_api.bridge import Inbound
from steady_api.lifecycle import ACTIVE

log = logging.getLogger(__name__)

EPISODES_FILE = "episodes.csv"
EVERY_S = 5.0
"""How often the active runs' files are looked at."""
PUT_TIMEOUT_S = 60.0
"""How long one caught-up report may wait for room in the recorder's queue."""


def backlog(run_id: str, run_dir: Path, evaluators: set[str], received: float) -> tuple[list[Inbound], int]:
    """The run's recorded episode reports as recorder items, and the number of rows that could not be
    rebuilt (written by an older learner, or damaged). `evaluators`: the run's evaluation actors,
    whose steps are not the run's."""
    keys = Keys(run_id)
    steps: dict[str, int] = {}
    items: list[Inbound] = []
    unreadable = 0
    for line, report in read_reports(run_dir / EPISODES_FILE, run_id):
        if isinstance(report, str):
            unreadable += 1
            log.debug("run %s: %s line %d not caught up: %s", run_id, EPISODES_FILE, line, report)
            continue
        if report.actor_id not in evaluators:
            steps[report.actor_id] = max(steps.get(report.actor_id, 0), report.steps_total)
        items.append(
            Inbound(
                "episode",
                run_id,
                keys.episodes(report.actor_id),
                payload=encode(report),
                received=received,
                run_step=sum(steps.values()),
            )
        )
    return items, unreadable


def _rows(path: Path) -> int:
    try:
        with path.open("rb") as handle:
            return max(0, sum(1 for _ in handle) - 1)
    except OSError:
        return 0


def runs_behind(
    db: Session, run_ids: list[str], read: dict[str, int] | None = None
) -> list[tuple[str, Path, set[str], int]]:
    """(run, folder, evaluation actors, rows) of the runs whose episodes.csv has more rows than the
    table, and than `read` says were queued before."""
    behind = []
    for run_id in run_ids:
        run = db.get(models.Run, run_id)
        if run is None or not run.run_dir:
            continue
        folder = Path(run.run_dir)
        count = select(func.count()).select_from(models.Episode).where(models.Episode.run_id == run_id)
        stored = db.scalar(count) or 0
        rows = _rows(folder / EPISODES_FILE)
        if rows > stored and rows > (read or {}).get(run_id, 0):
            of_run = models.Worker.run_id == run_id
            evaluators = set(
                db.scalars(select(models.Worker.actor_id).where(of_run, models.Worker.role == "eval"))
            )
            behind.append((run_id, folder, evaluators, rows))
    return behind


class CatchUp:
    """The catch-up thread: every `EVERY_S`, the active runs that are behind (see the module docstring)."""

    def __init__(self, sessions: sessionmaker[Session], inbox: queue.Queue[Inbound]) -> None:
        self.sessions = sessions
        self.inbox = inbox
        self.read: dict[str, int] = {}
        """Rows of each run's file queued so far (a file read is not read again until it grows)."""
        self.queued = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="episode-catch-up", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.once()
            except (OSError, queue.Full, SQLAlchemyError) as error:
                log.error("catching up episode reports failed (tried again in %.0f s): %s", EVERY_S, error)
            self._stop.wait(EVERY_S)

    def once(self) -> dict[str, int]:
        """One pass; returns the reports queued per run."""
        with self.sessions() as db:
            active = list(db.scalars(select(models.Run.id).where(models.Run.state.in_(ACTIVE))))
            behind = runs_behind(db, active, self.read)
        queued: dict[str, int] = {}
        for run_id, folder, evaluators, rows in behind:
            items, unreadable = backlog(run_id, folder, evaluators, time.time())
            for item in items:
                if self._stop.is_set():
                    return queued
                self.inbox.put(item, timeout=PUT_TIMEOUT_S)
            self.read[run_id] = rows
            queued[run_id] = len(items)
            self.queued += len(items)
            log.info(
                "run %s: caught up %d episode report(s) from %s (those recorded already are skipped)%s",
                run_id,
                len(items),
                folder / EPISODES_FILE,
                f"; {unreadable} row(s) could not be rebuilt (an older learner's file)" if unreadable else "",
            )
        return queued
