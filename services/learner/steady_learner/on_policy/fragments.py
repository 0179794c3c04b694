"""Collecting one on-policy round: every worker's rollout of the current weights version.

A fragment is the batches of one (actor_id, incarnation, policy_version) with contiguous ``seq``; it
is complete when it holds exactly ``rollout_steps`` transitions. `FragmentCollector` keeps at most one
open fragment per actor, for the current version only, and decides when a round is ready
(docs/architecture.md, "On-policy rounds"):

- a batch of another version is never kept: ``rollout/stale`` += its transitions;
- a ``seq`` gap or a new incarnation while a fragment is open drops that fragment whole
  (``rollout/incomplete`` += 1); the rest of that rollout is then ignored;
- more than ``rollout_steps`` transitions for one (actor, version): ``rollout/oversized`` += 1, dropped;
- the round is ready with ``n_workers`` complete fragments, or, once ``rollout_timeout_s`` has passed
  since the first fragment completed (0: never), with at least ``min_workers``; each worker missing
  then counts ``rollout/stragglers`` += 1;
- with more complete fragments than ``n_workers`` (more training actors than the run's workers), the
  first ``n_workers`` completed are trained on and the others counted ``rollout/surplus``;
- at most ``n_workers + SPARE_FRAGMENTS`` fragments are open at once; a batch that would open one more
  is dropped (``rollout/refused`` += 1), so no actor can grow the collector without bound.

Those fragment counters count events; ``rollout/dropped_transitions`` counts the transitions of the
current version they cost: every transition of a batch of the current version that will never be
trained on, at the moment that is decided (its fragment dropped as incomplete or oversized, its batch
refused or ignored as the rest of a dropped rollout, its fragment still open or surplus when the round
is taken). So every transition `add` received is trained on (a `Round`), in ``rollout/stale``, in
``rollout/dropped_transitions``, or still held (`held_transitions`).

Per worker (for the api's workers listing), for at most ``MAX_COUNTED_WORKERS`` actor ids:
``worker/{actor}/fragments`` (its fragments trained on), ``worker/{actor}/stale`` (its transitions of
another version), ``worker/{actor}/dropped`` (its share of ``rollout/dropped_transitions``) and
``worker/{actor}/stragglers`` (rounds trained without a fragment of a worker that has sent batches in
this run).

Time is passed in (``now``, seconds on any monotonic clock); nothing here sleeps or reads a clock.
Batches reach it already in sequence per actor (`ingest.Ingest` refuses duplicates and implausible
numbers), so a gap here means batches were lost or refused in between.
"""

from __future__ import annotations

from collections import Counter, OrderedDict
from dataclasses import dataclass, field

import numpy as np
from steady_shared.params.run import ROLLOUT_TIMEOUT_S
from steady_shared.protocol.messages import TransitionBatch

__all__ = ["SPARE_FRAGMENTS", "Fragment", "FragmentCollector", "Round"]

SPARE_FRAGMENTS = 4
"""Open fragments allowed beyond ``n_workers`` (a restarted worker's new fragment while its old one
is still open, a spare worker)."""

MAX_REMEMBERED_WORKERS = 1024
"""Most actor ids whose last episode flag is remembered (the ingest admits at most 256)."""

WORKER_COUNTERS = ("fragments", "stragglers", "stale", "dropped")
"""Per-worker counters, named ``worker/{actor}/{name}``."""

MAX_COUNTED_WORKERS = 256
"""Most actor ids with per-worker counters (the status message stays bounded)."""

COUNTERS = (
    "rollout/stale",
    "rollout/incomplete",
    "rollout/oversized",
    "rollout/stragglers",
    "rollout/refused",
    "rollout/surplus",
    "rollout/dropped_transitions",
)


