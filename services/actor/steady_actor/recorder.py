"""`steady-actor --record DIR`: every episode the robot runs, written to a Minari dataset at DIR.

DIR is a Minari dataset folder (Farama's format for offline RL: `DIR/data/main_data.hdf5` and
`DIR/data/metadata.json`), so what a robot records, teleoperated demonstrations included, is read by
Minari itself (`minari.MinariDataset(DIR/"data")`), by anything that reads Minari (d3rlpy, TorchRL),
and by `steady-learner --demos DIR`. Per episode: `observations` [T+1] (the reset observation, then
each step's), `actions` [T] (env units: what the robot executed, a person's command on an intervened
step), `rewards`, `terminations`, `truncations` [T] (an episode cut short by a stop, a pause or unsafe
input ends truncated, as Minari's own collector ends one), and `infos["intervened"]` [T+1] (Minari's
infos follow the observations: entry t+1 says whether action t was commanded by the intervention
source, entry 0 is the reset's, false). Episode metadata: `actor_id`, `deterministic` (an evaluation
episode), `cut`, `seed`. A DIR that holds a dataset already is appended to (its spaces must be the
env's).

The control loop only copies each step into preallocated arrays; a writer thread writes each ended
episode to disk, so a slow disk never delays a tick. Minari and h5py come with the robot's `record`
extra (`pip install 'steady-actor[record]'`).
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

FIRST_STEPS = 1024
"""Rows allocated for an episode at first (doubled as it grows)."""


@dataclass
class _Episode:
    seed: int | None
    deterministic: bool
    cut: bool
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    intervened: np.ndarray


class EpisodeRecorder:
    """Collects the steps of each episode and has a writer thread append it to the dataset."""

    def __init__(self, directory: Path, env: Any, actor_id: str) -> None:
        """Open (or create) the dataset at `directory` for `env`'s spaces (ValueError: the dataset's
        spaces differ, or Minari is not installed)."""
        try:
            import minari
            from minari.dataset.minari_storage import MinariStorage
        except ImportError:
            raise ValueError(
                "--record needs Minari: pip install 'steady-actor[record]' (minari[hdf5])"
            ) from None
        self.directory = directory.resolve()
        self.actor_id = actor_id
        data = self.directory / "data"
        obs_space, act_space = env.observation_space, env.action_space
        if (data / "metadata.json").exists():
            self._storage = MinariStorage.read(data)
            for role, mine, theirs in (
                ("observation", obs_space, self._storage.observation_space),
                ("action", act_space, self._storage.action_space),
            ):
                if mine != theirs:
                    raise ValueError(
                        f"--record {directory}: that dataset's {role} space is {theirs}, not {mine}"
                    )
        else:
            data.mkdir(parents=True, exist_ok=True)
            self._storage = MinariStorage.new(
                data,
                observation_space=obs_space,
                action_space=act_space,
                env_spec=env.spec,
                data_format="hdf5",
            )
            self._storage.update_metadata(
                {
                    "dataset_id": f"steady/{self.directory.name}-v0",
                    "minari_version": minari.__version__,
                    "algorithm_name": "steady-actor --record",
                    "description": "Episodes recorded by a Steady actor (infos['intervened']: the steps "
                    "an intervention source commanded).",
                }
            )
        self.obs_shape = tuple(obs_space.shape)
        self.act_shape = tuple(act_space.shape)
        self.episodes_written = 0
        self.write_errors = 0
        self._open: _Episode | None = None
        self._n = 0
        self._queue: queue.Queue[_Episode | None] = queue.Queue()
        self._writer = threading.Thread(target=self._write_loop, name="episode-recorder", daemon=True)
        self._writer.start()

    # -- the control loop's side ------------------------------------------------------------------
    def begin(self, obs: np.ndarray, *, deterministic: bool, seed: int | None = None) -> None:
        """A new episode from the reset observation `obs` (an unfinished one is dropped)."""
        rows = FIRST_STEPS
        self._open = _Episode(
            seed=seed,
            deterministic=deterministic,
            cut=False,
            observations=np.empty((rows + 1, *self.obs_shape), np.float32),
            actions=np.empty((rows, *self.act_shape), np.float32),
            rewards=np.empty(rows, np.float64),
            terminations=np.zeros(rows, bool),
            truncations=np.zeros(rows, bool),
            intervened=np.zeros(rows + 1, bool),
        )
        self._open.observations[0] = obs
        self._n = 0

    def step(
        self,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        *,
        intervened: bool = False,
    ) -> None:
        """One step of the open episode (nothing when none is open)."""
        episode = self._open
        if episode is None:
            return
        i = self._n
        if i == len(episode.rewards):
            self._grow(episode)
        episode.actions[i] = action
        episode.rewards[i] = reward
        episode.observations[i + 1] = next_obs
        episode.terminations[i] = terminated
        episode.truncations[i] = truncated
        episode.intervened[i + 1] = intervened
        self._n = i + 1

    def end(self, *, cut: bool) -> None:
        """The open episode ended (`cut`: not by the env): hand it to the writer."""
        episode, n = self._open, self._n
        self._open = None
        if episode is None or n == 0:
            return
        if not (episode.terminations[n - 1] or episode.truncations[n - 1]):
            episode.truncations[n - 1] = True  # cut short: it ends truncated, as in Minari's collector
        episode.cut = cut
        self._queue.put(
            _Episode(
                seed=episode.seed,
                deterministic=episode.deterministic,
                cut=cut,
                observations=episode.observations[: n + 1],
                actions=episode.actions[:n],
                rewards=episode.rewards[:n],
                terminations=episode.terminations[:n],
                truncations=episode.truncations[:n],
                intervened=episode.intervened[: n + 1],
            )
        )

    def close(self, timeout_s: float = 30.0) -> None:
        """Write what is queued, then stop the writer."""
        self._queue.put(None)
        self._writer.join(timeout_s)
        if self._writer.is_alive():
            log.warning(
                "the episode recorder is still writing after %.0f s: episodes may be missing", timeout_s
            )

    @staticmethod
    def _grow(episode: _Episode) -> None:
        for name in ("observations", "actions", "rewards", "terminations", "truncations", "intervened"):
            old = getattr(episode, name)
            new = np.zeros(
                (2 * len(old) - (1 if name in ("observations", "intervened") else 0), *old.shape[1:]),
                old.dtype,
            )
            new[: len(old)] = old
            setattr(episode, name, new)

    # -- the writer thread ------------------------------------------------------------------------
    def _write_loop(self) -> None:
        from minari.data_collector.episode_buffer import EpisodeBuffer

        while (episode := self._queue.get()) is not None:
            try:
                index = self._storage.total_episodes
                self._storage.update_episodes(
                    [
                        EpisodeBuffer(
                            id=index,
                            seed=episode.seed,
                            observations=episode.observations,
                            actions=episode.actions,
                            rewards=list(episode.rewards),
                            terminations=list(episode.terminations),
                            truncations=list(episode.truncations),
                            infos={"intervened": episode.intervened},
                        )
                    ]
                )
                self._storage.update_episode_metadata(
                    [{"actor_id": self.actor_id, "deterministic": episode.deterministic, "cut": episode.cut}],
                    episode_indices=[index],
                )
                self.episodes_written += 1
            except Exception:  # a full disk must not end the robot's run: counted, logged
                self.write_errors += 1
                log.exception("could not record an episode to %s", self.directory)
