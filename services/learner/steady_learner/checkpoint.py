"""Checkpoints a restarted learner resumes from: the SB3 model zip, what else the algorithm saves (SAC:
SB3's replay buffer) and the learner's own state (weights version, transport accounting, the
write-ahead log positions the model and the accounting belong to, see `wal`, and the algorithm's own
state, e.g. SAC's schedule debt).

Each file is written under a temporary name and renamed into place; `state.json` is written last and
names the step count the model and buffer belong to.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

MODEL = "model.zip"
BUFFER = "replay_buffer.pkl"
STATE = "state.json"
PUBLISHED = "published_version"
WAL = "wal"
POLICIES = "policies"
"""Deployable policies (steady_shared.policy_file), one per version written at a checkpoint."""
"""Folder of the write-ahead log segments, inside the checkpoint folder."""


@dataclass
class LearnerState:
    """What the learner needs besides the model and the buffer to continue where it stopped."""

    num_timesteps: int = 0
    weights_version: int = -1
    """Newest published weights version (-1: none yet)."""
    episodes: int = 0
    counters: dict[str, int] = field(default_factory=dict)
    sequences: dict[str, dict[str, int]] = field(default_factory=dict)
    """Per-actor sequence state as of `wal_counted`."""
    bounds: dict[str, float] = field(default_factory=dict)
    """The bounds the run learned (ingest's `RunBounds.to_dict`) as of `wal_counted`."""
    wal_drained: int = -1
    """Write-ahead log position of the last batch the saved replay buffer holds (-1: none)."""
    wal_counted: int = -1
    """Write-ahead log position that `counters` and `sequences` include (>= `wal_drained`)."""
    hyperparams: dict[str, Any] = field(default_factory=dict)
    algorithm: str = "sac"
    """The run's algorithm; a checkpoint resumes only under the same one."""
    algorithm_state: dict[str, Any] = field(default_factory=dict)
    """What the algorithm's `save()` returned (SAC: owed_updates, episode_steps)."""


OLD_SAC_KEYS = ("owed_updates", "episode_steps")
"""Top-level state.json keys of checkpoints written before the algorithm seam (SAC's state)."""


def exists(directory: Path) -> bool:
    return (directory / STATE).is_file() and (directory / MODEL).is_file()


def save_model(directory: Path, model: BaseAlgorithm) -> Path:
    """Write the model zip (under a temporary name, renamed into place); return its path."""
    directory.mkdir(parents=True, exist_ok=True)
    model_tmp = directory / f".tmp-{MODEL}"
    model.save(model_tmp)
    os.replace(model_tmp, directory / MODEL)
    return directory / MODEL


def save_replay_buffer(directory: Path, model: OffPolicyAlgorithm) -> None:
    """Write SB3's replay buffer (under a temporary name, renamed into place)."""
    directory.mkdir(parents=True, exist_ok=True)
    buffer_tmp = directory / f".tmp-{BUFFER}"
    model.save_replay_buffer(buffer_tmp)
    os.replace(buffer_tmp, directory / BUFFER)


def save_state(directory: Path, state: LearnerState) -> None:
    """Write state.json last: it names the step count the model files belong to."""
    directory.mkdir(parents=True, exist_ok=True)
    state_tmp = directory / f".tmp-{STATE}"
    state_tmp.write_text(json.dumps(asdict(state), indent=2, sort_keys=True), encoding="utf-8")
    os.replace(state_tmp, directory / STATE)


def load_state(directory: Path) -> LearnerState:
    try:
        raw = json.loads((directory / STATE).read_text(encoding="utf-8"))
        old = {key: raw.pop(key) for key in OLD_SAC_KEYS if key in raw}
        if old:
            raw.setdefault("algorithm_state", {}).update(old)
        return LearnerState(**raw)
    except (OSError, ValueError, TypeError) as error:
        raise ValueError(f"checkpoint state {directory / STATE} is unreadable: {error}") from None


class PublishedVersion:
    """Notes the newest published weights version (on every publish, not just at checkpoints), so a
    restarted learner never reuses a version number that actors already installed.

    One write system call per publish, on a file kept open: the version as 20 digits and a newline at
    offset 0 (the same width every time, so nothing of a longer old value is left behind). A single
    write of 21 bytes into one page is never torn by the process dying. Writing a temporary file and
    renaming it over the old one, as this did before, cost 3.5 ms per publish under load (ext4 flushes
    a file renamed over another), a sixth of an A2C round of 8 workers x 8 steps (issue 17)."""

    WIDTH = 20

    def __init__(self, directory: Path) -> None:
        self.path = directory / PUBLISHED
        self._fd: int | None = None

    def record(self, version: int) -> None:
        if self._fd is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o644)
        os.pwrite(self._fd, f"{version:0{self.WIDTH}d}\n".encode(), 0)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def last_published(directory: Path) -> int:
    """The newest version ever published in this run (-1 if none was recorded)."""
    try:
        return int((directory / PUBLISHED).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return -1


def restore_buffer(directory: Path, model: OffPolicyAlgorithm) -> None:
    model.load_replay_buffer(directory / BUFFER)
