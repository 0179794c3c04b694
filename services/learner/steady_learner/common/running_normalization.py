"""The learner's running observation and reward statistics (the Zoo's ``normalize: true``).

:class:`RunningNormalization` holds what SB3's ``VecNormalize`` holds (``obs_rms``, ``ret_rms``,
a discounted return per worker) and computes what it computes, on data the actors sent raw:

* ``update_obs`` / ``update_obs_round``: observation statistics (``obs_rms.update``);
* ``normalize_round_rewards``: one on-policy round's rewards, normalized step by step in SB3's order
  (``returns = returns * gamma + r``, ``ret_rms.update(returns)``, ``r / sqrt(ret_rms.var + eps)``
  clipped, ``returns`` reset where done);
* ``update_rewards`` / ``add_transitions``: the same statistics for an off-policy (SAC) worker's
  transitions as its batches arrive;
* ``normalize_obs`` / ``normalize_reward``: ``VecNormalize``'s methods with the current statistics,
  so SAC can set ``model._vec_normalize_env`` to this object (``install``) and SB3's
  ``ReplayBuffer.sample`` (called by ``SAC.train``) normalizes the raw buffer rows as it does under
  ``VecNormalize``;
* ``freeze``: the observation statistics to ship with the next weights version (``frozen``); the
  actors apply them, and on-policy training normalizes a round's observations with the same ones.

``save`` / ``load`` keep the state in :data:`FILE` (``normalization.json``) in the checkpoint folder;
``save_vecnormalize`` also writes it as SB3's own ``VecNormalize`` in :data:`SB3_FILE`
(``vecnormalize.pkl``), the file RL Zoo's ``enjoy`` and ``VecNormalize.load(path, venv)`` read, so a
checkpoint runs in plain SB3 with the statistics it was trained with.
How this differs from ``VecNormalize`` is described in ``docs/architecture.md`` ("Normalization").
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd as SB3RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from steady_shared.params.normalize import VECNORMALIZE_FILE, NormalizeSpec
from steady_shared.policies.obs_normalization import ObsNormalizer, RunningMeanStd, to_weights

__all__ = ["FILE", "SB3_FILE", "RunningNormalization", "from_spec"]

FILE = "normalization.json"
"""The state file's name inside a checkpoint folder (next to ``model.zip``)."""

SB3_FILE = VECNORMALIZE_FILE
"""SB3's pickled ``VecNormalize`` inside a checkpoint folder, as RL Zoo names it."""

_FORMAT = 1


