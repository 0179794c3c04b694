"""The learner process: admits actors, hands their stored transitions to the run's algorithm (SAC's
replay buffer, PPO/A2C's rollout collector; see `algorithm`), which trains with SB3's own `train()`;
publishes weights versions and checkpoints.

Threads:
  - Zenoh's callback threads only enqueue (queries) or fill bounded FIFO channels (samples).
  - The inbox thread (`inbox.Inbox`) answers queries (hello, latest weights), decodes and validates
    every payload (`Ingest`), writes in-sequence batches to the write-ahead log (`wal`), acknowledges
    them, and hands stored batches to the main thread through a bounded queue.
  - The main thread owns the algorithm and its SB3 model: it gives it batches, lets it train in
    bounded pieces, publishes weights when it says they are due, logs and checkpoints.
A full queue stops the inbox taking from Zenoh; a full FIFO channel blocks Zenoh's delivery, which with
CongestionControl.BLOCK pushes back to the actors' sender threads: a slow learner slows the senders,
never the actors' control loops. A restarted learner loads its checkpoint and replays the write-ahead
log after it, so everything it acknowledged is given to the algorithm again.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import replace
from pathlib import Path

import torch
import zenoh
from stable_baselines3.common.base_class import BaseAlgorithm
from steady_shared.exploration.strategies import Exploration
from steady_shared.policy_file import SUFFIX as POLICY_SUFFIX
from steady_shared.policy_file import PolicyFile
from steady_shared.protocol.codec import INT64_MAX, ProtocolError, decode, encode
from steady_shared.protocol.freshness import CommandFreshness, CommandIssuer
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import (
    CREDIT_VERSION,
    FRESH_COMMANDS_VERSION,
    INTERVENTION_VERSION,
    Command,
    EpisodeReport,
    HelloReply,
    LearnerStatus,
    PolicyWeights,
)
from steady_shared.zenoh.qos import command_qos
from steady_shared.zenoh.session import close_session, open_session

from steady_learner import checkpoint
from steady_learner.algorithm import Algorithm
from steady_learner.common import torch_preload
from steady_learner.credit import CreditGrants
from steady_learner.final_eval import FinalEvaluation
from steady_learner.intake.bounds import ValueBounds
from steady_learner.intake.handover import Handover
from steady_learner.intake.inbox import Inbox
from steady_learner.intake.ingest import Admission, Ingest
from steady_learner.intake.run_bounds import RunBounds
from steady_learner.intake.spill import Spill
from steady_learner.intake.wal import WriteAheadLog
from steady_learner.presence import ActorPresence
from steady_learner.publish import WeightsPublisher
from steady_learner.records import EpisodeRecords
from steady_learner.reporting import EpisodeStats
from steady_learner.run_control import RunControl
from steady_learner.settings import LearnerSettings
from steady_learner.summary import LearnerSummary

__all__ = ["Learner", "LearnerSummary"]

log = logging.getLogger(__name__)

STATUS_EVERY_S = 1.0
ZENOH_MESSAGE_SLACK = 64 * 1024
"""Zenoh's own receive limit is this much above max_message_bytes, so that a message just over the
learner's limit still arrives and is refused with a counter (Zenoh drops larger ones silently)."""
REPORTS_QUEUE = 1024


