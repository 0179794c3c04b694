"""Typed messages of Steady's wire protocol (schema version 7, which also reads versions 2 to 6).

Every message is a frozen dataclass, and this is the only place its fields are declared: each field
carries its wire rule (range, dtype, shape, finiteness, id syntax; see
:mod:`steady_shared.protocol.schema`) and, if a later schema version added it, the version.
:mod:`steady_shared.protocol.codec` derives ``decode``'s and
``encode``'s validation from these declarations. ``docs/protocol.md`` describes the byte-level format.

Arrays are numpy arrays. Messages that carry arrays compare equal when every scalar field is equal and
every array has the same dtype, shape and values; they are not hashable.
"""

from __future__ import annotations

import re
from dataclasses import MISSING, dataclass, field, fields
from typing import Annotated, Any, TypeAlias

import numpy as np

from steady_shared.params import run as run_options
from steady_shared.protocol.schema import (
    UINT32_MAX,
    Array,
    ArrayMap,
    Flag,
    Float,
    FloatMap,
    Id,
    Int,
    IntMap,
    OneOf,
    Since,
    Space,
    Text,
    ValueMap,
    constraints,
)

SCHEMA_VERSION = 7
"""Newest version of the wire schema this package speaks; every encoded message carries one as ``"v"``."""

OLDEST_SCHEMA_VERSION = 2
"""Oldest version still read. A version-``n`` message is a newest-version message without the fields
that later versions added (declared ``Since(m)``, ``m > n``; see :data:`ADDED_IN`): they take their
defaults. ``encode`` writes the lowest version that carries a message, so a message whose added fields
hold their defaults stays byte-identical to what the older version wrote and an older peer keeps
reading it."""

ON_POLICY_VERSION = 4
"""First schema version with on-policy (PPO / A2C) workers: ``HelloReply.algorithm`` and
``rollout_steps``, ``ActorHello.protocol``."""

CREDIT_VERSION = 5
"""First schema version with the learner's training credit: :class:`Credit`, ``HelloReply.grants_credit``
and ``max_lead_steps``, ``EpisodeReport.lead_wait_s``, ``lead_steps`` and ``cut``, the ``evaluate``
command with ``Command.episodes`` and ``weights_version``."""

FRESH_COMMANDS_VERSION = 6
"""First schema version with fresh commands: ``Command.issuer``, ``issuer_epoch``, ``issuer_seq`` and
``sent_at`` (:mod:`steady_shared.protocol.freshness`), ``HelloReply.fresh_commands``."""

INTERVENTION_VERSION = 7
"""First schema version with human interventions: ``TransitionBatch.intervened``,
``EpisodeReport.intervened_steps``, ``HelloReply.takes_interventions``."""

INCARNATION_MAX = 2**63 - 1
"""Largest ``incarnation`` (an actor draws one in ``[1, INCARNATION_MAX]``; 0 means "none", version 2)."""

ID_PATTERN = r"^(?!\.+$)[A-Za-z0-9_.-]{1,64}$"
"""Syntax of run ids and actor ids (also used for ``ActorHello.exploration``): 1 to 64 ASCII letters,
digits, ``_``, ``.`` and ``-``, not only dots (ids name folders, and ``.`` or ``..`` would climb)."""

_ID_RE = re.compile(r"(?!\.+$)[A-Za-z0-9_.-]{1,64}")

COMMANDS: frozenset[str] = frozenset({"stop", "pause", "resume", "estop", "reseed", "evaluate"})
"""Values allowed in ``Command.command``: ``stop`` (finish: actors stop stepping and leave), ``pause`` /
``resume`` (actors hold a safe action and wait / go on), ``estop`` (emergency stop: hold the safe
action now and stop stepping for good), ``reseed`` (restart the noise stream from ``Command.seed``),
``evaluate`` (version 5, from the learner to one actor: the run's final evaluation, see
:class:`Command`)."""

FINAL_EVAL_EPISODES_MAX = 10_000
"""Most episodes one ``evaluate`` command asks for."""

ROLES: frozenset[str] = frozenset({"train", "eval"})
"""Values allowed in ``ActorHello.role``: a training actor sends transitions; an evaluation actor only
runs deterministic evaluation episodes and reports them."""

ALGORITHMS: frozenset[str] = frozenset(run_options.ALGORITHMS)
"""Values allowed in ``HelloReply.algorithm``: the run's learning algorithm (sac, ppo, a2c)."""