@dataclass(frozen=True, eq=False)
class Fragment:
    """One worker's complete rollout of one version, as ``[rollout_steps, ...]`` arrays."""

    actor_id: str
    incarnation: int
    version: int
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episode_start: bool
    """Whether the first transition starts an episode (SB3's ``episode_starts`` of its first step)."""
    intervened: np.ndarray
    """``[rollout_steps]`` bool: the steps an intervention source commanded."""

    @property
    def size(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def last_done(self) -> bool:
        return bool(self.terminated[-1] or self.truncated[-1])


@dataclass(frozen=True)
class Round:
    """The fragments one update trains on (ordered by actor id) and the workers missing from it."""

    version: int
    fragments: list[Fragment]
    stragglers: int

    @property
    def transitions(self) -> int:
        return sum(f.size for f in self.fragments)


@dataclass
class _Open:
    incarnation: int
    next_seq: int
    episode_start: bool
    batches: list[TransitionBatch] = field(default_factory=list)
    transitions: int = 0


class FragmentCollector:
    """Builds rounds of complete fragments for the current weights version (see the module docstring)."""

    def __init__(
        self,
        *,
        rollout_steps: int,
        n_workers: int,
        min_workers: int = 0,
        rollout_timeout_s: float = ROLLOUT_TIMEOUT_S,
    ) -> None:
        if rollout_steps < 1:
            raise ValueError(f"rollout_steps must be >= 1, got {rollout_steps}")
        if n_workers < 1:
            raise ValueError(f"n_workers must be >= 1, got {n_workers}")
        if not 0 <= min_workers <= n_workers:
            raise ValueError(f"min_workers must be in [0, n_workers={n_workers}] (0: all), got {min_workers}")
        if not (rollout_timeout_s >= 0 and np.isfinite(rollout_timeout_s)):
            raise ValueError(
                f"rollout_timeout_s must be finite and >= 0 (0: wait forever), got {rollout_timeout_s}"
            )
        self.rollout_steps = rollout_steps
        self.n_workers = n_workers
        self.min_workers = min_workers or n_workers
        self.rollout_timeout_s = float(rollout_timeout_s)
        self.max_open = n_workers + SPARE_FRAGMENTS
        self.version: int | None = None
        """The version fragments are collected for (None: between rounds, everything is stale)."""
        self.counters: Counter[str] = Counter({name: 0 for name in COUNTERS})
        self._open: dict[str, _Open] = {}
        self._complete: dict[str, Fragment] = {}
        self._spoiled: set[tuple[str, int]] = set()
        """(actor, incarnation) whose fragment of this version was dropped: the rest is ignored."""
        self._first_complete_at: float | None = None
        self._last_done: OrderedDict[str, tuple[int, bool]] = OrderedDict()
        """actor -> (incarnation, done flag of its last transition received)."""
        self._counted: set[str] = set()
        """Actor ids with per-worker counters (at most MAX_COUNTED_WORKERS)."""

    # -- rounds ----------------------------------------------------------------------------------
    def open_round(self, version: int) -> None:
        """Start collecting fragments of ``version`` (call when it is published); whatever the previous
        round still held (nothing, once `take_round` closed it) is dropped and counted."""
        self._drop_held()
        self.version = version

    def round_ready(self, now: float) -> bool:
        """Whether `take_round` should be called now (all workers in, or the straggler deadline)."""
        complete = len(self._complete)
        if self.version is None or complete == 0:
            return False
        if complete >= self.n_workers:
            return True
        assert self._first_complete_at is not None
        late = self.rollout_timeout_s > 0 and now - self._first_complete_at >= self.rollout_timeout_s
        return late and complete >= self.min_workers

    def deadline(self) -> float | None:
        """When the straggler deadline of this round passes (None: no fragment complete yet, or no
        timeout)."""
        if self._first_complete_at is None or self.rollout_timeout_s == 0:
            return None
        return self._first_complete_at + self.rollout_timeout_s

    def take_round(self) -> Round:
        """The complete fragments (at most ``n_workers``, first completed first, ordered by actor id);
        closes the round: everything that arrives until the next `open_round` is stale."""
        if self.version is None:
            raise RuntimeError("no round is open")
        complete = list(self._complete.values())
        chosen = sorted(complete[: self.n_workers], key=lambda f: f.actor_id)
        stragglers = self.n_workers - len(chosen)
        self.counters["rollout/stragglers"] += stragglers
        self.counters["rollout/surplus"] += len(complete) - len(chosen)
        in_round = {f.actor_id for f in complete}
        for fragment in chosen:
            self._count_worker(fragment.actor_id, "fragments", 1)
            del self._complete[fragment.actor_id]
        for actor in self._counted - in_round:
            self._count_worker(actor, "stragglers", 1)
        taken = Round(self.version, chosen, stragglers)
        self.version = None
        self._drop_held()  # open fragments (partial at the deadline) and surplus complete ones
        return taken

    # -- batches ---------------------------------------------------------------------------------
    def add(self, batch: TransitionBatch, now: float) -> None:
        """Take one stored batch of a training worker."""
        actor = batch.actor_id
        episode_start = self._done_before(actor, batch.incarnation)
        self._remember_done(actor, batch.incarnation, bool(batch.terminated[-1] or batch.truncated[-1]))
        self._count_worker(actor, "stale", 0)  # a worker that has sent batches is counted from now on
        if self.version is None or batch.policy_version != self.version:
            self.counters["rollout/stale"] += batch.size
            self._count_worker(actor, "stale", batch.size)
            return
        if (actor, batch.incarnation) in self._spoiled:
            self._count_dropped(actor, batch.size)
            return
        if actor in self._complete:
            if self._complete[actor].incarnation == batch.incarnation:
                self._drop(actor, batch.incarnation, "rollout/oversized", batch.size)
                return
            # a restarted worker: its earlier complete fragment stays as the one it contributes
            self._spoiled.add((actor, batch.incarnation))
            self._count_dropped(actor, batch.size)
            return
        fragment = self._open.get(actor)
        if fragment is not None and (
            fragment.incarnation != batch.incarnation or batch.seq != fragment.next_seq
        ):
            same = fragment.incarnation == batch.incarnation
            self._drop(actor, fragment.incarnation, "rollout/incomplete", batch.size if same else 0)
            if same:
                return
            fragment = None
        if fragment is None:
            if len(self._open) + len(self._complete) >= self.max_open:
                self.counters["rollout/refused"] += 1
                self._spoiled.add((actor, batch.incarnation))
                self._count_dropped(actor, batch.size)
                return
            fragment = self._open[actor] = _Open(batch.incarnation, batch.seq, episode_start)
        fragment.batches.append(batch)
        fragment.transitions += batch.size
        fragment.next_seq = batch.seq + 1
        if fragment.transitions > self.rollout_steps:
            self._drop(actor, batch.incarnation, "rollout/oversized")
        elif fragment.transitions == self.rollout_steps:
            del self._open[actor]
            self._complete[actor] = _join(actor, self.version, fragment)
            if self._first_complete_at is None:
                self._first_complete_at = now

    def _drop(self, actor: str, incarnation: int, counter: str, also: int = 0) -> None:
        """Drop the actor's fragment whole (``counter`` += 1) and ignore the rest of that rollout; its
        transitions, and ``also`` of a batch it did not take, are counted dropped."""
        self.counters[counter] += 1
        held = 0
        if (open_ := self._open.pop(actor, None)) is not None:
            held += open_.transitions
        if (complete := self._complete.pop(actor, None)) is not None:
            held += complete.size
        self._count_dropped(actor, held + also)
        self._spoiled.add((actor, incarnation))
        if not self._complete:
            self._first_complete_at = None

    def _drop_held(self) -> None:
        """Forget every fragment held (open or complete), counting its transitions dropped."""
        for actor, fragment in self._open.items():
            self._count_dropped(actor, fragment.transitions)
        for actor, complete in self._complete.items():
            self._count_dropped(actor, complete.size)
        self._open.clear()
        self._complete.clear()
        self._spoiled.clear()
        self._first_complete_at = None

    def _count_dropped(self, actor: str, transitions: int) -> None:
        if transitions:
            self.counters["rollout/dropped_transitions"] += transitions
            self._count_worker(actor, "dropped", transitions)

    def _count_worker(self, actor: str, what: str, amount: int) -> None:
        if actor not in self._counted:
            if len(self._counted) >= MAX_COUNTED_WORKERS:
                return
            self._counted.add(actor)
            for name in WORKER_COUNTERS:  # all of them from the first batch on: 0 means none yet
                self.counters[f"worker/{actor}/{name}"] += 0
        self.counters[f"worker/{actor}/{what}"] += amount

    # -- episode starts --------------------------------------------------------------------------
    def _done_before(self, actor: str, incarnation: int) -> bool:
        """The worker's done flag of the transition before its next batch (True if unknown or the
        worker restarted: a new incarnation starts a new episode)."""
        known = self._last_done.get(actor)
        return known is None or known[0] != incarnation or known[1]

    def _remember_done(self, actor: str, incarnation: int, done: bool) -> None:
        self._last_done[actor] = (incarnation, done)
        self._last_done.move_to_end(actor)
        while len(self._last_done) > MAX_REMEMBERED_WORKERS:
            self._last_done.popitem(last=False)

    # -- state -----------------------------------------------------------------------------------
    def open_fragments(self) -> int:
        """Fragments held now, open or complete."""
        return len(self._open) + len(self._complete)

    def held_transitions(self) -> dict[str, int]:
        """Transitions held now per actor (open and complete fragments of the current round): not
        trained on yet, and in no counter yet."""
        held = {actor: fragment.transitions for actor, fragment in self._open.items()}
        for actor, complete in self._complete.items():
            held[actor] = held.get(actor, 0) + complete.size
        return held

    def count_lost(self, held: dict[str, int]) -> None:
        """Count as dropped what a learner held when it stopped (``held_transitions`` saved with its
        checkpoint): a restarted learner never trains on it (its batches are not replayed)."""
        for actor, transitions in held.items():
            self._count_dropped(str(actor), int(transitions))

    def complete_workers(self) -> list[str]:
        return sorted(self._complete)

    def state(self) -> dict[str, list[int]]:
        """What a checkpoint keeps: each worker's ``[incarnation, last done flag]``."""
        return {actor: [incarnation, int(done)] for actor, (incarnation, done) in self._last_done.items()}

    def restore(self, state: dict[str, list[int]], counters: dict[str, int] | None = None) -> None:
        """Reload `state` and the rollout counters of a checkpoint."""
        self._last_done = OrderedDict((str(a), (int(v[0]), bool(v[1]))) for a, v in state.items())
        for name, value in (counters or {}).items():
            if name in COUNTERS:
                self.counters[name] = int(value)


def _join(actor: str, version: int, fragment: _Open) -> Fragment:
    batches = fragment.batches
    return Fragment(
        actor_id=actor,
        incarnation=fragment.incarnation,
        version=version,
        observations=np.concatenate([b.observations for b in batches]),
        actions=np.concatenate([b.actions for b in batches]),
        rewards=np.concatenate([b.rewards for b in batches]),
        next_observations=np.concatenate([b.next_observations for b in batches]),
        terminated=np.concatenate([b.terminated for b in batches]),
        truncated=np.concatenate([b.truncated for b in batches]),
        episode_start=fragment.episode_start,
        intervened=np.concatenate([b.intervened_mask for b in batches]),
    )
