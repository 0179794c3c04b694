"""Writes what the Zenoh bridge received into the database, on one thread, in batches.

Each pass takes up to `BATCH` queued messages, decodes and validates them (`steady_shared.protocol.codec`),
writes them in one transaction and then publishes the matching events. Records:

- episode reports: one `episodes` row each, plus the worker's latest steps, episodes, continuity cost
  and noise counters. `run_step` is the sum of every training worker's latest `steps_total`: the run's
  env steps as known when the report arrived (the x axis of the learning curves). An evaluation actor
  (role eval) adds no steps and has no noise stream; its worker row counts its evaluation episodes;
- learner status: the run's counters, plus one metric point per metric and counter (but the
  per-worker `worker/...` counters) at the status's `num_timesteps`, and derived
  `learner/steps_per_s`, `learner/updates_per_s`;
- weights: the run's weights version, and `policy/std` (the mean of the gSDE std, as SB3 logs
  `train/std`; for a PPO/A2C Gaussian policy the mean of exp(log_std)) when the policy learns one;
- liveliness: workers and learner online/offline (a worker first seen this way gets the next slot).
  The learner's token decides: a status that arrives after the token was withdrawn (the learner
  sends its last one on the way out) updates the counters but does not mark it online again.

Non-finite metric values (a diverging loss) are not stored: JSON has no NaN. A metric or counter
whose name holds a NUL (the codec allows any 1 to 256 characters; PostgreSQL's text types refuse NUL)
stays in the run's counters and metrics but gets no series (logged, rate-limited).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import func, insert, select
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker
from steady_shared.protocol.codec import ProtocolError, decode
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import EpisodeReport, LearnerStatus, PolicyWeights
from steady_shared.ratelog import RateLimitedLog

from steady_api import models
from steady_api.bridge import Inbound, ZenohBridge
from steady_api.events import EventHub
from steady_api.noise import policy_std
from steady_api.telemetry import Telemetry

log = logging.getLogger(__name__)

BATCH = 500
Event = tuple[str, str, dict[str, Any]]
"""(type, run id, data) of an event the recorder publishes once its transaction committed."""
HEALTH = "health/"
"""Learner counters of training health (`health/critic_loss_explosions`): each rise is a `health` event."""
PER_WORKER = "worker/"
"""Counters of one worker (`worker/{actor_id}/...`, PPO/A2C): kept with the run's counters (the workers
listing reads them) but not stored as series, which would be up to 3 x 256 points a second."""
EPISODE_EXTRAS = (
    "mean_abs_action_diff",
    "reward_primary",
    "reward_penalty",
    "noise_seed",
    "noise_resamples",
    "weights_timesteps",
    "eval_at_step",
    "cut",
    "intervened_steps",
)


def _when(timestamp: float) -> datetime:
    return datetime.fromtimestamp(timestamp, UTC)


class Recorder:
    def __init__(
        self,
        bridge: ZenohBridge,
        sessions: sessionmaker[Session],
        hub: EventHub,
        telemetry: Telemetry,
    ) -> None:
        self.bridge = bridge
        self.sessions = sessions
        self.hub = hub
        self.telemetry = telemetry
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._bad = RateLimitedLog(log)
        self._steps: dict[str, dict[str, int]] = {}
        """run -> actor -> latest steps_total (cache of the workers table)."""
        self._last_status: dict[str, tuple[float, int, int]] = {}
        """run -> (time, num_timesteps, n_updates) of the previous status."""
        self._learner_left: set[str] = set()
        """Runs whose learner withdrew its liveliness token last: a status arriving after that (the
        learner's final one is sent on its way out) does not make it online again; the token does."""
        self._idle = threading.Event()
        self._batch_workers: dict[str, dict[str, models.Worker]] = {}
        self._batch_runs: dict[str, models.Run | None] = {}
        self._batch_points: list[dict[str, Any]] = []
        """Metric points of the current transaction, inserted in one executemany."""
        self._batch_episodes: set[tuple[object, ...]] = set()
        """Episode reports of the current transaction (`_recorded_before`)."""
        self.recorded = 0
        self.duplicates = 0
        """Episode reports not stored because they were already (caught up and received live)."""

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def forget(self, run_id: str) -> None:
        self._steps.pop(run_id, None)
        self._last_status.pop(run_id, None)
        self._learner_left.discard(run_id)

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until the queue is drained (for tests and benchmarks)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.bridge.inbox.empty() and self._idle.is_set():
                return True
            time.sleep(0.01)
        return False

    # -- loop --------------------------------------------------------------------------------
    def _run(self) -> None:
        inbox = self.bridge.inbox
        while not self._stop.is_set():
            self._idle.set()
            try:
                first = inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            self._idle.clear()
            items = [first]
            while len(items) < BATCH:
                try:
                    items.append(inbox.get_nowait())
                except queue.Empty:
                    break
            self.telemetry.recorder_queue.set(inbox.qsize())
            try:
                self._record(items)
            except Exception:
                log.exception("recording %d message(s) failed; they are lost", len(items))

    def _record(self, items: list[Inbound]) -> None:
        """Write a batch in one transaction; if the database refuses it (say a worker row created
        concurrently by a registration), write the items one by one so only the bad one is lost."""
        try:
            events = self._write(items)
        except SQLAlchemyError:
            self._steps.clear()  # the cache may hold values of the rolled-back transaction
            events = []
            for item in items:
                try:
                    events += self._write([item])
                except SQLAlchemyError as error:
                    self._steps.clear()
                    self.telemetry.bridge_rejected.labels("database").inc()
                    self._bad.warning("database", f"run {item.run_id}: {item.kind} not recorded: {error}")
        self.recorded += len(items)
        for type_, run_id, data in events:
            self.hub.publish(type_, run_id, data)

    def _write(self, items: list[Inbound]) -> list[tuple[str, str, dict[str, Any]]]:
        """One transaction; counters and warnings only once it committed (a retried batch must not
        count its refusals twice)."""
        events: list[tuple[str, str, dict[str, Any]]] = []
        recorded: dict[str, int] = {}
        refused: list[tuple[str, str, str]] = []
        self._batch_workers = {}
        self._batch_runs = {}
        self._batch_points = []
        self._batch_episodes = set()
        with self.sessions() as db, db.no_autoflush:
            for item in items:
                handler = self._HANDLERS[item.kind]
                try:
                    result = handler(self, db, item)
                except ProtocolError as error:
                    refused.append(
                        (
                            error.kind,
                            f"{item.kind}:{error.kind}",
                            f"run {item.run_id}: {item.kind} refused: {error}",
                        )
                    )
                    continue
                except ValueError as error:
                    refused.append(
                        (
                            "key_mismatch",
                            f"{item.kind}:key",
                            f"run {item.run_id}: {item.kind} refused: {error}",
                        )
                    )
                    continue
                if isinstance(result, list):
                    events.extend(result)
                elif result is not None:
                    events.append(result)
                recorded[item.kind] = recorded.get(item.kind, 0) + 1
            if self._batch_points:
                db.flush()
                db.execute(insert(models.MetricPoint), self._batch_points)
            db.commit()
        for kind, count in recorded.items():
            self.telemetry.bridge_recorded.labels(kind).inc(count)
        for kind, log_kind, message in refused:
            self.telemetry.bridge_rejected.labels(kind).inc()
            self._bad.warning(log_kind, message)
        return events

    def _run_row(self, db: Session, run_id: str) -> models.Run | None:
        """The run, read once per transaction (held here: the session's identity map is weak)."""
        if run_id not in self._batch_runs:
            self._batch_runs[run_id] = db.get(models.Run, run_id)
        return self._batch_runs[run_id]

    def _workers_of(self, db: Session, run_id: str) -> dict[str, models.Worker]:
        """The run's workers by actor id, read once per transaction."""
        workers = self._batch_workers.get(run_id)
        if workers is None:
            rows = db.scalars(select(models.Worker).where(models.Worker.run_id == run_id))
            workers = self._batch_workers[run_id] = {w.actor_id: w for w in rows}
        return workers

    def _worker(self, db: Session, run_id: str, actor_id: str, *, noise_seed: int = 0) -> models.Worker:
        workers = self._workers_of(db, run_id)
        worker = workers.get(actor_id)
        if worker is None:  # an actor started by hand, not registered through the api
            slot = db.scalar(select(func.max(models.Worker.slot)).where(models.Worker.run_id == run_id))
            worker = models.Worker(
                run_id=run_id,
                actor_id=actor_id,
                slot=0 if slot is None else slot + 1,
                role="train",
                noise_seed=noise_seed,
                registered=False,
                noise_resamples=0,
                reseeds=0,
                online=False,
                steps=0,
                episodes=0,
            )
            db.add(worker)
            db.flush()
            workers[actor_id] = worker
        return worker

    def _run_steps(self, db: Session, run_id: str) -> dict[str, int]:
        steps = self._steps.get(run_id)
        if steps is None:
            rows = db.execute(
                select(models.Worker.actor_id, models.Worker.steps).where(
                    models.Worker.run_id == run_id, models.Worker.role != "eval"
                )
            )
            steps = self._steps[run_id] = {actor: int(n) for actor, n in rows}
        return steps

    # -- handlers ----------------------------------------------------------------------------
    def _episode(self, db: Session, item: Inbound) -> tuple[str, str, dict[str, Any]] | None:
        assert item.payload is not None
        report = decode(item.payload, expect=EpisodeReport)
        actor_id = Keys(item.run_id).actor_from_key(item.key)
        if report.run_id != item.run_id or report.actor_id != actor_id:
            raise ValueError(f"report names run {report.run_id} actor {report.actor_id} on key {item.key}")
        if self._run_row(db, item.run_id) is None:
            return None
        if self._recorded_before(db, item.run_id, report):
            self.duplicates += 1
            return None
        extras = {name: getattr(report, name, None) for name in EPISODE_EXTRAS}
        worker = self._worker(db, item.run_id, actor_id, noise_seed=int(extras["noise_seed"] or 0))
        evaluator = worker.role == "eval"
        steps = self._run_steps(db, item.run_id)
        if not evaluator:
            steps[actor_id] = max(steps.get(actor_id, 0), report.steps_total)
        run_step = sum(steps.values()) if item.run_step is None else item.run_step
        when = _when(item.received)
        worker.steps = max(worker.steps, report.steps_total)
        worker.last_seen = when
        worker.online = True
        if evaluator:
            worker.episodes += 1
            worker.continuity_cost = report.continuity_cost
            worker.last_return = report.episode_return
        elif extras["noise_seed"] is not None and extras["noise_resamples"] is not None:
            # the report is the record of the actor's stream: seed and draws since it, together
            worker.noise_seed = int(extras["noise_seed"])
            worker.noise_resamples = int(extras["noise_resamples"])
        if not report.deterministic and not evaluator:
            worker.episodes += 1
            worker.continuity_cost = report.continuity_cost
            worker.last_return = report.episode_return
        db.add(
            models.Episode(
                run_id=item.run_id,
                actor_id=actor_id,
                seq=report.seq,
                episode=report.episode,
                policy_version=report.policy_version,
                steps_total=report.steps_total,
                run_step=run_step,
                length=report.length,
                episode_return=report.episode_return,
                continuity_cost=report.continuity_cost,
                deterministic=report.deterministic,
                achieved_hz=report.achieved_hz,
                jitter_p99_ms=report.jitter_p99_ms,
                dropped_batches=report.dropped_batches,
                received_at=when,
                **extras,
            )
        )
        data = {
            "actor_id": actor_id,
            "slot": worker.slot,
            "run_step": run_step,
            "episode": report.episode,
            "length": report.length,
            "episode_return": report.episode_return,
            "continuity_cost": report.continuity_cost,
            "deterministic": report.deterministic,
            "policy_version": report.policy_version,
            "cut": report.cut,
            "intervened_steps": report.intervened_steps,
        }
        return ("episode", item.run_id, data)

    def _recorded_before(self, db: Session, run_id: str, report: EpisodeReport) -> bool:
        """This report is stored already (received live and caught up from episodes.csv): the same
        actor, seq, episode, step count, kind and return (an actor restarted without its spool counts
        seq and episode from 0 again, so seq alone does not tell)."""
        identity = (run_id, report.actor_id, report.seq, report.episode, report.steps_total)
        key = (*identity, report.deterministic, report.episode_return)
        if key in self._batch_episodes:
            return True
        self._batch_episodes.add(key)
        rows = db.execute(
            select(models.Episode.deterministic, models.Episode.episode_return).where(
                models.Episode.run_id == run_id,
                models.Episode.actor_id == report.actor_id,
                models.Episode.seq == report.seq,
                models.Episode.episode == report.episode,
                models.Episode.steps_total == report.steps_total,
            )
        )
        return any(d == report.deterministic and r == report.episode_return for d, r in rows)

    def _status(self, db: Session, item: Inbound) -> list[tuple[str, str, dict[str, Any]]] | None:
        assert item.payload is not None
        status = decode(item.payload, expect=LearnerStatus)
        if status.run_id != item.run_id:
            raise ValueError(f"status names run {status.run_id} on key {item.key}")
        run = self._run_row(db, item.run_id)
        if run is None:
            return None
        finite = {k: float(v) for k, v in status.metrics.items() if math.isfinite(v)}
        run.num_timesteps = status.num_timesteps
        run.n_updates = status.n_updates
        run.weights_version = max(run.weights_version, status.weights_version)
        run.episodes = status.episodes
        before = dict(run.counters or {})
        run.counters = dict(status.counters)
        run.status_metrics = finite
        run.last_status_at = _when(item.received)
        run.total_timesteps = status.total_timesteps  # the learner's own budget (compose: its config)
        if item.run_id not in self._learner_left:
            run.learner_online = True
        step = status.num_timesteps
        points = dict(finite)
        points.update({k: float(v) for k, v in status.counters.items() if not k.startswith(PER_WORKER)})
        for name in [n for n in points if "\x00" in n]:
            del points[name]
            self._bad.warning(
                "series_name", f"run {item.run_id}: {name[:80]!r} gets no series (a NUL in its name)"
            )
        previous = self._last_status.get(item.run_id)
        if previous is not None and item.received > previous[0] and step >= previous[1]:
            elapsed = item.received - previous[0]
            points["learner/steps_per_s"] = (step - previous[1]) / elapsed
            points["learner/updates_per_s"] = max(0, status.n_updates - previous[2]) / elapsed
        self._last_status[item.run_id] = (item.received, step, status.n_updates)
        when = _when(item.received)
        self._batch_points.extend(
            {"run_id": item.run_id, "name": name, "step": step, "value": value, "recorded_at": when}
            for name, value in points.items()
        )
        data = {
            "num_timesteps": status.num_timesteps,
            "total_timesteps": status.total_timesteps,
            "n_updates": status.n_updates,
            "weights_version": status.weights_version,
            "episodes": status.episodes,
            "metrics": finite,
            "counters": dict(status.counters),
        }
        events = [("status", item.run_id, data)]
        for name, value in sorted(status.counters.items()):
            if name.startswith(HEALTH) and value > int(before.get(name, 0)):
                health = {"counter": name, "value": value, "previous": int(before.get(name, 0)), "step": step}
                events.append(("health", item.run_id, health))
                log.warning("run %s: %s rose to %d at step %d", item.run_id, name, value, step)
        return events

    def _weights(self, db: Session, item: Inbound) -> tuple[str, str, dict[str, Any]] | None:
        payload = self.bridge.cached_weights(item.run_id)
        if payload is None:
            return None
        weights = decode(payload, expect=PolicyWeights)
        run = self._run_row(db, item.run_id)
        if run is None or weights.run_id != item.run_id:
            return None
        run.weights_version = max(run.weights_version, weights.version)
        algorithm = run.spec.get("algorithm", "sac") if isinstance(run.spec, dict) else "sac"
        std = policy_std(weights, str(algorithm))
        if std is not None:
            self._batch_points.append(
                {
                    "run_id": item.run_id,
                    "name": "policy/std",
                    "step": weights.num_timesteps,
                    "value": std,
                    "recorded_at": _when(item.received),
                }
            )
        return None

    def _actor_alive(self, db: Session, item: Inbound) -> tuple[str, str, dict[str, Any]] | None:
        actor_id = Keys(item.run_id).actor_from_alive_key(item.key)
        if self._run_row(db, item.run_id) is None:
            return None
        worker = self._worker(db, item.run_id, actor_id)
        worker.online = bool(item.alive)
        worker.last_seen = _when(item.received)
        return ("worker", item.run_id, {"actor_id": actor_id, "slot": worker.slot, "online": worker.online})

    def _learner_alive(self, db: Session, item: Inbound) -> tuple[str, str, dict[str, Any]] | None:
        run = self._run_row(db, item.run_id)
        if run is None:
            return None
        run.learner_online = bool(item.alive)
        if run.learner_online:
            self._learner_left.discard(item.run_id)
        else:
            self._learner_left.add(item.run_id)
        return ("learner", item.run_id, {"online": run.learner_online})

    _HANDLERS: ClassVar[dict[str, Callable[[Recorder, Session, Inbound], Event | list[Event] | None]]] = {
        "episode": _episode,
        "status": _status,
        "weights": _weights,
        "actor_alive": _actor_alive,
        "learner_alive": _learner_alive,
    }