ON_POLICY_ALGORITHMS: frozenset[str] = frozenset(run_options.ON_POLICY)
"""The algorithms whose training actors run synchronous rollouts of ``HelloReply.rollout_steps``."""

ParamValue: TypeAlias = str | int | float | bool
"""Type of a value in ``HelloReply.exploration_params``."""

ConfigValue: TypeAlias = str | int | float | bool | list[int]
"""Type of a value in ``PolicyWeights.config``."""

# Field types shared by several messages (the constraint travels with the type).
_Id = Annotated[str, Id()]
_Text = Annotated[str, Text()]
_Flag = Annotated[bool, Flag()]
_Count = Annotated[int, Int(0)]  # 0 <= x <= 2**63 - 1
_Version = Annotated[int, Int(-1)]  # -1: none
_Seed = Annotated[int, Int(0, UINT32_MAX)]
_SampleFreq = Annotated[int, Int(-1)]
_Finite = Annotated[float, Float()]
_NonNegative = Annotated[float, Float(0.0)]
_Rows = Annotated[np.ndarray, Array("float32", min_ndim=1)]  # [n, *shape]
_Column = Annotated[np.ndarray, Array("float32", ndim=1)]  # [n]
_Flags = Annotated[np.ndarray, Array("bool", ndim=1)]  # [n]
_IncarnationV3 = Annotated[int, Int(0, INCARNATION_MAX), Since(3)]
_AtLeastV4 = Since(ON_POLICY_VERSION)
_AtLeastV5 = Since(CREDIT_VERSION)
_AtLeastV6 = Since(FRESH_COMMANDS_VERSION)
_AtLeastV7 = Since(INTERVENTION_VERSION)


def is_valid_id(value: object) -> bool:
    """Return True if ``value`` is a str matching :data:`ID_PATTERN` (``re.fullmatch``, no newline)."""
    return isinstance(value, str) and _ID_RE.fullmatch(value) is not None


def _values_equal(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and bool(np.array_equal(a, b))
        )
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_values_equal(a[k], b[k]) for k in a)
    return bool(a == b)