class Learner:
    """One run's learner. `run()` blocks until the budget is done or `stop()` is called."""

    def __init__(self, settings: LearnerSettings, algorithm: Algorithm, exploration: Exploration) -> None:
        if algorithm.name != settings.algorithm:
            raise ValueError(
                f"settings ask for {settings.algorithm!r} but the algorithm is {algorithm.name!r}"
            )
        self.settings = settings
        self.algorithm = algorithm
        self.exploration = exploration
        self.keys = Keys(settings.run_id)
        self.ingest = Ingest(
            settings.run_id,
            max_message_bytes=settings.max_message_bytes,
            exploration=exploration.name,
            bounds=ValueBounds(
                settings.max_abs_observation,
                settings.max_abs_reward,
                max_abs_action=None if algorithm.actions_in_space else settings.max_abs_action,
            ),
            max_actors=settings.max_actors,
            refusal=algorithm.refusal,
            spaces=settings.spaces,
            run_bounds=RunBounds(
                observation_slack=settings.observation_slack, reward_scale_factor=settings.reward_scale_factor
            ),
        )
        algorithm.count = self.ingest.count
        self.presence = ActorPresence(self.keys, settings.drain_timeout_s)
        self.issuer = CommandIssuer("learner")
        """Stamps the learner's own commands (stop, evaluate)."""
        self.freshness = CommandFreshness()
        """Refuses replayed or stale commands (the api's, and the learner's own echo)."""
        self.control = RunControl(
            settings.run_id,
            eval_every_steps=settings.eval_every_steps,
            final_eval_timeout_s=settings.final_eval_timeout_s,
        )
        self.final_eval = (
            FinalEvaluation(settings.run_id, settings.final_eval_episodes, settings.final_eval_timeout_s)
            if settings.final_eval_episodes
            else None
        )
        self.handover = Handover(self.ingest, settings.inbox_queue_batches)
        self._published = checkpoint.PublishedVersion(settings.checkpoint_dir)
        self._wal: WriteAheadLog | None = None
        self.stats: EpisodeStats | None = None
        self._final_published = False
        self.state = checkpoint.LearnerState(hyperparams=algorithm.hyperparams(), algorithm=algorithm.name)
        self._stop = threading.Event()
        self._reports: queue.Queue[EpisodeReport] = queue.Queue(maxsize=REPORTS_QUEUE)
        self._publisher: WeightsPublisher | None = None
        self._last_checkpoint_steps = 0
        self._status_seq = 0
        self._failure = ""
        """Why the learner is ending abnormally ("" while it is not)."""

    @property
    def model(self) -> BaseAlgorithm | None:
        """The algorithm's SB3 model (None until built or restored)."""
        return self.algorithm.model

    def stop(self) -> None:
        """Ask `run()` to finish: it saves a checkpoint and closes the session."""
        self._stop.set()

    # -- lifecycle -------------------------------------------------------------------------------
    def run(self) -> LearnerSummary:
        settings = self.settings
        if settings.torch_threads:
            torch.set_num_threads(settings.torch_threads)
        settings.run_dir.mkdir(parents=True, exist_ok=True)
        self.stats = EpisodeStats(EpisodeRecords(settings.run_dir, settings.eval_episodes))
        started = time.monotonic()
        self._recover()
        session = open_session(
            replace(settings.zenoh, max_message_bytes=settings.max_message_bytes + ZENOH_MESSAGE_SLACK)
        )
        try:
            return self._serve(session, started)
        finally:
            close_session(session)
            self._published.close()
            if self._wal is not None:
                self._wal.close()

    def _serve(self, session: zenoh.Session, started: float) -> LearnerSummary:
        keys = self.keys
        weights_pub = session.declare_publisher(
            keys.weights(), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._commands = session.declare_publisher(keys.commands(), **command_qos("stop"))  # stop, evaluate
        # status is "latest wins" monitoring: DROP, so a slow monitor never holds up training
        self._status = session.declare_publisher(
            keys.learner_status(), congestion_control=zenoh.CongestionControl.DROP
        )
        self._publisher = WeightsPublisher(
            self.settings.run_id, weights_pub, last_version=self.state.weights_version
        )
        capacity = self.settings.channel_capacity
        if self._wal is not None:
            self.handover.spill = Spill(self._wal, max_batches=self.settings.max_spilled_batches)
        transitions = session.declare_subscriber(keys.transitions_any(), zenoh.handlers.FifoChannel(capacity))
        reports = session.declare_subscriber(keys.episodes_any(), zenoh.handlers.FifoChannel(capacity))
        commands = session.declare_subscriber(keys.commands(), zenoh.handlers.FifoChannel(64))
        self.credit = (
            CreditGrants(keys, lambda key, payload: session.put(key, payload))
            if self.algorithm.grants_credit
            else None
        )
        self.inbox = Inbox(
            ingest=self.ingest,
            wal=self._wal,
            keys=keys,
            hello_reply=self._hello_reply,
            latest_weights=lambda: self._publisher.latest if self._publisher is not None else None,
            put_ack=lambda key, payload: session.put(key, payload),
            on_command=self._on_command,
            accepted=self.handover.queue,
            reports=self._reports,
            max_pending_queries=self.settings.max_pending_queries,
            stop=self._stop,
            spill=self.handover.spill,
        )
        self.inbox.seed_marks(
            {a: (int(s["incarnation"]), int(s["next_seq"])) for a, s in self.ingest.sequence_state().items()}
        )
        hello = session.declare_queryable(keys.hello(), self.inbox.query_handler("hello"))  # older actors
        hello_own = session.declare_queryable(keys.hello_any(), self.inbox.query_handler("hello"))
        latest = session.declare_queryable(keys.weights_latest(), self.inbox.query_handler("weights"))
        alive = session.liveliness().declare_subscriber(
            keys.actors_alive_any(), self.presence.on_liveliness, history=True
        )
        inbox = threading.Thread(
            target=self.inbox.run, args=(transitions, reports, commands), name="inbox", daemon=True
        )
        inbox.start()
        if self.algorithm.model is not None:
            self._publish()
        token = session.liveliness().declare_token(keys.learner_alive())
        log.info(
            "learner for run %s ready (%s, mode %s, exploration %s%s)",
            self.settings.run_id,
            self.algorithm.name,
            self.settings.train_mode,
            self.exploration.name,
            f", at most {self.settings.max_lead_steps} steps per actor ahead of training"
            if self.credit is not None and self.settings.max_lead_steps
            else "",
        )
        try:
            self._main_loop()
        except Exception as error:  # whatever went wrong, checkpoint and summary are still written
            self._failure = f"main loop: {type(error).__name__}: {error}"
            log.exception("the learner's main loop failed; writing checkpoint and summary before exiting")
        finally:
            self._stop.set()
            inbox.join(timeout=5)
            token.undeclare()
            for entity in (hello, hello_own, latest, transitions, reports, commands, alive):
                entity.undeclare()
            summary = self._finish(started)
        return summary

    def _main_loop(self) -> None:
        last_log = last_status = time.monotonic()
        idle = False
        algorithm = self.algorithm
        if algorithm.model is None and self.ingest.observation_space is None:
            torch_preload.preload()  # what the build would import, while no actor has said hello
        while not self._stop.is_set():
            if algorithm.model is None:
                if self.ingest.observation_space is None:
                    self._stop.wait(0.01)
                    continue
                self._build()
            marks = self.inbox.handed_marks() if self.credit is not None else {}  # before the drain
            ingested = self._drain(wait_s=0.005 if idle else 0.0)
            trained = not self.control.paused and algorithm.train(time.monotonic())
            self.state.num_timesteps = algorithm.num_timesteps
            idle = not ingested and not trained
            now = time.monotonic()
            self._maybe_publish(now)
            if self.credit is not None:
                if not self.handover.pending() and algorithm.caught_up():
                    self.credit.grant(marks, now)
                self.credit.repeat(self.presence.alive(), now)
            if self._checkpoint_due():
                self._checkpoint()
            if now - last_status >= STATUS_EVERY_S:
                self._send_status()
                last_status = now
            if now - last_log >= self.settings.log_every_s:
                self._log_progress()
                last_log = now
            if self.control.done(algorithm.budget_reached(), now):
                evaluating = self._final_eval_pending(now)
                self._send_stops(now, evaluating)
                if (
                    not algorithm.work_left()
                    and self.settings.exit_when_done
                    and not evaluating
                    and self.presence.gone(now)
                ):
                    reason = self.control.reason(algorithm.total_timesteps)
                    log.info("done at %d steps: %s", self.state.num_timesteps, reason)
                    break

    def _finish(self, started: float) -> LearnerSummary:
        path: Path | None = None
        if self.algorithm.model is not None:

            def drain() -> None:
                # batches accepted but not yet given to the algorithm (an interrupt, or the last grace
                # period) go in too: nothing accepted is lost from the checkpoint; so do the episode
                # reports that came in after the main loop's last pass
                self._drain(wait_s=0.0)
                while self.handover.pending():
                    self._drain(wait_s=0.0)

            def publish() -> None:
                if self._publisher is not None:
                    self._publish()

            def save() -> None:
                nonlocal path
                path = self._checkpoint()

            # each step runs even if one before it failed: the checkpoint and summary always get written
            for what, step in (
                ("drain", drain),
                ("publish", publish),
                ("status", self._send_status),
                ("checkpoint", save),
                ("log", self._log_progress),
            ):
                try:
                    step()
                except Exception as error:
                    log.exception("finishing: %s failed", what)
                    failed = f"{what} on the way out: {type(error).__name__}: {error}"
                    self._failure = f"{self._failure}; {failed}" if self._failure else failed
        records = self.stats.records if self.stats is not None else None
        summary = LearnerSummary(
            run_id=self.settings.run_id,
            num_timesteps=self.state.num_timesteps,
            n_updates=self._n_updates(),
            weights_version=self.state.weights_version,
            episodes=self.state.episodes,
            checkpoint=str(path) if path else None,
            counters=self.ingest.counter_values(),
            actors=self.ingest.sequence_state(),
            metrics=self._metrics(),
            wall_s=time.monotonic() - started,
            exploration={"name": self.exploration.name, "params": self.exploration.params},
            smoothness=records.smoothness() if records is not None else {},
            evaluations=[records.completed[k] for k in sorted(records.completed)]
            if records is not None
            else [],
            failure=self._failure,
            algorithm=self.algorithm.name,
            final_evaluation=self.final_eval.result(records.completed)
            if self.final_eval is not None and records is not None
            else None,
        )
        if self._failure:
            log.error("learner ended abnormally: %s", self._failure)
        summary.write(self.settings.run_dir)
        return summary

    # -- model -----------------------------------------------------------------------------------
    def _build(self) -> None:
        assert self.ingest.observation_space is not None and self.ingest.action_space is not None
        self.algorithm.build(self.ingest.observation_space, self.ingest.action_space)
        if self._publisher is not None:  # not while replaying the write-ahead log before serving
            self._publish()

    def _recover(self) -> None:
        """Resume from the checkpoint (if any) and replay the write-ahead log after it; a fresh run
        (`resume` off) discards an old log. Weights versions continue above the last one published,
        with or without a checkpoint."""
        directory = self.settings.checkpoint_dir
        resume = self.settings.resume
        if resume and checkpoint.exists(directory):
            self._restore()
        if resume:
            self.state.weights_version = max(self.state.weights_version, checkpoint.last_published(directory))
        self._wal = WriteAheadLog(directory / checkpoint.WAL, fsync=self.settings.wal_fsync)
        if resume:
            self._replay()
        else:
            # a fresh run: an old log or checkpoint state must never be mixed with this run's
            self._wal.delete_before(1 << 62)
            (directory / checkpoint.STATE).unlink(missing_ok=True)
        self.ingest.journal = self._wal

    def _replay(self) -> None:
        """Give every write-ahead log record after the checkpoint back through ingest to the algorithm."""
        assert self._wal is not None
        drained, counted = self.state.wal_drained, self.state.wal_counted
        records = stored = 0
        for position, kind, body in self._wal.records(after=drained):
            try:
                batch = self.ingest.replay(kind, body, position=position, counted=position <= counted)
            except ValueError as error:  # ProtocolError included: a record this version cannot read
                log.warning("write-ahead log record at %d skipped: %s", position, error)
                continue
            records += 1
            if self.algorithm.model is None and self.ingest.observation_space is not None:
                self._build()
            if batch is not None:
                if self.handover.queue.full():
                    self._drain(wait_s=0.0)
                self.handover.queue.put_nowait((batch, position))
                stored += 1
        while self.algorithm.model is not None and not self.handover.queue.empty():
            self._drain(wait_s=0.0)
        if records:
            log.info(
                "replayed %d write-ahead log records after the checkpoint: %d batches back, now %d steps",
                records,
                stored,
                self.state.num_timesteps,
            )

    def _restore(self) -> None:
        directory = self.settings.checkpoint_dir
        state = checkpoint.load_state(directory)
        if state.algorithm != self.algorithm.name:
            raise ValueError(
                f"the checkpoint in {directory} is of a {state.algorithm} run, not {self.algorithm.name}: "
                "resume it with the same --algo, or start afresh with --no-resume"
            )
        self.state = state
        self.state.weights_version = max(self.state.weights_version, checkpoint.last_published(directory))
        obs_space, act_space = self.algorithm.saved_spaces(directory)
        self.ingest.fix_spaces(obs_space, act_space)
        self.ingest.restore(
            self.state.sequences, self.state.counters, self.state.wal_counted, self.state.bounds
        )
        self.handover.drained_position = self.state.wal_drained
        self.algorithm.restore(
            directory, obs_space, act_space, self.state.algorithm_state, self.state.num_timesteps
        )
        log.info(
            "resumed run %s at %d steps, %d gradient steps, weights version %d",
            self.settings.run_id,
            self.state.num_timesteps,
            self._n_updates(),
            self.state.weights_version,
        )

    # -- data ------------------------------------------------------------------------------------
    def _hello_reply(self, admission: Admission) -> HelloReply:
        """The reply to a hello (run on the inbox thread); a version-3 hello gets its incarnation
        echoed and the next batch number expected from it (a version-2 one gets a version-2 reply). A
        refusal leaves the version-4 fields at their defaults, so that an actor of any version reads it."""
        hello = admission.hello
        v3 = hello is not None and hello.incarnation > 0
        fields = self.algorithm.hello_fields()
        if admission.reason:
            fields.pop("algorithm", None)
            fields.pop("rollout_steps", None)
        elif hello is not None and hello.protocol >= CREDIT_VERSION and self.algorithm.grants_credit:
            fields["grants_credit"] = True  # only to an actor that reads version 5
            fields["max_lead_steps"] = self.settings.max_lead_steps
        if not admission.reason and hello is not None and hello.protocol >= FRESH_COMMANDS_VERSION:
            fields["fresh_commands"] = True  # this run's commands are stamped: refuse unstamped ones
        if not admission.reason and hello is not None and hello.protocol >= INTERVENTION_VERSION:
            fields["takes_interventions"] = True  # intervened steps are stored as such
        return HelloReply(
            run_id=self.settings.run_id,
            actor_id=hello.actor_id if hello is not None else "unknown",
            accepted=not admission.reason,
            reason=admission.reason,
            weights_version=self.state.weights_version,
            exploration=self.exploration.name,
            exploration_params=dict(self.exploration.params),
            eval_every_steps=self.settings.eval_every_steps,
            eval_episodes=self.settings.eval_episodes,
            incarnation=hello.incarnation if v3 and hello is not None else 0,
            acked_seq=admission.acked_seq if v3 else 0,
            **fields,
        )

    def _drain(self, *, wait_s: float, max_batches: int = 256) -> int:
        """Give accepted batches to the algorithm (waiting up to `wait_s` for the first one) and record
        the episode reports that came in; return how many transitions it took."""
        algorithm = self.algorithm
        assert algorithm.model is not None
        added = 0
        for index in range(max_batches):
            item = self.handover.next(wait_s if index == 0 else 0.0)
            if item is None:
                break
            batch, position = item
            added += algorithm.add(batch, position)
        self.state.num_timesteps = algorithm.num_timesteps
        while True:
            try:
                report = self._reports.get_nowait()
            except queue.Empty:
                break
            self._record_report(report)
        return added

    def _record_report(self, report: EpisodeReport) -> None:
        model = self.algorithm.model
        assert model is not None and self.stats is not None
        if self.stats.add(report, model):
            self.state.episodes += 1
            model._episode_num = self.state.episodes

    # -- publishing and checkpoints --------------------------------------------------------------
    def _maybe_publish(self, now: float) -> None:
        if self.control.done(self.algorithm.budget_reached(), now):
            # after the budget, publish once, when all the training owed is done: the weights an
            # evaluation actor scores at the final step are the final ones
            if not self.algorithm.work_left() and not self._final_published:
                self._publish()
                self._final_published = True
            return
        if self.algorithm.publish_due(now):
            self._publish()

    def _publish(self) -> None:
        assert self._publisher is not None
        arrays, config = self.algorithm.export()
        self.state.weights_version = self._publisher.publish(
            arrays, config, num_timesteps=self.algorithm.num_timesteps, n_updates=self._n_updates()
        )
        self._published.record(self.state.weights_version)
        self.algorithm.on_published(self.state.weights_version, time.monotonic())

    def _save_policy(self, directory: Path) -> None:
        """The deployable policy of the weights last published (steady_shared.policy_file): what
        `steady export` and `steady-actor --policy` use, one file per published version kept."""
        latest = self._publisher.latest if self._publisher is not None else None
        obs_space, act_space = self.ingest.observation_space, self.ingest.action_space
        if latest is None or obs_space is None or act_space is None:
            return
        weights = decode(latest, expect=PolicyWeights)
        path = directory / checkpoint.POLICIES / f"v{weights.version}{POLICY_SUFFIX}"
        try:
            PolicyFile(self.algorithm.name, obs_space, act_space, weights).write(path)
        except OSError as error:
            log.error("the deployable policy %s was not written: %s", path, error)

    def _checkpoint_due(self) -> bool:
        return self.state.num_timesteps - self._last_checkpoint_steps >= self.settings.checkpoint_every_steps

    def _checkpoint(self) -> Path:
        directory = self.settings.checkpoint_dir
        self.state.num_timesteps = self.algorithm.num_timesteps
        self.state.algorithm_state = self.algorithm.save(directory)
        settled = self.algorithm.settled_position(self.handover.drained_position)
        snapshot = self.ingest.snapshot()
        self.state.counters = snapshot.counters
        self.state.sequences = snapshot.sequences
        self.state.bounds = snapshot.bounds
        self.state.wal_counted = snapshot.position
        self.state.wal_drained = settled
        checkpoint.save_state(directory, self.state)
        self._save_policy(directory)
        if self._wal is not None:
            self._wal.delete_before(settled)
        self._last_checkpoint_steps = self.state.num_timesteps
        path = directory / checkpoint.MODEL
        log.info("checkpoint at %d steps: %s", self.state.num_timesteps, path)
        return path

    # -- budget and commands ---------------------------------------------------------------------
    def _final_eval_pending(self, now: float) -> bool:
        """While the final evaluation runs (`final_eval`), or without one, while an evaluation
        actor is still scoring the final weights at the last evaluation point (both bounded by a
        timeout)."""
        if self.stats is None:
            return False
        alive = self.presence.alive()
        final = self.final_eval
        if final is not None:
            if self.control.estopped:
                return False
            steps, every = self.algorithm.num_timesteps, self.settings.eval_every_steps
            if not final.planned:
                eval_alive = [a for a in self.ingest.actor_ids(role="eval") if a in alive]
                if every and steps % every == 0 and eval_alive:
                    final.periodic(steps, now)  # the evaluation actors' own point is the final one
                else:
                    capable = [
                        [a for a in self.ingest.actor_ids(role=role, protocol=CREDIT_VERSION) if a in alive]
                        for role in ("eval", "train")
                    ]
                    final.plan(capable[0], capable[1], now)
            if final.weights_version < 0 and self._final_published:
                final.final_weights(self.state.weights_version, steps)
                if final.evaluators:
                    self.stats.records.expect(steps, final.episodes)
            if final.evaluators:
                return final.pending(now, self.stats.records.completed, alive)
        evaluators = any(a in alive for a in self.ingest.actor_ids(role="eval"))
        completed = set(self.stats.records.completed)
        return self.control.final_eval_pending(now, self.state.num_timesteps, completed, evaluators)

    def _send_stops(self, now: float, evaluating: bool) -> None:
        """Stop every actor (repeated every second); while the final evaluation runs, only the
        training actors."""
        final = self.final_eval
        if final is not None and final.evaluators and evaluating:  # all but the final evaluation's stop
            everyone = self.ingest.actor_ids(role="train") + self.ingest.actor_ids(role="eval")
            train = [a for a in everyone if a not in final.evaluators]
            for command in final.commands(now):
                self._commands.put(encode(self.issuer.stamp(command)))
        else:
            train = self.ingest.actor_ids(role="train") if evaluating else []
        total = self.algorithm.total_timesteps
        for stop in self.control.stops(now, evaluating=evaluating, train_actors=train, total_timesteps=total):
            self._commands.put(encode(self.issuer.stamp(stop)))

    def _on_command(self, payload: bytes) -> None:
        """A lifecycle command for the whole run (from the api; see `run_control`)."""
        try:
            command = decode(payload, max_bytes=self.settings.max_message_bytes, expect=Command)
        except ProtocolError as error:
            self.ingest.count(f"rejected/{error.kind}")
            return
        refusal = self.freshness.refusal(command, required=False)  # an api older than version 6: unstamped
        if refusal and command.command != "estop":
            self.ingest.count("transport/rejected/stale_command")
            log.warning("ignored a %s command: %s", command.command, refusal)
            return
        if refusal:  # an e-stop that cannot be verified errs on stopping
            self.ingest.count("learner/unverified_estops")
            log.warning("obeying an e-stop that failed its check (%s)", refusal)
        self.control.on_command(
            command, num_timesteps=self.state.num_timesteps, total_timesteps=self.algorithm.total_timesteps
        )

    # -- reporting -------------------------------------------------------------------------------
    def _n_updates(self) -> int:
        model = self.algorithm.model
        return int(model._n_updates) if model is not None else 0

    def _metrics(self) -> dict[str, float]:
        stats = self.stats.metrics() if self.stats is not None else {}
        lead = {"lead/max_lead_steps": float(self.settings.max_lead_steps)} if self.credit is not None else {}
        return {**self.algorithm.metrics(), **stats, **lead}

    def _send_status(self) -> None:
        status = LearnerStatus(
            run_id=self.settings.run_id,
            seq=self._status_seq,
            num_timesteps=self.state.num_timesteps,
            total_timesteps=self.algorithm.total_timesteps,
            n_updates=self._n_updates(),
            weights_version=self.state.weights_version,
            episodes=self.state.episodes,
            counters={
                k: max(-INT64_MAX, min(int(v), INT64_MAX)) for k, v in self.ingest.counter_values().items()
            },
            metrics=self._metrics(),
        )
        self._status_seq += 1
        self._status.put(encode(status))

    def _log_progress(self) -> None:
        model = self.algorithm.model
        if model is None:
            return
        counters = self.ingest.counter_values()
        for name, value in {**counters, **self._metrics()}.items():
            model.logger.record(name, value)
        model.dump_logs()
        metrics = self._metrics()
        owed = metrics.get("learner/owed_updates", 0.0)
        log.info(
            "steps %d/%d, gradient steps %d%s, weights v%d, episodes %d, lost %d, rejected %d",
            self.state.num_timesteps,
            self.algorithm.total_timesteps,
            self._n_updates(),
            f" ({owed:.0f} owed)" if owed >= 1 else "",
            self.state.weights_version,
            self.state.episodes,
            counters.get("transport/lost", 0),
            counters.get("transport/rejected", 0),
        )
