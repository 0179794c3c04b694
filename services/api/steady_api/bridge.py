"""The api's side of the data plane: one Zenoh session per api process, opened in the app's lifespan.

For every watched run it subscribes to the actors' episode reports, the learner's status and weights,
and the actors' and learner's liveliness tokens (with history, so a restarted api learns at once who is
alive; the next status message, sent every second, catches the counters up). Zenoh callbacks only
enqueue for the `Recorder` thread (or, for weights, keep the newest bytes); nothing here blocks Zenoh.
A full recorder queue drops and counts: the api must never slow down the robots or the learner.

Commands (pause, resume, stop, estop, reseed) are published on the run's command key with
`CongestionControl.BLOCK` and express priority: the emergency stop is the message that must not wait.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any

import zenoh
from steady_shared.protocol.codec import encode
from steady_shared.protocol.freshness import CommandIssuer
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import Command
from steady_shared.zenoh.qos import command_qos
from steady_shared.zenoh.session import ZenohSettings, open_session

from steady_api.settings import ApiSettings
from steady_api.telemetry import Telemetry

log = logging.getLogger(__name__)

WEIGHTS_QUERY_TIMEOUT_S = 2.0


@dataclass(frozen=True)
class Inbound:
    """One thing that arrived over Zenoh, for the recorder."""

    kind: str
    """episode, status, weights, actor_alive, learner_alive"""
    run_id: str
    key: str
    payload: bytes | None = None
    alive: bool | None = None
    received: float = 0.0
    run_step: int | None = None
    """An episode caught up from the run's episodes.csv (`steady_api.catchup`): the run's step count
    when the learner recorded it (a live report's is counted on arrival)."""


class _RunWatch:
    def __init__(self) -> None:
        self.entities: list[Any] = []


class ZenohBridge:
    def __init__(self, settings: ApiSettings, telemetry: Telemetry) -> None:
        self.settings = settings
        self.telemetry = telemetry
        self.inbox: queue.Queue[Inbound] = queue.Queue(maxsize=settings.recorder_queue_size)
        self._session: zenoh.Session | None = None
        self._watches: dict[str, _RunWatch] = {}
        self._weights: dict[str, bytes] = {}
        self._lock = threading.Lock()
        self.issuer = CommandIssuer("api")
        """Stamps every command (steady_shared.protocol.freshness): robots refuse a replayed one."""

    # -- lifecycle ---------------------------------------------------------------------------
    def open(self) -> None:
        settings = self.settings
        zenoh_settings = ZenohSettings(
            mode=settings.zenoh_mode,
            listen=tuple(settings.zenoh_listen),
            connect=tuple(settings.zenoh_connect),
            config_file=settings.zenoh_config,
            security=settings.zenoh_security,
        )
        self._session = open_session(zenoh_settings)
        log.info("zenoh session open (listen %s, connect %s)", settings.zenoh_listen, settings.zenoh_connect)

    def close(self) -> None:
        with self._lock:
            watches = list(self._watches.values())
            self._watches.clear()
        for watch in watches:
            self._undeclare(watch)
        if self._session is not None:
            self._session.close()
            self._session = None

    @property
    def is_open(self) -> bool:
        session = self._session
        return session is not None and not session.is_closed()

    def session_id(self) -> str | None:
        session = self._session
        return str(session.info.zid()) if session is not None and not session.is_closed() else None

    # -- subscriptions -----------------------------------------------------------------------
    def watch(self, run_id: str) -> None:
        """Subscribe to a run's reports, status, weights and liveliness (no-op if already watched)."""
        session = self._session
        if session is None:
            return
        with self._lock:
            if run_id in self._watches:
                return
            watch = self._watches[run_id] = _RunWatch()
        keys = Keys(run_id)
        liveliness = session.liveliness()
        watch.entities = [
            session.declare_subscriber(keys.episodes_any(), lambda s: self._enqueue("episode", run_id, s)),
            session.declare_subscriber(keys.learner_status(), lambda s: self._enqueue("status", run_id, s)),
            session.declare_subscriber(keys.weights(), lambda s: self._on_weights(run_id, s)),
            liveliness.declare_subscriber(
                keys.actors_alive_any(), lambda s: self._on_alive("actor_alive", run_id, s), history=True
            ),
            liveliness.declare_subscriber(
                keys.learner_alive(), lambda s: self._on_alive("learner_alive", run_id, s), history=True
            ),
        ]

    def unwatch(self, run_id: str) -> None:
        with self._lock:
            watch = self._watches.pop(run_id, None)
            self._weights.pop(run_id, None)
        if watch is not None:
            self._undeclare(watch)

    def watched(self) -> list[str]:
        with self._lock:
            return sorted(self._watches)

    @staticmethod
    def _undeclare(watch: _RunWatch) -> None:
        for entity in watch.entities:
            try:
                entity.undeclare()
            except Exception:  # the session may already be closing
                log.debug("undeclare failed", exc_info=True)

    # -- callbacks (Zenoh threads: enqueue only) ---------------------------------------------
    def _put(self, item: Inbound) -> None:
        self.telemetry.bridge_received.labels(item.kind).inc()
        try:
            self.inbox.put_nowait(item)
        except queue.Full:
            self.telemetry.bridge_dropped.inc()

    def _enqueue(self, kind: str, run_id: str, sample: zenoh.Sample) -> None:
        self._put(
            Inbound(
                kind, run_id, str(sample.key_expr), payload=sample.payload.to_bytes(), received=time.time()
            )
        )

    def _on_weights(self, run_id: str, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        with self._lock:
            if run_id not in self._watches:
                return
            self._weights[run_id] = payload
        self._put(Inbound("weights", run_id, str(sample.key_expr), received=time.time()))

    def _on_alive(self, kind: str, run_id: str, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        self._put(Inbound(kind, run_id, str(sample.key_expr), alive=alive, received=time.time()))

    # -- weights -----------------------------------------------------------------------------
    def cached_weights(self, run_id: str) -> bytes | None:
        with self._lock:
            return self._weights.get(run_id)

    def latest_weights(self, run_id: str, timeout_s: float = WEIGHTS_QUERY_TIMEOUT_S) -> bytes | None:
        """The newest PolicyWeights bytes of a run: the last ones received, else asked of the learner."""
        cached = self.cached_weights(run_id)
        if cached is not None or self._session is None:
            return cached
        try:
            replies = self._session.get(Keys(run_id).weights_latest(), timeout=timeout_s)
            for reply in replies:
                if reply.ok is not None:
                    payload = reply.ok.payload.to_bytes()
                    with self._lock:
                        self._weights.setdefault(run_id, payload)
                    return payload
        except Exception:
            log.warning("querying the latest weights of run %s failed", run_id, exc_info=True)
        return None

    # -- commands ----------------------------------------------------------------------------
    def command(self, run_id: str, command: str, reason: str, *, actor_id: str = "", seed: int = -1) -> bool:
        """Publish a Command to the run's actors (and learner), stamped with the api's epoch, next
        number and time; an e-stop goes out a second time unstamped, for robots older than version 6
        (a newer robot obeys either: an e-stop is never refused). False when there is no session."""
        session = self._session
        if session is None:
            return False
        message = Command(run_id=run_id, command=command, reason=reason, actor_id=actor_id, seed=seed)
        copies = [self.issuer.stamp(message), *([message] if command == "estop" else [])]
        for copy in copies:
            session.put(Keys(run_id).commands(), encode(copy), **command_qos(command))
        self.telemetry.commands.labels(command).inc()
        return True