def _dataclass_equal(a: object, b: object) -> bool:
    return type(a) is type(b) and all(
        _values_equal(getattr(a, f.name), getattr(b, f.name))
        for f in fields(a)  # type: ignore[arg-type]
    )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class BoxSpace:
    """A box-shaped space: element-wise bounds ``low <= x <= high``.

    ``low`` and ``high`` are float32 arrays of the same shape. Bounds may be ``-inf``/``+inf`` (an
    unbounded observation, e.g. HalfCheetah's ``Box(-inf, inf, (26,))``) but never NaN, and
    ``low <= high`` everywhere. The constructor checks this and raises ``ValueError``; use
    :meth:`BoxSpace.of` to build one from any array-like bounds.
    """

    low: np.ndarray
    high: np.ndarray

    def __post_init__(self) -> None:
        for name in ("low", "high"):
            value = getattr(self, name)
            if not isinstance(value, np.ndarray) or value.dtype != np.float32:
                got = value.dtype if isinstance(value, np.ndarray) else type(value).__name__
                raise ValueError(f"BoxSpace.{name} must be a float32 numpy array, got {got}")
        if self.low.shape != self.high.shape:
            raise ValueError(f"BoxSpace bounds differ in shape: low {self.low.shape}, high {self.high.shape}")
        if np.isnan(self.low).any() or np.isnan(self.high).any():
            raise ValueError("BoxSpace bounds must not be NaN")
        if (self.low > self.high).any():
            raise ValueError(f"BoxSpace has low > high at {int((self.low > self.high).sum())} position(s)")

    @classmethod
    def of(cls, low: Any, high: Any) -> BoxSpace:
        """Build a space from array-likes (e.g. a gymnasium ``Box``'s ``low`` and ``high``).

        The bounds are copied, converted to float32 (values beyond float32's range become +-inf) and
        made read-only, then checked as in the constructor (``ValueError`` on NaN, shape mismatch or
        ``low > high``).
        """
        with np.errstate(over="ignore"):
            lo = np.array(low, dtype=np.float32, copy=True)
            hi = np.array(high, dtype=np.float32, copy=True)
        lo.flags.writeable = False
        hi.flags.writeable = False
        return cls(low=lo, high=hi)

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of one element of the space."""
        return tuple(self.low.shape)

    def __eq__(self, other: object) -> bool:
        return _dataclass_equal(self, other)


@dataclass(frozen=True, slots=True, kw_only=True)
class ActorHello:
    """Sent by an actor when it joins a run (payload of the Zenoh get on ``Keys.hello()``).

    ``control_hz`` is the actor's control rate in Hz (>= 0; 0 means unpaced, as fast as possible).
    ``exploration`` names the exploration strategy the actor asks for (a token with the id syntax;
    ``"auto"`` follows the run's strategy, anything else must equal it). ``sde_sample_freq`` (>= -1)
    follows stable-baselines3 (> 0: resample the noise every ``sde_sample_freq`` steps; 0: the run's
    setting). ``seed`` is the actor's noise seed, 0 <= seed < 2**32. ``role`` is one of :data:`ROLES`.

    Version 3 (end-to-end delivery): ``incarnation`` (0 <= incarnation <= :data:`INCARNATION_MAX`)
    names this run of the actor's sequence numbers; an actor that restarts without its spool draws a
    new one and counts ``seq`` from 0 again, one that restarts with its spool keeps it. 0 means the
    actor does not resend (a version-2 actor): the learner then counts gaps as lost at once.
    ``resend_window`` (>= 0) is the most batches the actor holds for resending; the learner refuses
    as implausible a batch that claims to hold more (``seq - oldest_held > resend_window``, when the
    window is > 0).

    Version 4 (on-policy workers): ``protocol`` (>= 0) is the newest schema version the actor speaks;
    an actor that sends 4 or more can load actor-critic weights and run the synchronous rollouts of a
    PPO or A2C run (see :class:`HelloReply`). 0: not said (a version-2 or version-3 actor, which
    cannot): :attr:`on_policy_capable` and :func:`refusal_for_algorithm` tell the learner.
    """

    run_id: _Id
    actor_id: _Id
    observation_space: Annotated[BoxSpace, Space()]
    action_space: Annotated[BoxSpace, Space()]
    control_hz: _NonNegative
    exploration: _Id
    sde_sample_freq: _SampleFreq
    seed: _Seed
    role: Annotated[str, OneOf(ROLES, "role")] = "train"
    incarnation: _IncarnationV3 = 0
    resend_window: Annotated[int, Int(0), Since(3)] = 0
    protocol: Annotated[int, Int(0), _AtLeastV4] = 0

    @property
    def on_policy_capable(self) -> bool:
        """True if the actor speaks :data:`ON_POLICY_VERSION` or later, so it can join a PPO/A2C run."""
        return self.protocol >= ON_POLICY_VERSION


@dataclass(frozen=True, slots=True, kw_only=True)
class HelloReply:
    """The learner's answer to an :class:`ActorHello`.

    ``reason`` is ``""`` when ``accepted`` and a non-empty explanation otherwise; a refused actor must not
    send transitions. ``weights_version`` is the newest ``PolicyWeights.version`` the learner has
    published, or -1 if none yet. The last three fields carry the run's warm-up settings:
    ``learning_starts`` (>= 0) is the number of environment steps of warm-up before training starts,
    ``use_sde_at_warmup`` whether warm-up actions come from the gSDE policy instead of uniform random
    actions, and ``sde_sample_freq`` (>= -1) the run's noise resampling frequency. ``exploration`` is the
    run's exploration strategy (see ``steady_actor.control.explorers``) and ``exploration_params`` its
    parameters (str keys; str, int, float or bool values). ``eval_every_steps`` (>= 0, 0: none) and
    ``eval_episodes`` (>= 1) are the run's evaluation protocol: ``eval_episodes`` deterministic episodes
    each time the run passes a multiple of ``eval_every_steps`` steps.

    Version 3: ``incarnation`` echoes the hello's, and ``acked_seq`` (>= 0) is the next batch sequence
    number the learner expects from that incarnation: every batch below it is stored durably, so the
    actor forgets those and resends from ``acked_seq``. Both are 0 in a reply to a version-2 hello.

    Version 4: ``algorithm`` (one of :data:`ALGORITHMS`, default ``"sac"``) is the run's learning
    algorithm, and ``rollout_steps`` (>= 0) the ``n_steps`` of a PPO or A2C run: a training actor
    collects exactly that many transitions with each weights version, then waits for the next one.
    ``rollout_steps`` is 0 for ``"sac"`` and >= 1 in an accepted ``"ppo"`` / ``"a2c"`` reply. A SAC
    reply keeps the defaults and so is written as version 2 or 3, as before; a refusal should keep
    them too, so that an actor of any version can read it.

    Version 5 (training credit): ``grants_credit`` is True when the learner sends this actor
    :class:`Credit` messages, and ``max_lead_steps`` (>= 0, 0: no limit) is how many of its own env
    steps the actor may take beyond those the learner has trained on and published weights for (see
    :class:`Credit`). A learner sets them only in a reply to an actor that said ``protocol`` >= 5, so
    an older actor keeps reading the reply.

    Version 7: ``takes_interventions`` is True when the learner stores which steps were intervened
    (``TransitionBatch.intervened``); a learner sets it only in a reply to an actor that said
    ``protocol`` >= 7. An actor told nothing sends intervened steps as ordinary ones.
    """

    run_id: _Id
    actor_id: _Id
    accepted: _Flag
    reason: _Text
    weights_version: _Version
    learning_starts: _Count
    use_sde_at_warmup: _Flag
    sde_sample_freq: _SampleFreq
    exploration: _Id = "gsde"
    exploration_params: Annotated[dict[str, ParamValue], ValueMap(lists=False)] = field(default_factory=dict)
    eval_every_steps: _Count = 0
    eval_episodes: Annotated[int, Int(1)] = 1
    incarnation: _IncarnationV3 = 0
    acked_seq: Annotated[int, Int(0), Since(3)] = 0
    algorithm: Annotated[str, OneOf(ALGORITHMS, "algorithm"), _AtLeastV4] = "sac"
    rollout_steps: Annotated[int, Int(0), _AtLeastV4] = 0
    grants_credit: Annotated[bool, Flag(), _AtLeastV5] = False
    max_lead_steps: Annotated[int, Int(0), _AtLeastV5] = 0
    fresh_commands: Annotated[bool, Flag(), _AtLeastV6] = False
    takes_interventions: Annotated[bool, Flag(), _AtLeastV7] = False


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class TransitionBatch:
    """``n >= 1`` consecutive transitions collected by one actor.

    ``observations`` and ``next_observations`` are float32 ``[n, *obs_shape]``; ``actions`` float32
    ``[n, *act_shape]`` in environment units; ``rewards`` float32 ``[n]``; ``terminated`` and
    ``truncated`` bool ``[n]``. ``seq`` counts this actor's batches from 0 (+1 per batch);
    ``policy_version`` is the ``PolicyWeights.version`` that chose the actions, or -1 for warm-up random
    actions.

    Version 3: ``incarnation`` is the sending actor's (see :class:`ActorHello`; 0: version 2), and
    ``oldest_held`` (-1 <= oldest_held <= seq) the oldest sequence number the actor still holds for
    resending: numbers below it that the learner has not received are gone for good (the learner
    counts them lost, the actor counts them dropped). -1 (version 2): the actor resends nothing.

    Version 7: ``intervened`` is bool ``[n]``, True where a human (or another intervention source)
    overrode the policy and ``actions`` holds what it commanded instead; ``None`` (nil, or absent
    from an older message) when no step of the batch was intervened. An actor sends it only to a
    learner whose hello reply said ``takes_interventions``.
    """

    run_id: _Id
    actor_id: _Id
    seq: _Count
    policy_version: _Version
    observations: _Rows
    actions: _Rows
    rewards: _Column
    next_observations: _Rows
    terminated: _Flags
    truncated: _Flags
    incarnation: _IncarnationV3 = 0
    oldest_held: Annotated[int, Int(-1), Since(3)] = -1
    intervened: Annotated[np.ndarray | None, Array("bool", ndim=1, optional=True), _AtLeastV7] = None

    @property
    def size(self) -> int:
        """Number of transitions ``n``."""
        return int(self.rewards.shape[0])

    @property
    def intervened_mask(self) -> np.ndarray:
        """``intervened``, or all False when the batch carries none."""
        return np.zeros(self.size, dtype=bool) if self.intervened is None else self.intervened

    def __eq__(self, other: object) -> bool:
        return _dataclass_equal(self, other)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class PolicyWeights:
    """The actor network's parameters, published by the learner.

    ``version`` (>= 0) strictly increases with every publication of a run. ``num_timesteps`` and
    ``n_updates`` are the learner's counters when the weights were taken. ``arrays`` maps parameter
    names to float32 arrays of any shape; ``config`` is a flat dict of str/int/float/bool/list-of-int
    values whose keys are defined by the policy module.
    """

    run_id: _Id
    version: _Count
    num_timesteps: _Count
    n_updates: _Count
    arrays: Annotated[dict[str, np.ndarray], ArrayMap()]
    config: Annotated[dict[str, ConfigValue], ValueMap(lists=True)]

    def __eq__(self, other: object) -> bool:
        return _dataclass_equal(self, other)


@dataclass(frozen=True, slots=True, kw_only=True)
class EpisodeReport:
    """One per finished episode of an actor.

    ``seq`` counts this actor's episode reports from 0. ``deterministic`` is True for evaluation
    episodes (actions ``mu(s)`` only, no exploration noise). ``achieved_hz`` and ``jitter_p99_ms`` are
    the measured control rate and 99th-percentile loop jitter (0.0 when unknown); ``dropped_batches``
    counts transition batches the actor could not send.

    Smoothness and reward terms: ``mean_abs_action_diff`` is the mean over steps and action dims of
    ``|a_t - a_{t-1}|`` on actions normalised to [-1, 1] (the paper's robot table);
    ``reward_primary`` / ``reward_penalty`` split ``episode_return`` into the task reward and the
    weighted continuity penalty a reward wrapper subtracted (``reward_penalty`` 0.0 without one, and
    ``episode_return == reward_primary - reward_penalty``). ``noise_seed`` and ``noise_resamples`` are
    the actor's noise stream seed and how many noise draws (exploration matrices or perturbations) it
    has made since that seed. ``weights_timesteps`` is the learner step count of the weights that
    acted (0 during warm-up) and ``eval_at_step`` the evaluation point (a multiple of the run's
    ``eval_every_steps``) a deterministic episode belongs to, 0 when it belongs to none.

    Version 5: ``lead_wait_s`` (>= 0) is the total time this actor process has waited for training
    credit so far, and ``lead_steps`` (>= 0) the largest lead it had during the episode: its own steps
    not yet trained on by the learner when it took them (see :class:`Credit`). ``cut`` is True when
    the episode did not end by the env's own termination or truncation (a stop, pause, estop, step
    limit or non-finite input ended it): training returns count complete episodes only.

    Version 7: ``intervened_steps`` (0 <= intervened_steps <= length) is how many of the episode's
    steps an intervention source commanded instead of the policy; ``continuity_cost`` and
    ``mean_abs_action_diff`` then run over the consecutive pairs of policy steps only.
    """

    run_id: _Id
    actor_id: _Id
    seq: _Count
    policy_version: _Version
    episode: _Count
    steps_total: _Count
    length: Annotated[int, Int(1)]
    episode_return: _Finite
    continuity_cost: _NonNegative
    deterministic: _Flag
    achieved_hz: _NonNegative
    jitter_p99_ms: _NonNegative
    dropped_batches: _Count
    mean_abs_action_diff: _NonNegative = 0.0
    reward_primary: _Finite = 0.0
    reward_penalty: _Finite = 0.0
    noise_seed: _Seed = 0
    noise_resamples: _Count = 0
    weights_timesteps: _Count = 0
    eval_at_step: _Count = 0
    lead_wait_s: Annotated[float, Float(0.0), _AtLeastV5] = 0.0
    lead_steps: Annotated[int, Int(0), _AtLeastV5] = 0
    cut: Annotated[bool, Flag(), _AtLeastV5] = False
    intervened_steps: Annotated[int, Int(0), _AtLeastV7] = 0


@dataclass(frozen=True, slots=True, kw_only=True)
class Command:
    """A lifecycle command; ``command`` is one of :data:`COMMANDS`.

    ``actor_id`` is ``""`` for every actor of the run (and the learner), or one actor's id. ``seed``
    is the new noise seed of a ``reseed`` command (0 <= seed < 2**32) and -1 for every other command.

    Version 5: ``evaluate`` is the learner's request for the run's final evaluation, sent to one
    actor once the budget is reached (repeated every second until the evaluation is complete). The
    actor stops training at once; ``weights_version`` is -1 while the learner still pays the
    gradient steps it owes, then the version of the final weights: the actor installs them and
    runs ``episodes`` (>= 1 in an ``evaluate``, 0 in every other command) deterministic episodes,
    reported with ``eval_at_step`` = those weights' ``num_timesteps``, and leaves as for ``stop``.

    Version 6: a stamped command names its ``issuer`` (``api``, ``learner``), the ``issuer_epoch``
    (>= 1, drawn at random when the issuer starts), its ``issuer_seq`` in that epoch (1, 2, ...) and
    ``sent_at`` (the issuer's Unix time); an unstamped one has ``""``, 0, 0 and 0.0 (all or none). A
    receiver refuses a replayed or stale one (:mod:`steady_shared.protocol.freshness`).
    """

    run_id: _Id
    command: Annotated[str, OneOf(COMMANDS, "command")]
    reason: _Text
    actor_id: Annotated[str, Id(empty_ok=True)] = ""
    seed: Annotated[int, Int(-1, UINT32_MAX)] = -1
    episodes: Annotated[int, Int(0, FINAL_EVAL_EPISODES_MAX), _AtLeastV5] = 0
    weights_version: Annotated[int, Int(-1), _AtLeastV5] = -1
    issuer: Annotated[str, Id(empty_ok=True), _AtLeastV6] = ""
    issuer_epoch: Annotated[int, Int(0), _AtLeastV6] = 0
    issuer_seq: Annotated[int, Int(0), _AtLeastV6] = 0
    sent_at: Annotated[float, Float(0.0), _AtLeastV6] = 0.0

    @property
    def stamped(self) -> bool:
        """It carries an issuer's epoch, sequence number and time (version 6)."""
        return self.issuer_epoch > 0


@dataclass(frozen=True, slots=True, kw_only=True)
class LearnerStatus:
    """Periodic progress of the learner, for monitoring (launcher, API).

    ``seq`` counts the learner's status messages from 0. ``num_timesteps`` of ``total_timesteps``
    environment steps have been received; ``n_updates`` gradient steps done; ``weights_version`` is the
    newest published ``PolicyWeights.version`` (-1: none yet); ``episodes`` the number of training episode
    reports received. ``counters`` maps names (e.g. ``"transport/lost"``) to int64 counts and
    ``metrics`` maps names (e.g. ``"rollout/ep_rew_mean"``) to floats; a metric may be NaN or
    infinite (a diverging loss is worth reporting), unlike every other float of the protocol.
    """

    run_id: _Id
    seq: _Count
    num_timesteps: _Count
    total_timesteps: _Count
    n_updates: _Count
    weights_version: _Version
    episodes: _Count
    counters: Annotated[dict[str, int], IntMap()]
    metrics: Annotated[dict[str, float], FloatMap()]


@dataclass(frozen=True, slots=True, kw_only=True)
class BatchAck:
    """The learner's acknowledgement of one actor's batches (version 3 or later).

    Every batch of ``actor_id``'s ``incarnation`` with ``seq < next_seq`` is stored durably (written
    to the learner's write-ahead log, or refused for its content and counted): the actor forgets them.
    ``gap`` is True when the learner received a batch beyond ``next_seq`` and dropped it: the actor
    should resend from ``next_seq`` now rather than wait for its resend timeout.
    """

    run_id: _Id
    actor_id: _Id
    incarnation: Annotated[int, Int(0, INCARNATION_MAX)]
    next_seq: _Count
    gap: _Flag = False


@dataclass(frozen=True, slots=True, kw_only=True)
class Credit:
    """The learner's training credit for one actor (version 5; on ``Keys.credit(actor_id)``).

    Every batch of ``actor_id``'s ``incarnation`` with ``seq < trained_seq`` has been given to the
    algorithm, every gradient step it owes has been done, and weights with those steps are published
    (a batch refused for its content or counted lost also lies below). The actor's lead is its own
    steps in batches from ``trained_seq`` on, plus those not yet in a batch: a free-running actor
    waits while that lead exceeds ``HelloReply.max_lead_steps``, which holds the run's update-to-data
    ratio whatever the number of actors. ``trained_seq`` only grows within an incarnation: an actor
    keeps the largest it has received. The learner repeats the latest credit about twice a second.
    """

    run_id: _Id
    actor_id: _Id
    incarnation: Annotated[int, Int(0, INCARNATION_MAX)]
    trained_seq: _Count


Message: TypeAlias = (
    ActorHello
    | HelloReply
    | TransitionBatch
    | PolicyWeights
    | EpisodeReport
    | Command
    | LearnerStatus
    | BatchAck
    | Credit
)
"""Any message of the protocol."""

MESSAGE_TYPES: dict[str, type[Message]] = {
    "actor_hello": ActorHello,
    "hello_reply": HelloReply,
    "transition_batch": TransitionBatch,
    "policy_weights": PolicyWeights,
    "episode_report": EpisodeReport,
    "command": Command,
    "learner_status": LearnerStatus,
    "batch_ack": BatchAck,
    "credit": Credit,
}
"""Wire ``"type"`` name of every message class."""

TYPE_NAMES: dict[type[Message], str] = {cls: name for name, cls in MESSAGE_TYPES.items()}
"""Inverse of :data:`MESSAGE_TYPES`."""

TYPE_SINCE: dict[str, int] = {"batch_ack": 3, "credit": CREDIT_VERSION}
"""Message types a later schema version added, with that version (every other type exists in every
version read, from :data:`OLDEST_SCHEMA_VERSION` on)."""


def _added_in(version: int) -> dict[str, frozenset[str]]:
    """Fields that ``version`` added, per message type, read off their ``Since(version)`` declarations."""
    return {
        name: added
        for name, cls in MESSAGE_TYPES.items()
        if (added := frozenset(spec.name for spec in constraints(cls) if spec.since == version))
    }


def _check_since_declarations() -> None:
    for name, cls in MESSAGE_TYPES.items():
        first = TYPE_SINCE.get(name, OLDEST_SCHEMA_VERSION)
        for spec in constraints(cls):
            if spec.since is None:
                continue
            if not first < spec.since <= SCHEMA_VERSION:
                raise TypeError(
                    f"{cls.__name__}.{spec.name}: Since({spec.since}) must lie in "
                    f"{first + 1} .. {SCHEMA_VERSION}"
                )
            if spec.default is MISSING:
                raise TypeError(f"{cls.__name__}.{spec.name}: a Since field needs a plain default")


_check_since_declarations()

ADDED_IN: dict[int, dict[str, frozenset[str]]] = {
    version: _added_in(version) for version in range(OLDEST_SCHEMA_VERSION + 1, SCHEMA_VERSION + 1)
}
"""``ADDED_IN[n][type]``: the fields schema version ``n`` added to that message type (absent from any
older message), for every ``n`` after :data:`OLDEST_SCHEMA_VERSION`; types without such fields are left
out."""


def fields_at(name: str, version: int) -> frozenset[str]:
    """The fields a version-``version`` message of type ``name`` carries (empty before the type existed)."""
    if version < TYPE_SINCE.get(name, OLDEST_SCHEMA_VERSION):
        return frozenset()
    return frozenset(
        spec.name for spec in constraints(MESSAGE_TYPES[name]) if spec.since is None or spec.since <= version
    )


def refusal_for_algorithm(hello: ActorHello, algorithm: str, *, normalize_obs: bool = False) -> str:
    """Why a run training ``algorithm`` must refuse ``hello`` (``""``: nothing against it).

    Every actor of a PPO or A2C run, evaluation actors included, must load actor-critic weights, and
    a training actor must run rollouts; an actor of a run whose weights carry observation
    normalization (``normalize_obs``, SAC included) must apply it. Both need an actor that speaks
    :data:`ON_POLICY_VERSION` (:attr:`ActorHello.on_policy_capable`). Any actor suits a plain SAC run.
    Send the refusal with ``algorithm`` and ``rollout_steps`` left at their defaults, so that the
    older actor can read it. Raises ``ValueError`` for an ``algorithm`` not in :data:`ALGORITHMS`.
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r} (allowed: {sorted(ALGORITHMS)})")
    if hello.on_policy_capable:
        return ""
    if algorithm in ON_POLICY_ALGORITHMS:
        why = f"this run trains {algorithm}"
    elif normalize_obs:
        why = "this run normalizes observations"
    else:
        return ""
    said = f"protocol {hello.protocol}" if hello.protocol else "a version-2 or version-3 hello"
    return f"{why}: the actor must speak protocol version {ON_POLICY_VERSION} (it sent {said})"
