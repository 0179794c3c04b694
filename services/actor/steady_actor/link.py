"""The actor's side of the network. Nothing here ever blocks the control loop.

- Outgoing batches and reports go into `Outbox`, a bounded queue; a sender thread encodes and publishes
  them (CongestionControl.BLOCK). When the queue is full the oldest item is dropped and counted
  (`dropped_batches`, `dropped_reports`): the loop keeps its rate, and the learner sees the gap in the
  sequence numbers. The sender only publishes while the learner is alive (Zenoh liveliness) and has
  accepted this actor's hello; meanwhile items wait in the queue, and after a learner restart the
  sender says hello again before it sends.
- Incoming weights are "latest wins": the Zenoh callback only stores the bytes; a receiver thread
  decodes them and builds the numpy policy, and the control loop swaps one reference when it chooses.
- A `stop` command from the learner sets `stop_requested`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from typing import Any

import numpy as np
import zenoh
from steady_shared.codec import ProtocolError, decode, encode
from steady_shared.keys import Keys
from steady_shared.messages import (
    ActorHello,
    Command,
    EpisodeReport,
    HelloReply,
    PolicyWeights,
    TransitionBatch,
)
from steady_shared.policy import PolicyConfig, SACActorPolicy
from steady_shared.ratelog import RateLimitedLog

log = logging.getLogger(__name__)


class HelloRefused(RuntimeError):
    """The learner refused this actor; the message is the learner's reason."""