def _number(name: str, value: object, *, positive: bool = False, at_most_one: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(float(value)):
        raise ValueError(f"{name} must be a finite number; got {value!r}.")
    if positive and value <= 0:
        raise ValueError(f"{name} must be > 0; got {value!r}.")
    if at_most_one and not 0 <= value <= 1:
        raise ValueError(f"{name} must lie in [0, 1]; got {value!r}.")
    return float(value)


def _rms_state(rms: RunningMeanStd) -> dict[str, Any]:
    return {
        "mean": np.asarray(rms.mean).tolist(),
        "var": np.asarray(rms.var).tolist(),
        "count": float(rms.count),
    }


def _rms_from(name: str, raw: object, shape: tuple[int, ...]) -> RunningMeanStd:
    if not isinstance(raw, Mapping) or set(raw) != {"mean", "var", "count"}:
        raise ValueError(f"{name} must be a mapping with exactly mean, var and count.")
    rms = RunningMeanStd(shape=shape)
    try:
        mean = np.asarray(raw["mean"], dtype=np.float64)
        var = np.asarray(raw["var"], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}.mean and {name}.var must be numbers of shape {shape}.") from None
    if mean.shape != shape or var.shape != shape:
        raise ValueError(
            f"{name}.mean and {name}.var must have shape {shape}; got {mean.shape} and {var.shape}."
        )
    if not (np.isfinite(mean).all() and np.isfinite(var).all()) or (var < 0).any():
        raise ValueError(f"{name} must hold finite values and var >= 0.")
    rms.mean, rms.var = mean, var
    rms.count = _number(f"{name}.count", raw["count"], positive=True)
    return rms


class RunningNormalization:
    """``VecNormalize``'s statistics on the learner, for ``obs_dim``-sized observations.

    The keyword arguments are ``VecNormalize``'s, with its defaults; pass the algorithm's ``gamma``
    as RL Zoo does. ``frozen`` is the observation normalizer of the newest :meth:`freeze` (at first
    the initial statistics: mean 0, var 1), None when ``norm_obs`` is off.
    """

    def __init__(
        self,
        obs_dim: int,
        *,
        norm_obs: bool = True,
        norm_reward: bool = True,
        clip_obs: float = 10.0,
        clip_reward: float = 10.0,
        gamma: float = 0.99,
        epsilon: float = 1e-8,
    ) -> None:
        if isinstance(obs_dim, bool) or not isinstance(obs_dim, int) or obs_dim < 1:
            raise ValueError(f"obs_dim must be a positive int; got {obs_dim!r}.")
        for name, flag in (("norm_obs", norm_obs), ("norm_reward", norm_reward)):
            if not isinstance(flag, bool):
                raise ValueError(f"{name} must be a bool; got {flag!r}.")
        self.obs_dim = obs_dim
        self.norm_obs = norm_obs
        self.norm_reward = norm_reward
        self.clip_obs = _number("clip_obs", clip_obs, positive=True)
        self.clip_reward = _number("clip_reward", clip_reward, positive=True)
        self.gamma = _number("gamma", gamma, at_most_one=True)
        self.epsilon = _number("epsilon", epsilon, positive=True)
        self.obs_rms = RunningMeanStd(shape=(obs_dim,))
        self.ret_rms = RunningMeanStd(shape=())
        self.returns: dict[str, float] = {}
        """Each worker's discounted return (VecNormalize's ``returns``), 0.0 for a worker not seen yet."""
        self.incarnations: dict[str, int] = {}
        """Each SAC worker's incarnation of its latest :meth:`add_transitions`."""
        self.frozen: ObsNormalizer | None = None
        self.freeze()

    # -- observations ----------------------------------------------------------------------------
    def _obs_rows(self, obs: np.ndarray, leading: int) -> np.ndarray:
        arr = np.asarray(obs)
        if arr.ndim != leading + 1 or arr.shape[-1] != self.obs_dim or arr.shape[0] < 1:
            raise ValueError(
                f"observations have shape {arr.shape}; expected {leading} leading dim(s) "
                f"and {self.obs_dim} last."
            )
        if not np.isfinite(arr).all():
            raise ValueError("observations contain NaN or inf.")
        return arr

    def update_obs(self, raw_obs: np.ndarray) -> None:
        """Add raw observations ``[n, obs_dim]`` as one batch (no-op without ``norm_obs``).

        Pass them in the dtype the env produced (float32 from the wire): SB3's batch moments are
        taken in that dtype too.
        """
        if self.norm_obs:
            self.obs_rms.update(self._obs_rows(raw_obs, 1))

    def update_obs_round(self, raw_obs: np.ndarray) -> None:
        """Add one round's raw observations ``[n_steps, K, obs_dim]``: one update per step with its K
        rows, as ``VecNormalize`` does for K envs."""
        if self.norm_obs:
            arr = self._obs_rows(raw_obs, 2)
            for row in arr:
                self.obs_rms.update(row)

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        """``VecNormalize.normalize_obs`` with the current statistics (SAC's replay sampling)."""
        if not self.norm_obs:
            return np.array(obs, copy=True)
        return np.clip(
            (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon),
            -self.clip_obs,
            self.clip_obs,
        ).astype(np.float32)

    def normalize_obs_frozen(self, obs: np.ndarray) -> np.ndarray:
        """Observations normalized as the actors of the newest frozen version did (float32; unchanged
        values without ``norm_obs``)."""
        if self.frozen is None:
            return np.asarray(obs, dtype=np.float32).copy()
        return self.frozen(obs)

    def freeze(self) -> ObsNormalizer | None:
        """Snapshot the observation statistics for the next weights version (float32, as shipped)."""
        if self.norm_obs:
            self.frozen = ObsNormalizer.from_rms(self.obs_rms, self.clip_obs, self.epsilon)
        return self.frozen

    def attach(
        self, arrays: Mapping[str, np.ndarray], config: Mapping[str, Any]
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """A policy's weights arrays and config with the frozen statistics added (for PolicyWeights)."""
        return to_weights(arrays, config, self.frozen)

    # -- rewards ---------------------------------------------------------------------------------
    def normalize_reward(self, reward: np.ndarray) -> np.ndarray:
        """``VecNormalize.normalize_reward`` with the current statistics (float32)."""
        if self.norm_reward:
            reward = np.clip(
                reward / np.sqrt(self.ret_rms.var + self.epsilon), -self.clip_reward, self.clip_reward
            )
        return reward.astype(np.float32)

    def _step(self, returns: np.ndarray, reward: np.ndarray) -> np.ndarray:
        returns = returns * self.gamma + reward
        self.ret_rms.update(returns)
        return returns

    @staticmethod
    def _reward_columns(rewards: np.ndarray, dones: np.ndarray, ndim: int) -> tuple[np.ndarray, np.ndarray]:
        r = np.asarray(rewards)
        d = np.asarray(dones)
        if r.ndim != ndim or r.shape[0] < 1:
            raise ValueError(f"rewards must be a non-empty {ndim}-D array; got shape {r.shape}.")
        if d.shape != r.shape:
            raise ValueError(f"dones has shape {d.shape}, expected {r.shape} like rewards.")
        if d.dtype != np.bool_:
            raise ValueError(f"dones must be a bool array; got dtype {d.dtype}.")
        r32 = r.astype(np.float32)  # the dtype of SB3's VecEnv reward buffer
        if not np.isfinite(r32).all():
            raise ValueError("rewards contain NaN or inf (or values beyond float32 range).")
        return r32, d

    def normalize_round_rewards(
        self, worker_ids: Sequence[str], rewards: np.ndarray, dones: np.ndarray
    ) -> np.ndarray:
        """Normalize one round of K workers' rewards ``[n_steps, K]`` (column k = ``worker_ids[k]``)
        and update the statistics, exactly as ``VecNormalize`` over a K-env ``DummyVecEnv`` would.

        ``dones`` is terminated or truncated per step. Each worker's discounted return continues from
        its previous round. Returns float32 ``[n_steps, K]`` (unnormalized values without
        ``norm_reward``, when the statistics are not updated either, as in SB3 with
        ``norm_reward=False`` where they are unused). A time-limit bootstrap is added afterwards,
        to the normalized reward, as SB3's ``collect_rollouts`` does.
        """
        r, d = self._reward_columns(rewards, dones, 2)
        ids = list(worker_ids)
        if len(ids) != r.shape[1] or len(set(ids)) != len(ids):
            raise ValueError(f"worker_ids must name the {r.shape[1]} reward columns once each; got {ids!r}.")
        if not self.norm_reward:
            return r.copy()
        returns = np.array([self.returns.get(w, 0.0) for w in ids], dtype=np.float64)
        out = np.empty_like(r)
        for t in range(r.shape[0]):
            returns = self._step(returns, r[t])
            out[t] = self.normalize_reward(r[t])
            returns[d[t]] = 0
        for k, worker in enumerate(ids):
            self.returns[worker] = float(returns[k])
        return out

    def update_rewards(self, worker_id: str, rewards: np.ndarray, dones: np.ndarray) -> None:
        """Add one worker's consecutive rewards ``[n]`` to the return statistics, one step at a time
        (``VecNormalize`` with one env); SAC normalizes at sampling time with :meth:`normalize_reward`."""
        r, d = self._reward_columns(rewards, dones, 1)
        if not self.norm_reward:
            return
        returns = np.array([self.returns.get(worker_id, 0.0)], dtype=np.float64)
        for t in range(r.shape[0]):
            returns = self._step(returns, r[t : t + 1])
            if d[t]:
                returns[0] = 0
        self.returns[worker_id] = float(returns[0])

    def add_transitions(
        self,
        worker_id: str,
        observations: np.ndarray,
        rewards: np.ndarray,
        dones: np.ndarray,
        incarnation: int = 0,
    ) -> None:
        """SAC: one worker's consecutive transitions as they arrive (raw ``observations [n, obs_dim]``,
        ``rewards [n]``, ``dones [n]`` = terminated or truncated): :meth:`update_obs`, then
        :meth:`update_rewards`. A worker's new ``incarnation`` (a restarted actor: its env was reset)
        starts its return from 0. Checks every input before counting any of it."""
        self._obs_rows(observations, 1)
        self._reward_columns(rewards, dones, 1)
        rows, steps = np.asarray(observations).shape[0], np.asarray(rewards).shape[0]
        if rows != steps:
            raise ValueError(f"observations has {rows} rows but rewards {steps}.")
        if self.incarnations.get(worker_id, incarnation) != incarnation:
            self.reset_returns(worker_id)
        self.incarnations[worker_id] = incarnation
        self.update_obs(observations)
        self.update_rewards(worker_id, rewards, dones)

    def install(self, model: Any) -> None:
        """Make an SB3 off-policy model sample through these statistics (``model._vec_normalize_env``,
        which ``SAC.train`` passes to ``replay_buffer.sample``). SB3 does not save it with the model:
        install again after ``SAC.load``."""
        model._vec_normalize_env = self

    def reset_returns(self, worker_id: str) -> None:
        """Forget a worker's discounted return (its env was reset outside an episode end: a restart)."""
        self.returns.pop(worker_id, None)

    # -- checkpoints -----------------------------------------------------------------------------
    def _settings(self) -> dict[str, Any]:
        return {
            "obs_dim": self.obs_dim,
            "norm_obs": self.norm_obs,
            "norm_reward": self.norm_reward,
            "clip_obs": self.clip_obs,
            "clip_reward": self.clip_reward,
            "gamma": self.gamma,
            "epsilon": self.epsilon,
        }

    def state_dict(self) -> dict[str, Any]:
        """Everything :meth:`load_state_dict` needs, JSON-serializable (floats round-trip exactly)."""
        frozen = self.frozen
        return {
            "format": _FORMAT,
            "settings": self._settings(),
            "obs_rms": _rms_state(self.obs_rms),
            "ret_rms": _rms_state(self.ret_rms),
            "returns": dict(sorted(self.returns.items())),
            "incarnations": dict(sorted(self.incarnations.items())),
            "frozen": None if frozen is None else {"mean": frozen.mean.tolist(), "var": frozen.var.tolist()},
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict`; ValueError naming the field when it is malformed or was saved
        with other settings (obs_dim, flags, clips, gamma, epsilon) than this object's."""
        if not isinstance(state, Mapping) or state.get("format") != _FORMAT:
            raise ValueError(f"normalization state must be a mapping with format {_FORMAT}.")
        settings = state.get("settings")
        if settings != self._settings():
            raise ValueError(
                f"normalization state was saved with settings {settings!r}, "
                f"this run has {self._settings()!r}."
            )
        obs_rms = _rms_from("obs_rms", state.get("obs_rms"), (self.obs_dim,))
        ret_rms = _rms_from("ret_rms", state.get("ret_rms"), ())
        raw_returns = state.get("returns")
        if not isinstance(raw_returns, Mapping):
            raise ValueError("returns must be a mapping of worker id to number.")
        returns = {str(k): _number(f"returns[{k!r}]", v) for k, v in raw_returns.items()}
        raw_incarnations = state.get("incarnations")
        if not isinstance(raw_incarnations, Mapping) or not all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in raw_incarnations.values()
        ):
            raise ValueError("incarnations must be a mapping of worker id to int >= 0.")
        incarnations = {str(k): int(v) for k, v in raw_incarnations.items()}
        raw_frozen = state.get("frozen")
        frozen: ObsNormalizer | None = None
        if self.norm_obs:
            if not isinstance(raw_frozen, Mapping) or set(raw_frozen) != {"mean", "var"}:
                raise ValueError("frozen must be a mapping with mean and var when norm_obs is on.")
            try:
                frozen = ObsNormalizer(
                    np.asarray(raw_frozen["mean"], dtype=np.float64),
                    np.asarray(raw_frozen["var"], dtype=np.float64),
                    self.clip_obs,
                    self.epsilon,
                )
            except (TypeError, ValueError) as error:
                raise ValueError(f"frozen: {error}") from None
            if frozen.obs_dim != self.obs_dim:
                raise ValueError(f"frozen has {frozen.obs_dim} entries, expected obs_dim {self.obs_dim}.")
        elif raw_frozen is not None:
            raise ValueError("frozen must be null when norm_obs is off.")
        self.obs_rms, self.ret_rms, self.frozen = obs_rms, ret_rms, frozen
        self.returns, self.incarnations = returns, incarnations

    def save(self, directory: Path) -> Path:
        """Write :data:`FILE` in ``directory`` (temporary name, then rename) and return its path."""
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / FILE
        tmp = directory / f".tmp-{FILE}"
        tmp.write_text(json.dumps(self.state_dict(), indent=2, allow_nan=False), encoding="utf-8")
        os.replace(tmp, path)
        return path

    def save_vecnormalize(self, directory: Path, venv: VecEnv) -> Path:
        """Write :data:`SB3_FILE` in ``directory``: a ``VecNormalize`` with these settings and statistics
        (``training`` off, as for evaluation) that ``VecNormalize.load(path, venv)`` restores around a
        VecEnv of the run's spaces. Its per-env ``returns`` are not saved (SB3 does not pickle them)."""
        vec = VecNormalize(
            venv,
            training=False,
            norm_obs=self.norm_obs,
            norm_reward=self.norm_reward,
            clip_obs=self.clip_obs,
            clip_reward=self.clip_reward,
            gamma=self.gamma,
            epsilon=self.epsilon,
        )
        for name, ours in (("obs_rms", self.obs_rms), ("ret_rms", self.ret_rms)):
            theirs = SB3RunningMeanStd(shape=np.shape(ours.mean))
            theirs.mean = np.array(ours.mean, dtype=np.float64)
            theirs.var = np.array(ours.var, dtype=np.float64)
            theirs.count = float(ours.count)
            setattr(vec, name, theirs)
        directory.mkdir(parents=True, exist_ok=True)
        tmp = directory / f".tmp-{SB3_FILE}"
        vec.save(str(tmp))
        os.replace(tmp, directory / SB3_FILE)
        return directory / SB3_FILE

    def load(self, directory: Path) -> None:
        """Restore from :data:`FILE` in ``directory``; ValueError naming the file when unreadable."""
        path = directory / FILE
        try:
            state = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as error:
            raise ValueError(f"normalization state {path} is unreadable: {error}") from None
        try:
            self.load_state_dict(state)
        except ValueError as error:
            raise ValueError(f"normalization state {path}: {error}") from None


def from_spec(spec: NormalizeSpec | None, obs_shape: tuple[int, ...]) -> RunningNormalization | None:
    """The run's statistics for its ``normalize`` hyperparameter (None when off); ValueError for
    observations that are not flat vectors."""
    if spec is None:
        return None
    if len(obs_shape) != 1:
        raise ValueError(f"normalize needs flat observations, got shape {obs_shape}")
    return RunningNormalization(obs_shape[0], **spec.to_dict())
