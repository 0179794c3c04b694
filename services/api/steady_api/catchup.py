"""Catching up on the episode reports a run's learner recorded while the api was down.

The api records episodes as they arrive over Zenoh; while it is down nobody stores them for it, but
the learner writes every report it accepts to the run folder's `episodes.csv`
(`steady_shared.episode_csv`). When the api starts it reads that file for every active run whose
file holds more rows than the database and queues the reports into the recorder, after the run's
live subscription is declared: a report both received live and read back is stored once (the
recorder looks each one up, `Recorder._recorded_before`), and the table ends equal to the learner's
record. A caught-up report's `run_step` is the run's step count when the learner recorded it (every
training actor's latest `steps_total` in the file's order, as the api would have counted on arrival),
its `received_at` the time the api read it back.
"""

from __future__ import annotations

import logging
import queue
import threading
from pathlib import Path

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker
from steady_shared.episode_csv import read_reports
from steady_shared.protocol.codec import encode
from steady_shared.protocol.keys import Keys

from steady_api import models
from steady_api.bridge import Inbound

log = logging.getLogger(__name__)

EPISODES_FILE = "episodes.csv"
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


def runs_behind(db: Session, run_ids: list[str]) -> list[tuple[str, Path, set[str]]]:
    """(run, folder, evaluation actors) of the runs whose episodes.csv has more rows than the table."""
    behind = []
    for run_id in run_ids:
        run = db.get(models.Run, run_id)
        if run is None or not run.run_dir:
            continue
        folder = Path(run.run_dir)
        stored = db.scalar(
            select(func.count()).select_from(models.Episode).where(models.Episode.run_id == run_id)
        )
        if _rows(folder / EPISODES_FILE) > (stored or 0):
            evaluators = set(
                db.scalars(
                    select(models.Worker.actor_id).where(
                        models.Worker.run_id == run_id, models.Worker.role == "eval"
                    )
                )
            )
            behind.append((run_id, folder, evaluators))
    return behind


def catch_up(
    sessions: sessionmaker[Session], inbox: queue.Queue[Inbound], run_ids: list[str], now: float
) -> dict[str, int]:
    """Queue the recorded reports of the runs that are behind; returns the reports queued per run."""
    with sessions() as db:
        behind = runs_behind(db, run_ids)
    queued: dict[str, int] = {}
    for run_id, folder, evaluators in behind:
        items, unreadable = backlog(run_id, folder, evaluators, now)
        for item in items:
            inbox.put(item, timeout=PUT_TIMEOUT_S)
        queued[run_id] = len(items)
        log.info(
            "run %s: catching up %d episode report(s) from %s (those recorded already are skipped)%s",
            run_id,
            len(items),
            folder / EPISODES_FILE,
            f"; {unreadable} row(s) could not be rebuilt (an older learner's file)" if unreadable else "",
        )
    return queued


def start_catch_up(
    sessions: sessionmaker[Session], inbox: queue.Queue[Inbound], run_ids: list[str], now: float
) -> threading.Thread:
    """`catch_up` on a thread of its own (a long file must not hold up the api's start)."""

    def work() -> None:
        try:
            catch_up(sessions, inbox, run_ids, now)
        except (OSError, queue.Full) as error:
            log.error("catching up episode reports stopped: %s", error)

    thread = threading.Thread(target=work, name="episode-catch-up", daemon=True)
    thread.start()
    return thread
