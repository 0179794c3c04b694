"""Zenoh key expressions of a Steady run: the one place where they are spelled out.

Every key lives under ``steady/{run_id}``. Run ids and actor ids must match
:data:`steady_shared.protocol.messages.ID_PATTERN` (``^[A-Za-z0-9_.-]{1,64}$``, not only dots), which keeps
them single Zenoh chunks free of wildcard and separator characters. ``docs/protocol.md`` says who
publishes, subscribes to and queries each key.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from steady_shared.protocol.messages import ID_PATTERN, is_valid_id

ROOT: Final[str] = "steady"
"""First chunk of every key."""

_ACTOR_STREAMS: Final[frozenset[str]] = frozenset({"transitions", "episodes"})


def _check_id(value: object, what: str) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{what} must be a str matching {ID_PATTERN}, got {type(value).__name__}")
    if not is_valid_id(value):
        raise ValueError(f"invalid {what} {value!r}: must match {ID_PATTERN}")
    return value


@dataclass(frozen=True, slots=True)
class Keys:
    """Builds the key expressions of one run.

    ``Keys("run-1").transitions("actor-0") == "steady/run-1/actor/actor-0/transitions"``. The
    constructor and every method taking an actor id raise ``ValueError`` for an invalid id.
    """

    run_id: str

    def __post_init__(self) -> None:
        _check_id(self.run_id, "run id")

    @property
    def prefix(self) -> str:
        """``steady/{run}``: the root of all of this run's keys."""
        return f"{ROOT}/{self.run_id}"

    def hello(self) -> str:
        """``steady/{run}/learner/hello``: the learner's queryable for actors from before
        :meth:`hello_from` (a secured router lets no robot ask it)."""
        return f"{self.prefix}/learner/hello"

    def hello_from(self, actor_id: str) -> str:
        """``steady/{run}/learner/hello/{actor}``: where actor `actor_id` gets the learner's hello with
        its ActorHello; the learner refuses a hello whose actor id is not the key's, and a secured
        router lets each robot's login ask only its own key."""
        return f"{self.prefix}/learner/hello/{_check_id(actor_id, 'actor id')}"

    def hello_any(self) -> str:
        """``steady/{run}/learner/hello/*``: the learner's queryable for every actor's hello key."""
        return f"{self.prefix}/learner/hello/*"

    def actor_from_hello_key(self, key: str) -> str | None:
        """The actor id of a hello query's key: None for the shared :meth:`hello` key; ValueError for
        any key that is neither."""
        if str(key) == self.hello():
            return None
        parts = str(key).split("/")
        if len(parts) != 5 or "/".join(parts[:4]) != self.hello() or not is_valid_id(parts[4]):
            raise ValueError(
                f"{key!r} is not a hello key of run {self.run_id!r} (expected {self.hello()}/<actor id>)"
            )
        return parts[4]

    def transitions(self, actor_id: str) -> str:
        """``steady/{run}/actor/{actor}/transitions``: the actor puts TransitionBatch messages here."""
        return f"{self.prefix}/actor/{_check_id(actor_id, 'actor id')}/transitions"

    def transitions_any(self) -> str:
        """``steady/{run}/actor/*/transitions``: the learner subscribes to every actor's batches."""
        return f"{self.prefix}/actor/*/transitions"

    def episodes(self, actor_id: str) -> str:
        """``steady/{run}/actor/{actor}/episodes``: the actor puts EpisodeReport messages here."""
        return f"{self.prefix}/actor/{_check_id(actor_id, 'actor id')}/episodes"

    def episodes_any(self) -> str:
        """``steady/{run}/actor/*/episodes``: subscribers to every actor's episode reports."""
        return f"{self.prefix}/actor/*/episodes"

    def ack(self, actor_id: str) -> str:
        """``steady/{run}/actor/{actor}/ack``: the learner puts BatchAck messages here for that actor."""
        return f"{self.prefix}/actor/{_check_id(actor_id, 'actor id')}/ack"

    def credit(self, actor_id: str) -> str:
        """``steady/{run}/actor/{actor}/credit``: the learner puts Credit messages here for that actor."""
        return f"{self.prefix}/actor/{_check_id(actor_id, 'actor id')}/credit"

    def weights(self) -> str:
        """``steady/{run}/weights``: the learner publishes PolicyWeights; actors subscribe."""
        return f"{self.prefix}/weights"

    def weights_latest(self) -> str:
        """``steady/{run}/learner/weights``: the learner's queryable answering the newest PolicyWeights."""
        return f"{self.prefix}/learner/weights"

    def commands(self) -> str:
        """``steady/{run}/command``: lifecycle Command messages to all actors of the run."""
        return f"{self.prefix}/command"

    def actor_alive(self, actor_id: str) -> str:
        """``steady/{run}/alive/actor/{actor}``: the actor's liveliness token."""
        return f"{self.prefix}/alive/actor/{_check_id(actor_id, 'actor id')}"

    def actors_alive_any(self) -> str:
        """``steady/{run}/alive/actor/*``: matches every actor's liveliness token."""
        return f"{self.prefix}/alive/actor/*"

    def learner_status(self) -> str:
        """``steady/{run}/learner/status``: the learner publishes LearnerStatus; monitors subscribe."""
        return f"{self.prefix}/learner/status"

    def learner_alive(self) -> str:
        """``steady/{run}/alive/learner``: the learner's liveliness token."""
        return f"{self.prefix}/alive/learner"

    def actor_from_key(self, key: str) -> str:
        """Return the actor id in one of this run's transitions or episodes keys.

        ``key`` is the concrete key of a received sample (``str(sample.key_expr)``). Raises
        ``ValueError`` if it is not ``steady/{run}/actor/{actor}/transitions`` or ``.../episodes``
        for this run with a valid actor id.
        """
        parts = str(key).split("/")
        if (
            len(parts) != 5
            or parts[0] != ROOT
            or parts[1] != self.run_id
            or parts[2] != "actor"
            or parts[4] not in _ACTOR_STREAMS
            or not is_valid_id(parts[3])
        ):
            raise ValueError(
                f"{key!r} is not an actor key of run {self.run_id!r} "
                f"(expected {self.prefix}/actor/<actor id>/transitions or .../episodes)"
            )
        return parts[3]

    def actor_from_alive_key(self, key: str) -> str:
        """Return the actor id in one of this run's ``steady/{run}/alive/actor/{actor}`` keys.

        Raises ``ValueError`` for any other key.
        """
        parts = str(key).split("/")
        if (
            len(parts) != 5
            or parts[0] != ROOT
            or parts[1] != self.run_id
            or parts[2:4] != ["alive", "actor"]
            or not is_valid_id(parts[4])
        ):
            raise ValueError(
                f"{key!r} is not an actor liveliness key of run {self.run_id!r} "
                f"(expected {self.prefix}/alive/actor/<actor id>)"
            )
        return parts[4]
