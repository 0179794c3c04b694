"""The learner process fails safe (item 3, training half): a replay buffer full of 3e38 never stops it
or makes its weights non-finite, and whatever ends it (even an exception in the main loop) it writes
its checkpoint and summary.json on the way out, with the reason."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from steady_learner import checkpoint
from steady_learner.sac.algorithm import SACAlgorithm
from steady_learner.service import Learner, LearnerSummary
from steady_learner.settings import LearnerSettings
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.sac import SACParams
from steady_shared.ports import free_port
from steady_shared.protocol.messages import BoxSpace
from steady_shared.zenoh.session import ZenohSettings

from tests.waiting import wait_until


class Running:
    """A Learner on its own thread, on a loopback Zenoh endpoint."""

    def __init__(self, run_dir: Path) -> None:
        settings = LearnerSettings(
            run_id="failsafe",
            run_dir=run_dir,
            zenoh=ZenohSettings(listen=(f"tcp/127.0.0.1:{free_port()}",)),
            train_chunk=4,
            publish_every_updates=8,
            publish_every_s=0.2,
            log_every_s=0.5,
            exit_when_done=False,
        )
        params = SACParams.from_zoo(
            {"learning_starts": 0, "batch_size": 16, "buffer_size": 2000, "policy_kwargs": {"net_arch": [8]}}
        )
        exploration = Exploration.parse("gsde")
        self.algorithm = SACAlgorithm(settings, params, exploration)
        self.learner = Learner(settings, self.algorithm, exploration)
        self.learner.ingest.fix_spaces(
            BoxSpace.of(np.full(3, -1.0, np.float32), np.full(3, 1.0, np.float32)),
            BoxSpace.of(np.full(1, -2.0, np.float32), np.full(1, 2.0, np.float32)),
        )
        self.summary: LearnerSummary | None = None
        self.thread = threading.Thread(target=self._run, name="learner-under-test", daemon=True)
        self.thread.start()
        wait_until(lambda: self.learner.model is not None, 30, "the model to be built")

    def _run(self) -> None:
        self.summary = self.learner.run()

    def finish(self) -> LearnerSummary:
        self.learner.stop()
        self.thread.join(timeout=60)
        assert not self.thread.is_alive() and self.summary is not None
        return self.summary


@pytest.fixture
def running(tmp_path: Path) -> Iterator[Running]:
    learner = Running(tmp_path / "run")
    yield learner
    learner.learner.stop()
    learner.thread.join(timeout=60)


def poison(model: Any, clean: int, poisoned: int, value: float) -> None:
    """Fill the replay buffer with `clean` ordinary transitions, then `poisoned` ones whose
    observations and rewards are all `value`."""
    rng = np.random.default_rng(0)
    buffer = model.replay_buffer
    n = clean + poisoned
    buffer.observations[:n] = rng.uniform(-1, 1, buffer.observations[:n].shape)
    buffer.next_observations[:n] = rng.uniform(-1, 1, buffer.next_observations[:n].shape)
    buffer.rewards[:n] = rng.uniform(-1, 1, buffer.rewards[:n].shape)
    buffer.actions[:n] = rng.uniform(-1, 1, buffer.actions[:n].shape)
    for array in (buffer.observations, buffer.next_observations, buffer.rewards):
        array[clean:n] = value
    buffer.pos = n
    buffer.full = False


def test_poisoned_buffer_training_goes_on_and_checkpoint_and_summary_are_written(running: Running) -> None:
    learner, algorithm = running.learner, running.algorithm
    model = algorithm.model
    assert model is not None
    poison(model, 1950, 50, 3e38)  # a batch of 16 holds poison 1 time in 3
    algorithm.schedule.owed = 10_000.0  # gradient steps owed, so the main loop trains on the poison
    wait_until(lambda: algorithm.metrics().get("learner/rollbacks", 0) >= 3, 60, "three rollbacks")
    updates = model._n_updates
    wait_until(lambda: model._n_updates > updates, 30, "training to go on")
    summary = running.finish()
    assert summary.metrics["learner/nonfinite_updates"] > 0 and summary.failure == ""
    for tensor in model.policy.parameters():
        assert torch.isfinite(tensor).all()
    run_dir = learner.settings.run_dir
    written = json.loads((run_dir / "summary.json").read_text())
    assert written["metrics"]["learner/nonfinite_updates"] == summary.metrics["learner/nonfinite_updates"]
    assert summary.checkpoint is not None and checkpoint.exists(learner.settings.checkpoint_dir)


def test_an_exception_in_the_main_loop_still_writes_checkpoint_and_summary(running: Running) -> None:
    learner = running.learner

    def broken(now: float) -> None:
        raise RuntimeError("injected fault")

    learner._maybe_publish = broken  # type: ignore[method-assign]
    running.thread.join(timeout=60)
    assert running.summary is not None
    assert running.summary.failure == "main loop: RuntimeError: injected fault"
    written = json.loads((learner.settings.run_dir / "summary.json").read_text())
    assert written["failure"] == "main loop: RuntimeError: injected fault"
    assert running.summary.checkpoint is not None and checkpoint.exists(learner.settings.checkpoint_dir)
