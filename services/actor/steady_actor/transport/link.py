"""The actor's side of the network. Nothing here ever blocks the control loop.

- Outgoing batches: the loop hands each cut batch to a bounded hand-over queue (`Outbox`, drop oldest,
  never blocks). The spooler thread (`spooler.py`) numbers, encodes and holds it in the `Spool`
  (bounded by count and bytes, the oldest dropped and counted when full), and writes it to the spool
  directory when there is one. The sender thread publishes held batches in order
  (CongestionControl.BLOCK) and `Delivery` (`delivery.py`) decides what is next: acknowledged batches
  are forgotten, a gap or an ack timeout rewinds (go-back-N). The sender only publishes while the
  learner is alive (Zenoh liveliness) and has accepted this actor's hello; after a learner restart it
  says hello again, and the reply's `acked_seq` says where to resume.
- Episode reports are best effort: a bounded queue the sender publishes from, never resent.
- Incoming weights are "latest wins": the Zenoh callback only stores the bytes; a receiver thread
  decodes and checks them (see `ActorLink.MAX_VERSION_LEAD`) and builds the numpy policy of the
  run's algorithm with its observation normalizer (`weights.py`), and the control loop swaps one
  reference when it chooses.
- Commands from the learner or the api set events the loop reads (stop, estop, pause, reseed).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from steady_shared.protocol.codec import ProtocolError, decode, encode
from steady_shared.protocol.freshness import CommandFreshness
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import (
    ActorHello,
    BatchAck,
    Command,
    Credit,
    EpisodeReport,
    HelloReply,
    PolicyWeights,
    TransitionBatch,
)
from steady_shared.ratelog import RateLimitedLog

from steady_actor.control.weights import Ready, build_policy
from steady_actor.transport.credit import CreditLedger
from steady_actor.transport.delivery import Delivery
from steady_actor.transport.outbox import Outbox
from steady_actor.transport.spool import Held, Spool
from steady_actor.transport.spool_dir import SpoolDir, new_incarnation
from steady_actor.transport.spooler import Spooler, reencode

__all__ = ["ActorLink", "HelloRefused", "Outbox"]

log = logging.getLogger(__name__)

V2_REFUSAL = "unknown schema version 3"
"""What a version-2 learner's refusal of a version-3 hello says; the actor then says hello as version 2."""

V3_REFUSAL = "unknown schema version 4"
"""What an older learner's refusal of a version-4 hello (one with `protocol`) says; the actor then
says hello without it (such a learner trains SAC only)."""


class HelloRefused(RuntimeError):
    """The learner refused this actor; the message is the learner's reason."""


class StoppedWaiting(RuntimeError):
    """A stop (SIGINT, SIGTERM) came while the actor waited for the learner's answer or weights."""


WAITING_REPORT_S = 10.0
"""While no learner answers, the actor says it is still waiting this often."""
DROPS_REPORT_S = 5.0
"""How often the sender says that transitions were dropped unacknowledged since it last said so."""


