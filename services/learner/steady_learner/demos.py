"""`--demos PATH`: demonstrations a SAC or TD3 run learns from, loaded before its first gradient step.

PATH is a Minari dataset (Farama's format for offline RL): its folder (the one holding `data/`, as
Minari keeps them under `~/.minari/datasets/ID` and `steady-actor --record DIR` writes them), its
`data/` folder itself, or the id of a dataset in the local Minari root (`minari.load_dataset`'s). Every
episode becomes transitions ``(o_t, a_t, r_t, o_{t+1}, terminated_t, truncated_t)``; the dataset's
spaces must be Boxes of the run's shapes, and every action, observation and reward finite, with the
actions within the run's action bounds (a dataset recorded on another robot is refused by name).
They go into the replay buffer and, with ``demo_ratio`` > 0, the demonstration buffer (`sac.demo_buffer`);
they do not count toward the run's budget or ``learning_starts`` (those count this run's own steps).
A run given demonstrations and no declared spaces takes the dataset's as its declared spaces
(`demo_spaces`): its model is built at start, and a robot announcing other spaces is refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from steady_shared.protocol.messages import BoxSpace
from steady_shared.protocol.spaces import RunSpaces, action_space_problem

ACTION_TOLERANCE = 1e-4
"""How far beyond the action bounds a recorded action may lie (float32 rounding of a clipped action)."""


@dataclass(frozen=True, eq=False)
class Demos:
    """A dataset's transitions as arrays of leading dimension n."""

    source: str
    episodes: int
    observations: np.ndarray
    next_observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray

    @property
    def size(self) -> int:
        return int(self.rewards.shape[0])


def _dataset(path: str) -> object:
    try:
        import minari
    except ImportError:  # pragma: no cover - minari is a learner dependency
        raise ValueError("--demos needs Minari (pip install 'minari[hdf5]')") from None
    candidates = [Path(path) / "data", Path(path)]
    for folder in candidates:
        if (folder / "metadata.json").is_file():
            try:
                return minari.MinariDataset(folder.resolve())
            except Exception as error:
                raise ValueError(f"--demos {path}: not a readable Minari dataset ({error})") from None
    try:
        return minari.load_dataset(path)
    except Exception as error:
        raise ValueError(
            f"--demos {path}: no Minari dataset there (no data/metadata.json) nor one of that id in the "
            f"local Minari root ({error})"
        ) from None


def demo_spaces(path: str) -> RunSpaces:
    """The spaces of the dataset at `path`: the run's, when it declares none (ValueError: no dataset
    there, or spaces Steady cannot train on)."""
    import gymnasium as gym

    dataset = _dataset(path)
    boxes = []
    for role in ("observation", "action"):
        space = getattr(dataset, f"{role}_space", None)
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"--demos {path}: its {role} space is {space}, not a Box")
        boxes.append(BoxSpace.of(space.low, space.high))
    spaces = RunSpaces(boxes[0], boxes[1])
    if problem := action_space_problem(spaces.action):
        raise ValueError(f"--demos {path}: {problem}")
    return spaces


def load_demos(path: str, observation_space: BoxSpace, action_space: BoxSpace) -> Demos:
    """The transitions of the dataset at `path`, checked against the run's spaces (ValueError naming
    what is wrong)."""
    import gymnasium as gym

    dataset = _dataset(path)
    obs_space = getattr(dataset, "observation_space", None)
    act_space = getattr(dataset, "action_space", None)
    for role, space, want in (
        ("observation", obs_space, observation_space),
        ("action", act_space, action_space),
    ):
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"--demos {path}: its {role} space is {space}, not a Box")
        if tuple(space.shape) != want.shape:
            raise ValueError(
                f"--demos {path}: its {role} space has shape {list(space.shape)}, "
                f"the run's {list(want.shape)}"
            )
    if not getattr(dataset, "total_steps", 0):
        raise ValueError(f"--demos {path}: the dataset holds no steps")
    try:
        return _transitions(path, dataset, action_space)
    except (OSError, KeyError) as error:  # h5py's and Minari's own errors on a damaged file
        raise ValueError(f"--demos {path}: cannot read its episodes ({error})") from None


def _transitions(path: str, dataset: Any, action_space: BoxSpace) -> Demos:
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "next", "act", "rew", "term", "trunc")}
    episodes = 0
    for episode in dataset.iterate_episodes():
        obs = np.asarray(episode.observations, dtype=np.float32)
        n = len(episode.rewards)
        if n == 0:
            continue
        if obs.shape[0] != n + 1:
            raise ValueError(
                f"--demos {path}: episode {episode.id} has {obs.shape[0]} observations for {n} steps"
            )
        parts["obs"].append(obs[:-1])
        parts["next"].append(obs[1:])
        parts["act"].append(np.asarray(episode.actions, dtype=np.float32).reshape(n, *action_space.shape))
        parts["rew"].append(np.asarray(episode.rewards, dtype=np.float32).reshape(n))
        parts["term"].append(np.asarray(episode.terminations, dtype=bool).reshape(n))
        parts["trunc"].append(np.asarray(episode.truncations, dtype=bool).reshape(n))
        episodes += 1
    if not episodes:
        raise ValueError(f"--demos {path}: the dataset holds no steps")
    demos = Demos(
        source=str(path),
        episodes=episodes,
        observations=np.concatenate(parts["obs"]),
        next_observations=np.concatenate(parts["next"]),
        actions=np.concatenate(parts["act"]),
        rewards=np.concatenate(parts["rew"]),
        terminated=np.concatenate(parts["term"]),
        truncated=np.concatenate(parts["trunc"]),
    )
    for name in ("observations", "next_observations", "actions", "rewards"):
        if not np.isfinite(getattr(demos, name)).all():
            raise ValueError(f"--demos {path}: its {name} are not all finite")
    outside = (demos.actions < action_space.low - ACTION_TOLERANCE) | (
        demos.actions > action_space.high + ACTION_TOLERANCE
    )
    if outside.any():
        raise ValueError(
            f"--demos {path}: {int(outside.sum())} action value(s) outside the run's action bounds "
            f"[{action_space.low.tolist()}, {action_space.high.tolist()}]"
        )
    return demos
