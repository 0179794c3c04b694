"""The learner's algorithm seam: what SAC and on-policy PPO/A2C do differently.

`service.Learner` owns what every run shares (Zenoh session, inbox, write-ahead log and spill, acks,
status, commands, liveliness, episode records, the summary, `state.json`, weights versions and their
publication). An `Algorithm` owns the SB3 model and everything that depends on how it learns: where
stored batches go (a replay buffer, a rollout collector), when it trains and publishes, what it
exports to the actors, what it adds to a checkpoint, and how many env steps count toward the budget.

Every method is called on the learner's main thread, except `hello_fields` and `refusal`, which the
inbox thread calls while answering a hello: they must only read what does not change during the run.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from steady_shared.protocol.messages import ActorHello, BoxSpace, TransitionBatch, refusal_for_algorithm

Count = Callable[[str, int], None]
"""Adds to one of the run's counters (shown in status, saved with checkpoints): `count(name, n)`."""

INTERVENED_COUNTER = "interventions/steps"
"""Stored transitions an intervention source commanded instead of the policy."""


class Algorithm(ABC):
    """One run's learning algorithm, driven by `service.Learner` (docs/architecture.md, "The algorithm
    seam")."""

    name: str
    """"sac", "ppo" or "a2c" (also `HelloReply.algorithm` and `state.json`'s `algorithm`)."""
    grants_credit: bool = False
    """True: the learner grants its actors training credit (`steady_learner.credit`) when
    `caught_up`; False: the algorithm paces its actors itself (PPO/A2C's rounds)."""
    actions_in_space: bool = True
    """True: a batch's actions must lie in the action space (SAC stores squashed actions). False: they
    only need to be finite and within `max_abs_action` (PPO/A2C store the unclipped samples)."""

    def __init__(self) -> None:
        self.count: Count = lambda name, amount: None
        """Set by the Learner to its counters before any other call."""

    # -- what the run is -------------------------------------------------------------------------
    @property
    @abstractmethod
    def model(self) -> BaseAlgorithm | None:
        """The SB3 model once built or restored (the Learner uses its logger, `_n_updates`,
        `ep_info_buffer` and `_episode_num`); None before."""

    @property
    @abstractmethod
    def total_timesteps(self) -> int:
        """The run's budget in env steps (the hyperparameters' n_timesteps)."""

    @property
    @abstractmethod
    def num_timesteps(self) -> int:
        """Env steps that count toward the budget so far (SAC: stored in the buffer; on-policy: in
        the rounds trained on)."""

    @abstractmethod
    def hyperparams(self) -> dict[str, Any]:
        """The run's hyperparameters as a plain mapping (written to `state.json`)."""

    @abstractmethod
    def hello_fields(self) -> dict[str, Any]:
        """HelloReply fields this algorithm decides: learning_starts, use_sde_at_warmup,
        sde_sample_freq, algorithm, rollout_steps."""

    def refusal(self, hello: ActorHello) -> str:
        """Why this algorithm refuses an otherwise valid hello ("" if it does not). Default: a PPO or
        A2C run refuses actors older than protocol version 4 (`refusal_for_algorithm`)."""
        return refusal_for_algorithm(hello, self.name)

    # -- model -----------------------------------------------------------------------------------
    @abstractmethod
    def build(self, observation_space: BoxSpace, action_space: BoxSpace) -> None:
        """Build a fresh model for the spaces the first actor (or the write-ahead log) fixed."""

    @abstractmethod
    def saved_spaces(self, directory: Path) -> tuple[BoxSpace, BoxSpace]:
        """The observation and action spaces of the model checkpointed in `directory`."""

    @abstractmethod
    def restore(
        self,
        directory: Path,
        observation_space: BoxSpace,
        action_space: BoxSpace,
        state: dict[str, Any],
        num_timesteps: int,
    ) -> None:
        """Load the model (and buffer) from `directory`; `state` is what `save` returned then and
        `num_timesteps` the step count saved with it."""

    @abstractmethod
    def save(self, directory: Path) -> dict[str, Any]:
        """Write the model (and buffer) files into `directory` (model zip under `checkpoint.MODEL`,
        each file under a temporary name renamed into place); return the JSON-able state `restore`
        needs besides them."""

    def settled_position(self, drained: int) -> int:
        """The write-ahead log position the saved state includes everything up to, given `drained`,
        the position of the last batch passed to `add`. Records after it are replayed through `add`
        after a restart and may be deleted only up to it. Default: everything added is saved."""
        return drained

    # -- data and training -----------------------------------------------------------------------
    @abstractmethod
    def add(self, batch: TransitionBatch, position: int) -> int:
        """Take a stored batch (`position`: its write-ahead log position); return how many of its
        transitions went in (0 if none, e.g. past the budget; the caller only uses it to tell idle)."""

    @abstractmethod
    def train(self, now: float) -> bool:
        """Do a bounded piece of training if any is due (never while the run is paused: the Learner
        does not call it then); True if it did some."""

    @abstractmethod
    def budget_reached(self) -> bool:
        """True once no more data is needed: `num_timesteps >= total_timesteps`."""

    @abstractmethod
    def work_left(self) -> bool:
        """True while training is still owed for data already taken. After the budget (or a stop),
        the Learner publishes the final weights and exits only once this is False."""

    def caught_up(self) -> bool:
        """True when every gradient step owed for the data taken is done and published (the
        training credit moves then). Default: no work left."""
        return not self.work_left()

    @abstractmethod
    def publish_due(self, now: float) -> bool:
        """Before the budget: True when new weights should go out now."""

    @abstractmethod
    def export(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The weights for PolicyWeights: float32 arrays and the config mapping."""

    @abstractmethod
    def on_published(self, version: int, now: float) -> None:
        """Weights `version` (what `export` just returned) went out; the next round/update counts
        from here."""

    @abstractmethod
    def metrics(self) -> dict[str, float]:
        """Training metrics for status and the summary (train/*, learner/*, rollout/* of the algorithm)."""
