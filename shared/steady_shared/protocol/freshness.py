"""Fresh and ordered commands: who sent a command, in which order, and when (schema version 6).

An issuer (the api's bridge, a learner) stamps every command it sends (:class:`CommandIssuer`): its
name, an epoch drawn at random when it starts (a restarted issuer counts again from 1 under a new
epoch), the next number of that epoch, and its Unix time. A receiver (:class:`CommandFreshness`)
accepts a stamped command only if

* its ``sent_at`` lies within ``max_age_s`` of the receiver's clock (either way: a replay captured
  earlier is too old; clocks of the api, the learner and the robots must agree to well within it,
  NTP does), and
* it is newer than the last command it accepted from that issuer: a higher ``issuer_seq`` in the same
  epoch, or a later ``sent_at`` under another epoch (a restarted issuer).

An unstamped command (from an issuer older than version 6) is refused where the run says commands are
stamped (``HelloReply.fresh_commands``) and accepted otherwise. **An e-stop is obeyed whatever its
stamp says**: one that cannot be verified errs on stopping (the receiver counts it); only the other
commands are ever refused. Receivers keep one entry per issuer name (at most :data:`MAX_ISSUERS`).
"""

from __future__ import annotations

import secrets
import threading
import time
from dataclasses import replace

from steady_shared.protocol.messages import Command

__all__ = ["MAX_AGE_S", "MAX_ISSUERS", "CommandFreshness", "CommandIssuer"]

MAX_AGE_S = 60.0
"""How far a command's ``sent_at`` may lie from the receiver's clock, either way."""
MAX_ISSUERS = 64
"""Issuers a receiver remembers (the oldest is forgotten beyond: there are one api and one learner)."""


class CommandIssuer:
    """Stamps the commands of one issuer (thread-safe)."""

    def __init__(self, name: str, *, clock: object = time.time) -> None:
        self.name = name
        self.epoch = secrets.randbelow(2**63 - 1) + 1
        self._seq = 0
        self._clock = clock
        self._lock = threading.Lock()

    def stamp(self, command: Command) -> Command:
        """`command` with this issuer's name, epoch, next number and the time now."""
        with self._lock:
            self._seq += 1
            seq = self._seq
        now = float(self._clock())  # type: ignore[operator]
        return replace(command, issuer=self.name, issuer_epoch=self.epoch, issuer_seq=seq, sent_at=now)


class CommandFreshness:
    """Decides whether a received command is fresh, and remembers the last one of each issuer."""

    def __init__(self, *, max_age_s: float = MAX_AGE_S, clock: object = time.time) -> None:
        self.max_age_s = float(max_age_s)
        self._clock = clock
        self._last: dict[str, tuple[int, int, float]] = {}
        """issuer -> (epoch, seq, sent_at) of the last command accepted from it."""
        self._lock = threading.Lock()

    def refusal(self, command: Command, *, required: bool) -> str:
        """Why `command` must not be acted on ("" when it may; then it is remembered). `required`: the
        run stamps its commands, so an unstamped one is refused."""
        if not command.stamped:
            return "it carries no issuer stamp (sequence and time)" if required else ""
        now = float(self._clock())  # type: ignore[operator]
        age = now - command.sent_at
        if age > self.max_age_s:
            return f"it was sent {age:.0f} s ago (more than {self.max_age_s:.0f} s: a replay or a stale copy)"
        if age < -self.max_age_s:
            limit = f"{self.max_age_s:.0f} s"
            return f"it is dated {-age:.0f} s in the future (clocks disagree by more than {limit})"
        with self._lock:
            last = self._last.get(command.issuer)
            if last is not None:
                epoch, seq, sent_at = last
                if command.issuer_epoch == epoch and command.issuer_seq <= seq:
                    return (
                        f"{command.issuer}'s command {command.issuer_seq} was already acted on (last {seq})"
                    )
                if command.issuer_epoch != epoch and command.sent_at <= sent_at:
                    return f"it is older than the last command of {command.issuer} (another epoch)"
            self._last.pop(command.issuer, None)
            self._last[command.issuer] = (command.issuer_epoch, command.issuer_seq, command.sent_at)
            while len(self._last) > MAX_ISSUERS:
                del self._last[next(iter(self._last))]
        return ""