class Outbox:
    """A bounded FIFO that never blocks the producer: when full, the oldest item is dropped."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"queue capacity must be >= 1, got {capacity}")
        self._items: deque[TransitionBatch | EpisodeReport] = deque()
        self._capacity = capacity
        self._cond = threading.Condition()
        self.dropped_batches = 0
        self.dropped_reports = 0

    def put(self, item: TransitionBatch | EpisodeReport) -> None:
        with self._cond:
            if len(self._items) >= self._capacity:
                dropped = self._items.popleft()
                if isinstance(dropped, TransitionBatch):
                    self.dropped_batches += 1
                else:
                    self.dropped_reports += 1
            self._items.append(item)
            self._cond.notify()

    def peek(self, timeout: float) -> TransitionBatch | EpisodeReport | None:
        """The oldest item without removing it (None after `timeout` seconds with nothing queued)."""
        with self._cond:
            if not self._items:
                self._cond.wait(timeout)
            return self._items[0] if self._items else None

    def pop(self, item: TransitionBatch | EpisodeReport) -> None:
        """Remove `item` if it is still the oldest (it may have been dropped meanwhile)."""
        with self._cond:
            if self._items and self._items[0] is item:
                self._items.popleft()

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


class ActorLink:
    """The actor's Zenoh session: hello, outgoing data, incoming weights and commands."""

    def __init__(
        self,
        session: zenoh.Session,
        hello: ActorHello,
        *,
        queue_capacity: int,
        action_low: np.ndarray,
        action_high: np.ndarray,
        max_message_bytes: int = 8 * 1024 * 1024,
    ) -> None:
        self.session = session
        self.hello = hello
        self.keys = Keys(hello.run_id)
        self.outbox = Outbox(queue_capacity)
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
        self.reseed_to: int | None = None
        """A noise seed from a reseed command, taken by the loop at its next episode start."""
        self.sent_batches = 0
        self.sent_transitions = 0
        self.sent_reports = 0
        self.rejected_weights = 0
        self._action_low, self._action_high = action_low, action_high
        self._max_bytes = max_message_bytes
        self._closing = threading.Event()
        self._learner_alive = threading.Event()
        self._accepted = threading.Event()
        self._weights_bytes: bytes | None = None
        self._weights_arrived = threading.Event()
        self._ready: tuple[SACActorPolicy, PolicyWeights] | None = None
        self._ready_lock = threading.Lock()
        self._newest_version = -1
        self._log = RateLimitedLog(log)
        self._publisher = session.declare_publisher(
            self.keys.transitions(hello.actor_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._reports = session.declare_publisher(
            self.keys.episodes(hello.actor_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._weights_sub = session.declare_subscriber(self.keys.weights(), self._on_weights)
        self._commands_sub = session.declare_subscriber(self.keys.commands(), self._on_command)
        self._alive_sub = session.liveliness().declare_subscriber(
            self.keys.learner_alive(), self._on_learner_liveliness, history=True
        )
        self._token = session.liveliness().declare_token(self.keys.actor_alive(hello.actor_id))
        self._sender = threading.Thread(target=self._send_loop, name="sender", daemon=True)
        self._receiver = threading.Thread(target=self._receive_loop, name="receiver", daemon=True)

    # -- handshake -------------------------------------------------------------------------------
    def handshake(self, timeout_s: float) -> HelloReply:
        """Say hello until the learner answers (or `timeout_s` passes); raise HelloRefused if refused."""
        deadline = time.monotonic() + timeout_s
        while True:
            reply = self._ask_hello(timeout_s=min(2.0, max(0.1, deadline - time.monotonic())))
            if reply is not None:
                if not reply.accepted:
                    raise HelloRefused(reply.reason)
                return reply
            if time.monotonic() >= deadline:
                raise TimeoutError(f"no learner answered on {self.keys.hello()} within {timeout_s:.0f} s")
            time.sleep(0.2)

    def _ask_hello(self, timeout_s: float) -> HelloReply | None:
        for reply in self.session.get(self.keys.hello(), payload=encode(self.hello), timeout=timeout_s):
            if reply.ok is None:
                continue
            try:
                answer = decode(reply.ok.payload.to_bytes(), expect=HelloReply)
            except ProtocolError as error:
                self._log.warning("hello", f"unreadable hello reply: {error}")
                continue
            if answer.actor_id == self.hello.actor_id:
                self.reply = answer
                if answer.accepted:
                    self._accepted.set()
                return answer
        return None

    def fetch_latest_weights(self, timeout_s: float) -> None:
        """Ask the learner for its newest weights (a late joiner need not wait for the next publish)."""
        for reply in self.session.get(self.keys.weights_latest(), timeout=timeout_s):
            if reply.ok is not None:
                self._store_weights(reply.ok.payload.to_bytes())

    def start(self) -> None:
        self._sender.start()
        self._receiver.start()

    # -- outgoing --------------------------------------------------------------------------------
    def send(self, item: TransitionBatch | EpisodeReport) -> None:
        """Queue a batch or report; never blocks."""
        self.outbox.put(item)

    def _send_loop(self) -> None:
        while True:
            if self._closing.is_set() and (len(self.outbox) == 0 or not self._connected()):
                return
            if not self._connected():
                if self._learner_alive.is_set() and not self._accepted.is_set():
                    try:
                        self._ask_hello(timeout_s=1.0)
                    except Exception as error:  # the session may be closing
                        self._log.warning("hello", f"hello failed: {error}")
                time.sleep(0.05)
                continue
            item = self.outbox.peek(timeout=0.1)
            if item is None:
                continue
            try:
                if isinstance(item, TransitionBatch):
                    self._publisher.put(encode(item))
                    self.sent_batches += 1
                    self.sent_transitions += item.size
                else:
                    self._reports.put(encode(item))
                    self.sent_reports += 1
            except Exception as error:
                self._log.warning("send", f"publishing failed, will retry: {error}")
                time.sleep(0.05)
                continue
            self.outbox.pop(item)

    def _connected(self) -> bool:
        return self._learner_alive.is_set() and self._accepted.is_set()

    def _on_learner_liveliness(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._learner_alive.set()
        else:
            self._learner_alive.clear()
            self._accepted.clear()  # a learner that comes back must accept us again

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
            if not self._weights_arrived.wait(0.1):
                continue
            self._weights_arrived.clear()
            payload = self._weights_bytes
            if payload is not None:
                self._store_weights(payload)

    def _store_weights(self, payload: bytes) -> None:
        try:
            weights = decode(payload, max_bytes=self._max_bytes, expect=PolicyWeights)
            if weights.version <= self._newest_version:
                return
            policy = SACActorPolicy.from_arrays(
                weights.arrays, PolicyConfig.from_dict(weights.config), self._action_low, self._action_high
            )
        except (ProtocolError, ValueError) as error:
            self.rejected_weights += 1
            self._log.warning("weights", f"rejected weights: {error}")
            return
        with self._ready_lock:
            if weights.version > self._newest_version:
                self._newest_version = weights.version
                self._ready = (policy, weights)

    def take_weights(self) -> tuple[SACActorPolicy, PolicyWeights] | None:
        """The newest decoded weights not yet taken, or None."""
        with self._ready_lock:
            ready, self._ready = self._ready, None
        return ready

    def wait_for_weights(self, timeout_s: float) -> bool:
        """Block (startup and episode boundaries only) until decoded weights are ready."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._ready_lock:
                if self._ready is not None:
                    return True
            time.sleep(0.002)
        return False

    # -- shutdown --------------------------------------------------------------------------------
    def close(self, flush_timeout_s: float = 5.0) -> None:
        """Send what is queued (up to `flush_timeout_s`), then undeclare everything."""
        deadline = time.monotonic() + flush_timeout_s
        while len(self.outbox) and self._connected() and time.monotonic() < deadline:
            time.sleep(0.01)
        self._closing.set()
        for thread in (self._sender, self._receiver):
            if thread.is_alive():
                thread.join(timeout=2.0)
        self._token.undeclare()
        for entity in (
            self._alive_sub,
            self._weights_sub,
            self._commands_sub,
            self._publisher,
            self._reports,
        ):
            entity.undeclare()

    def stats(self) -> dict[str, Any]:
        return {
            "sent_batches": self.sent_batches,
            "sent_transitions": self.sent_transitions,
            "sent_reports": self.sent_reports,
            "dropped_batches": self.outbox.dropped_batches,
            "dropped_reports": self.outbox.dropped_reports,
            "queued": len(self.outbox),
            "rejected_weights": self.rejected_weights,
        }