class ActorLink:
    """The actor's Zenoh session: hello, outgoing data, incoming weights and commands."""

    MAX_VERSION_LEAD = 100_000
    """Weights whose version is more than this ahead of both the newest installed version and the
    learner's version in the latest hello reply are refused as forged (`rejected_weights`)."""

    REPORT_QUEUE = 256
    """Episode reports held while the link is slow (the oldest is dropped beyond this)."""

    def __init__(
        self,
        session: zenoh.Session,
        hello: ActorHello,
        *,
        queue_capacity: int,
        action_low: np.ndarray,
        action_high: np.ndarray,
        max_message_bytes: int = 8 * 1024 * 1024,
        spool_max_bytes: int = 256 * 1024 * 1024,
        spool_dir: Path | None = None,
        spool_fsync: bool = False,
        ack_timeout_s: float = 2.0,
    ) -> None:
        self.session = session
        self._log = RateLimitedLog(log)
        self.keys = Keys(hello.run_id)
        self.directory = (
            SpoolDir(spool_dir, hello.run_id, hello.actor_id, fsync=spool_fsync)
            if spool_dir is not None
            else None
        )
        incarnation = self.directory.incarnation if self.directory is not None else new_incarnation()
        self.hello = replace(hello, incarnation=incarnation, resend_window=queue_capacity)
        self._hello_key = self.keys.hello_from(hello.actor_id)
        """Where the hello is asked: this actor's own key, or the shared key of a learner from before
        it (tried when the own key got no answer; a secured router answers that one for no robot)."""
        self._max_bytes = max_message_bytes
        self.handoff = Outbox(queue_capacity)
        """Batches cut by the loop, not yet numbered by the spooler."""
        self.reports = Outbox(self.REPORT_QUEUE)
        self.spool = Spool(queue_capacity, spool_max_bytes)
        if self.directory is not None:
            self._restore(self.directory)
        self.delivery = Delivery(self.spool, incarnation, ack_timeout_s=ack_timeout_s)
        self.credit = CreditLedger(incarnation)
        self.spooler = Spooler(
            self.handoff,
            self.spool,
            lambda: incarnation if self.delivery.acks else 0,
            directory=self.directory,
            max_message_bytes=max_message_bytes,
            on_numbered=self.credit.numbered,
        )
        self.reply: HelloReply | None = None
        self.stop_requested = threading.Event()
        """Set by a stop or an estop command: finish after the current step."""
        self.estop = threading.Event()
        """Set by an estop command: hold the safe action and stop stepping at once."""
        self.paused = threading.Event()
        """Set while the run is paused (pause ... resume)."""
        self.estop_at = 0.0
        """perf_counter time the estop command arrived (0: none)."""
        self.estop_unix: float | None = None
        """Wall-clock time the estop command arrived (for measuring api-to-actor latency)."""
        self.final_eval: Command | None = None
        """The learner's latest `evaluate` command for this actor (the run's final evaluation)."""
        self.final_eval_requested = threading.Event()
        """Set by the first `evaluate` command: training ends, the final evaluation follows."""
        self.reseed_to: int | None = None
        """A noise seed from a reseed command, taken by the loop at its next episode start."""
        self.sent_reports = 0
        self.rejected_weights = 0
        self.weights_resets = 0
        """Times a restarted learner's lower versions were accepted again."""
        self.freshness = CommandFreshness()
        """Refuses replayed or stale commands (steady_shared.protocol.freshness)."""
        self.refused_commands = 0
        """Commands refused as replayed, stale or (where the run stamps them) unstamped."""
        self.unverified_estops = 0
        """E-stops obeyed although they failed that check."""
        self.rehellos = 0
        """Hellos said again because acks stopped while the learner looked alive (Delivery.REHELLO_AFTER)."""
        self._action_low, self._action_high = action_low, action_high
        self._obs_dim = math.prod(hello.observation_space.shape)
        self._act_dim = math.prod(hello.action_space.shape)
        self._closing = threading.Event()
        self._drops_reported = 0
        self._next_drops_report = 0.0
        self._learner_alive = threading.Event()
        self._accepted = threading.Event()
        self._weights_bytes: bytes | None = None
        self._weights_arrived = threading.Event()
        self._refetch = threading.Event()
        self._ready: Ready | None = None
        self._ready_event = threading.Event()
        """Set while `_ready` holds weights not yet taken (under `_ready_lock`): waiters wake at once."""
        self.algorithm = "sac"
        """The run's algorithm (from the accepted hello reply): which policy the weights build."""
        self._ready_lock = threading.Lock()
        self._newest_version = -1
        self._learner_version = -1
        self._publisher = session.declare_publisher(
            self.keys.transitions(hello.actor_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._reports = session.declare_publisher(
            self.keys.episodes(hello.actor_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._weights_sub = session.declare_subscriber(self.keys.weights(), self._on_weights)
        self._commands_sub = session.declare_subscriber(self.keys.commands(), self._on_command)
        self._ack_sub = session.declare_subscriber(self.keys.ack(hello.actor_id), self._on_ack)
        self._credit_sub = session.declare_subscriber(self.keys.credit(hello.actor_id), self._on_credit)
        self._alive_sub = session.liveliness().declare_subscriber(
            self.keys.learner_alive(), self._on_learner_liveliness, history=True
        )
        self._token = session.liveliness().declare_token(self.keys.actor_alive(hello.actor_id))
        self._sender = threading.Thread(target=self._send_loop, name="sender", daemon=True)
        self._receiver = threading.Thread(target=self._receive_loop, name="receiver", daemon=True)

    def _restore(self, directory: SpoolDir) -> None:
        """Hold the batches a previous run of this actor left in its spool directory."""
        entries: list[Held] = []
        lost_batches = lost_transitions = 0
        files = directory.load()
        previous: int | None = None
        for seq, data in files:
            try:
                batch = decode(data, max_bytes=self._max_bytes, expect=TransitionBatch)
            except ProtocolError as error:
                self._log.warning("restore", f"spooled batch {seq} is unreadable, dropped: {error}")
                batch = None
            missing = seq - previous - 1 if previous is not None else 0
            previous = seq
            if batch is None or missing:
                # held batches must be consecutive: what comes before a hole is given up (and counted;
                # the transitions of a missing or unreadable file are unknown)
                lost_batches += len(entries) + missing + (batch is None)
                lost_transitions += sum(h.transitions for h in entries)
                entries.clear()
            if batch is not None:
                held = Held(seq=seq, transitions=batch.size, data=data, oldest_held=batch.oldest_held)
                entries.append(held)
        # numbering goes on past every file, even an unreadable one: its number may have been published
        self.spool.restore(entries, max(directory.watermark, files[-1][0] + 1 if files else 0))
        self.spool.count_dropped(lost_batches, lost_transitions)
        if entries:
            log.info(
                "resuming incarnation %d with %d spooled batches (%d..%d)",
                self.hello.incarnation,
                len(entries),
                entries[0].seq,
                entries[-1].seq,
            )

    # -- handshake -------------------------------------------------------------------------------
    def handshake(self, timeout_s: float, stop: threading.Event | None = None, where: str = "") -> HelloReply:
        """Say hello until the learner answers (or `timeout_s` passes); raise HelloRefused if refused,
        StoppedWaiting at once when `stop` is set. While nobody answers it says what it waits for,
        where (`where`: the Zenoh endpoints) and for how long, every `WAITING_REPORT_S`."""
        started = time.monotonic()
        deadline = started + timeout_s
        next_report = started
        key = self.keys.hello_from(self.hello.actor_id)
        stop = stop if stop is not None else threading.Event()
        while True:
            if stop.is_set():
                raise StoppedWaiting(f"stopped while waiting for the learner on {key}")
            reply = self._ask_hello(timeout_s=min(1.0, max(0.1, deadline - time.monotonic())))
            if reply is not None:
                if not reply.accepted:
                    raise HelloRefused(reply.reason)
                return reply
            now = time.monotonic()
            if now >= deadline:
                raise TimeoutError(
                    f"no learner answered on {key}{where and f' ({where})'} within {timeout_s:.0f} s"
                )
            if now >= next_report:
                log.warning(
                    "waiting for the learner of run %s on %s%s: %.0f of %.0f s (--hello-timeout-s); "
                    "Ctrl-C stops",
                    self.hello.run_id,
                    key,
                    f" ({where})" if where else "",
                    now - started,
                    timeout_s,
                )
                next_report = now + WAITING_REPORT_S
            stop.wait(0.2)

    def _ask_hello(self, timeout_s: float) -> HelloReply | None:
        answered = False
        for reply in self.session.get(self._hello_key, payload=encode(self.hello), timeout=timeout_s):
            answered = True
            if reply.ok is None:
                continue
            try:
                answer = decode(reply.ok.payload.to_bytes(), expect=HelloReply)
            except ProtocolError as error:
                self._log.warning("hello", f"unreadable hello reply: {error}")
                continue
            if not answer.accepted and V3_REFUSAL in answer.reason and self.hello.protocol > 0:
                log.warning("the learner speaks protocol version 3 or older: SAC runs only")
                self.hello = replace(self.hello, protocol=0)
                return self._ask_hello(timeout_s)
            if not answer.accepted and V2_REFUSAL in answer.reason and self.hello.incarnation > 0:
                log.warning("the learner speaks protocol version 2: no acknowledgements, no resending")
                self.hello = replace(self.hello, incarnation=0, resend_window=0)
                return self._ask_hello(timeout_s)
            if answer.actor_id == self.hello.actor_id:
                if answer.accepted:
                    self._on_accepted(answer)
                self.reply = answer
                return answer
        if not answered:  # nobody serves this key: try the other one next time (an older learner)
            own = self.keys.hello_from(self.hello.actor_id)
            self._hello_key = self.keys.hello() if self._hello_key == own else own
        return None

    def _on_accepted(self, reply: HelloReply) -> None:
        with self._ready_lock:
            if reply.weights_version < self._newest_version:  # -1: it has published nothing yet
                # a restarted learner that lost versions: its versions are the real ones now
                log.warning(
                    "the learner is at weights version %d, below the newest installed (%d): following it",
                    reply.weights_version,
                    self._newest_version,
                )
                self._newest_version = reply.weights_version - 1
                self.weights_resets += 1
                self._refetch.set()
            elif reply.weights_version > self._newest_version:
                # versions published before this hello (a restarted learner's first): they were not
                # received, and an on-policy learner publishes nothing more until a round is in
                self._refetch.set()
            self._learner_version = max(reply.weights_version, 0)
            self.algorithm = reply.algorithm
        self.delivery.on_accepted(reply)
        self._accepted.set()

    def fetch_latest_weights(self, timeout_s: float) -> None:
        """Ask the learner for its newest weights (a late joiner need not wait for the next publish)."""
        for reply in self.session.get(self.keys.weights_latest(), timeout=timeout_s):
            if reply.ok is not None:
                self._store_weights(reply.ok.payload.to_bytes())

    def start(self) -> None:
        self._drops_reported = self._dropped_transitions()  # what the restore gave up, it said itself
        self._next_drops_report = time.monotonic() + DROPS_REPORT_S
        self.spooler.start()
        self._sender.start()
        self._receiver.start()

    # -- outgoing --------------------------------------------------------------------------------
    def send(self, item: TransitionBatch | EpisodeReport) -> None:
        """Hand over a batch or report; never blocks."""
        if isinstance(item, TransitionBatch):
            self.handoff.put(item)
        else:
            self.reports.put(item)

    def _dropped_transitions(self) -> int:
        return self.handoff.dropped_transitions + self.spool.dropped_transitions

    def _report_drops(self) -> None:
        """Say, at most every DROPS_REPORT_S, how many transitions were dropped since the last time:
        counted on both sides, but a user watching an actor that outruns its link should not have to
        read the counters to learn that the learner is losing data."""
        now = time.monotonic()
        if now < self._next_drops_report:
            return
        self._next_drops_report = now + DROPS_REPORT_S
        dropped = self._dropped_transitions()
        if dropped > self._drops_reported:
            log.warning(
                "%d transitions dropped before the learner acknowledged them (%d in all): the hand-over "
                "queue or the spool was full, this actor makes them faster than they are delivered; "
                "the learner counts them lost. A --control-hz, a larger --queue-capacity or "
                "--spool-max-mb, or a less loaded learner keeps them",
                dropped - self._drops_reported,
                dropped,
            )
            self._drops_reported = dropped

    def _send_loop(self) -> None:
        while not self._closing.is_set():
            self._report_drops()
            if not self._connected():
                if self._learner_alive.is_set() and not self._accepted.is_set():
                    try:
                        self._ask_hello(timeout_s=1.0)
                    except Exception as error:  # the session may be closing
                        self._log.warning("hello", f"hello failed: {error}")
                time.sleep(0.05)
                continue
            self._send_reports()
            if self.delivery.check_timeout() and self.delivery.timeouts_in_a_row >= Delivery.REHELLO_AFTER:
                # acks stopped although the learner looks alive: it may have restarted unseen
                self._log.warning(
                    "rehello",
                    f"no acknowledgement after {self.delivery.timeouts_in_a_row} timeouts in a row: "
                    "saying hello to the learner again",
                )
                self.rehellos += 1
                self._accepted.clear()
                continue
            ready = self.delivery.next(timeout=0.02)
            if ready is None:
                continue
            held, generation = ready
            try:
                held = self._current(held)
                self.delivery.publishing(held)
                self._publisher.put(held.data)
            except Exception as error:
                self._log.warning("send", f"publishing batch {held.seq} failed, will retry: {error}")
                time.sleep(0.05)
                continue
            self.delivery.published(held, generation)

    def _current(self, held: Held) -> Held:
        """`held`, re-encoded if its `oldest_held` is stale (batches below were dropped meanwhile) or
        it was written for the other protocol version."""
        acks = self.delivery.acks
        if acks and held.oldest_held >= self.spool.drop_floor:
            return held
        if not acks and held.oldest_held == -1:
            return held
        fresh = reencode(held, self.hello.incarnation if acks else 0, self.spool.oldest_held, self._max_bytes)
        self.spool.replace(fresh)
        return fresh

    def _send_reports(self) -> None:
        while (report := self.reports.peek(0.0)) is not None:
            try:
                self._reports.put(encode(report))
            except ProtocolError as error:
                self._log.warning("report", f"dropped an episode report that cannot be encoded: {error}")
            self.sent_reports += 1
            self.reports.pop(report)

    def _connected(self) -> bool:
        return self._learner_alive.is_set() and self._accepted.is_set()

    def _on_learner_liveliness(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._learner_alive.set()
        else:
            self._learner_alive.clear()
            self._accepted.clear()  # a learner that comes back must accept us again

    def _own(self, sample: zenoh.Sample, kind: type[BatchAck] | type[Credit], what: str) -> Any:
        """The message of `kind` in `sample` if it decodes and is for this run and actor, else None."""
        try:
            message = decode(sample.payload.to_bytes(), expect=kind)
        except ProtocolError as error:
            self._log.warning(what, f"ignored an unreadable {what}: {error}")
            return None
        if message.run_id != self.hello.run_id or message.actor_id != self.hello.actor_id:
            return None
        return message

    def _on_ack(self, sample: zenoh.Sample) -> None:
        if (ack := self._own(sample, BatchAck, "ack")) is not None:
            self.delivery.on_ack(ack)

    def _on_credit(self, sample: zenoh.Sample) -> None:
        if (credit := self._own(sample, Credit, "credit")) is not None:
            self.credit.on_credit(credit)

    def settled_transitions(self) -> int:
        """This process's recorded transitions the learner no longer owes training for: granted by
        its credit, or dropped before they got a number (full hand-over queue, unencodable)."""
        return (
            self.credit.granted_transitions
            + self.handoff.dropped_transitions
            + self.spooler.unsendable_transitions
        )

    # -- incoming --------------------------------------------------------------------------------
    def _on_weights(self, sample: zenoh.Sample) -> None:
        self._weights_bytes = sample.payload.to_bytes()
        self._weights_arrived.set()

    def _on_command(self, sample: zenoh.Sample) -> None:
        try:
            command = decode(sample.payload.to_bytes(), expect=Command)
        except ProtocolError as error:
            self._log.warning("command", f"ignored an unreadable command: {error}")
            return
        if command.run_id != self.hello.run_id or command.actor_id not in ("", self.hello.actor_id):
            return
        reply = self.reply
        refusal = self.freshness.refusal(command, required=reply is not None and reply.fresh_commands)
        if refusal and command.command != "estop":
            self.refused_commands += 1
            self._log.warning("stale command", f"refused a {command.command} command: {refusal}")
            return
        if refusal:  # an e-stop that cannot be verified errs on stopping
            self.unverified_estops += 1
            log.warning("obeying an e-stop that failed its check: %s", refusal)
        if command.command == "evaluate":
            if command.actor_id == self.hello.actor_id:  # addressed to one actor only
                previous, self.final_eval = self.final_eval, command
                if previous is None or previous.weights_version != command.weights_version:
                    log.info("command evaluate (weights v%d): %s", command.weights_version, command.reason)
                self.final_eval_requested.set()
            return
        log.info("command %s: %s", command.command, command.reason)
        if command.command == "estop":
            self.estop_at = time.perf_counter()
            self.estop_unix = time.time()
            self.estop.set()
            self.stop_requested.set()
        elif command.command == "stop":
            self.stop_requested.set()
        elif command.command == "pause":
            self.paused.set()
        elif command.command == "resume":
            self.paused.clear()
        elif command.command == "reseed":
            self.reseed_to = command.seed

    def _receive_loop(self) -> None:
        while not self._closing.is_set():
            if self._refetch.is_set():
                self._refetch.clear()
                try:
                    self.fetch_latest_weights(timeout_s=1.0)
                except Exception as error:  # the session may be closing
                    self._log.warning("weights", f"fetching the latest weights failed: {error}")
            if not self._weights_arrived.wait(0.1):
                continue
            self._weights_arrived.clear()
            payload = self._weights_bytes
            if payload is not None:
                self._store_weights(payload)

    def _store_weights(self, payload: bytes) -> None:
        try:
            weights = decode(payload, max_bytes=self._max_bytes, expect=PolicyWeights)
            if weights.run_id != self.hello.run_id:
                raise ValueError(f"weights of run {weights.run_id!r}, not {self.hello.run_id!r}")
            with self._ready_lock:
                newest, reference = self._newest_version, max(self._newest_version, self._learner_version)
            if weights.version <= newest:
                return
            if weights.version > reference + self.MAX_VERSION_LEAD:
                raise ValueError(
                    f"version {weights.version} is implausibly far ahead of version {reference} "
                    f"(more than {self.MAX_VERSION_LEAD})"
                )
            ready = build_policy(
                weights,
                self.algorithm,
                self._action_low,
                self._action_high,
                obs_dim=self._obs_dim,
                action_dim=self._act_dim,
            )
        except (ProtocolError, ValueError) as error:
            self.rejected_weights += 1
            self._log.warning("weights", f"rejected weights: {error}")
            return
        with self._ready_lock:
            if weights.version > self._newest_version:
                self._newest_version = weights.version
                self._ready = ready
                self._ready_event.set()

    def take_weights(self) -> Ready | None:
        """The newest decoded weights not yet taken (policy, weights, obs normalizer), or None."""
        with self._ready_lock:
            ready, self._ready = self._ready, None
            self._ready_event.clear()
        return ready

    def wait_for_weights(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Block until decoded weights are ready (returning as soon as they are); False after
        `timeout_s`, or (checked every 2 ms) once `stop` is set."""
        deadline = time.monotonic() + timeout_s
        while not (stop is not None and stop.is_set()):
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            if self._ready_event.wait(min(left, 0.002)):
                return True
        return False

    # -- shutdown --------------------------------------------------------------------------------
    def close(self, flush_timeout_s: float = 5.0) -> None:
        """Deliver what is held (up to `flush_timeout_s`, while connected), then undeclare everything.
        What stays unacknowledged is `pending_transitions` (and stays in the spool directory, if any)."""
        deadline = time.monotonic() + flush_timeout_s
        while self._connected() and time.monotonic() < deadline and self._undelivered():
            time.sleep(0.01)
        self._closing.set()
        for thread in (self._sender, self._receiver):
            if thread.is_alive():
                thread.join(timeout=2.0)
        self.spooler.stop()
        self._token.undeclare()
        for entity in (
            self._alive_sub,
            self._weights_sub,
            self._commands_sub,
            self._ack_sub,
            self._credit_sub,
            self._publisher,
            self._reports,
        ):
            entity.undeclare()

    def exit_report(self) -> str | None:
        """What a stopping actor must say loudly: the transitions the learner never acknowledged,
        and where they are (this actor's spool folder, sent when it starts again with it) or that
        they are lost; None when everything was delivered."""
        stats = self.stats()
        lines = []
        waiting = stats["pending_transitions"] + self.handoff.queued_transitions()
        if waiting:
            where = (
                f"kept in {self.directory.path}: start this actor again with the same --spool-dir "
                "to deliver them"
                if self.directory is not None
                else "LOST: this actor has no --spool-dir (steady-local gives each actor one)"
            )
            lines.append(
                f"{waiting} transitions ({stats['queued']} batches) were not acknowledged by the "
                f"learner: {where}"
            )
        if stats["dropped_transitions"]:
            lines.append(
                f"{stats['dropped_transitions']} transitions ({stats['dropped_batches']} batches) were "
                "dropped unsent when the queue or spool was full (counted lost by the learner)"
            )
        return "; ".join(lines) or None

    def _undelivered(self) -> bool:
        return bool(len(self.handoff) or len(self.reports) or not self.delivery.done())

    @property
    def dropped_batches(self) -> int:
        """Batches dropped unacknowledged: from the full hand-over queue or the full spool."""
        return self.handoff.dropped_batches + self.spool.dropped_batches

    def stats(self) -> dict[str, Any]:
        spool, delivery = self.spool, self.delivery
        pending_batches, pending_transitions = spool.pending()
        return {
            "incarnation": self.hello.incarnation,
            "acknowledged_delivery": delivery.acks,
            "sent_batches": spool.produced_batches,
            "sent_transitions": spool.produced_transitions,
            "published_batches": delivery.published_batches,
            "resent_batches": delivery.resent_batches,
            "acked_batches": spool.acked_batches,
            "acked_transitions": spool.acked_transitions,
            "pending_batches": pending_batches,
            "pending_transitions": pending_transitions,
            "released_transitions": spool.released_transitions,
            "restored_batches": spool.restored_batches,
            "restored_transitions": spool.restored_transitions,
            "dropped_batches": self.dropped_batches,
            "dropped_transitions": self.handoff.dropped_transitions + spool.dropped_transitions,
            "handoff_dropped_transitions": self.handoff.dropped_transitions,
            "unsendable_batches": self.spooler.unsendable_batches,
            "unsendable_transitions": self.spooler.unsendable_transitions,
            "spool_disk_errors": self.spooler.disk_errors,
            "ack_timeouts": delivery.ack_timeouts,
            "gap_rewinds": delivery.gap_rewinds,
            "ignored_acks": delivery.ignored_acks,
            "queued": pending_batches + len(self.handoff),
            "sent_reports": self.sent_reports,
            "dropped_reports": self.reports.dropped_reports,
            "rejected_weights": self.rejected_weights,
            "weights_resets": self.weights_resets,
            "rehellos": self.rehellos,
            "refused_commands": self.refused_commands,
            "unverified_estops": self.unverified_estops,
        }
