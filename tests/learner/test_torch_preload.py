"""A fresh learner imports what torch's first optimizer would (torch._dynamo) while it waits for the
first actor's hello, once, in the thread that then builds the model; a learner whose spaces are known
at the start builds at once and does not wait for it."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from steady_learner.common import torch_preload
from steady_learner.sac.algorithm import SACAlgorithm
from steady_learner.service import Learner
from steady_learner.settings import LearnerSettings
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.sac import SACParams
from steady_shared.ports import free_port
from steady_shared.protocol.messages import BoxSpace
from steady_shared.zenoh.session import ZenohSettings

from tests.waiting import wait_until


def _learner(run_dir: Path) -> Learner:
    settings = LearnerSettings(
        run_id="preload",
        run_dir=run_dir,
        zenoh=ZenohSettings(listen=(f"tcp/127.0.0.1:{free_port()}",)),
        exit_when_done=False,
    )
    params = SACParams.from_zoo(
        {"learning_starts": 0, "batch_size": 16, "buffer_size": 500, "policy_kwargs": {"net_arch": [8]}}
    )
    exploration = Exploration.parse("gsde")
    return Learner(settings, SACAlgorithm(settings, params, exploration), exploration)


def _fix_spaces(learner: Learner) -> None:
    learner.ingest.fix_spaces(
        BoxSpace.of(np.full(3, -1.0, np.float32), np.full(3, 1.0, np.float32)),
        BoxSpace.of(np.full(1, -2.0, np.float32), np.full(1, 2.0, np.float32)),
    )


class Calls:
    def __init__(self, learner: Learner) -> None:
        self.learner = learner
        self.calls: list[tuple[str, bool]] = []
        """(calling thread's name, whether the model existed then) per call."""
        self.real = torch_preload.preload

    def __call__(self) -> None:
        self.calls.append((threading.current_thread().name, self.learner.model is not None))
        self.real()


@contextmanager
def running(learner: Learner) -> Iterator[None]:
    """`learner.run()` on a thread named learner-main; stopped and joined on the way out."""
    thread = threading.Thread(target=learner.run, name="learner-main", daemon=True)
    thread.start()
    try:
        yield
    finally:
        learner.stop()
        thread.join(timeout=60)
    assert not thread.is_alive()


def test_a_fresh_learner_preloads_once_while_no_actor_has_said_hello(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    learner = _learner(tmp_path / "run")
    calls = Calls(learner)
    monkeypatch.setattr(torch_preload, "preload", calls)
    with running(learner):
        wait_until(lambda: bool(calls.calls), 30, "the preload")
        time.sleep(0.2)  # the main loop goes on waiting for spaces: no second preload
        assert learner.model is None
        _fix_spaces(learner)  # what the first actor's hello does
        wait_until(lambda: learner.model is not None, 30, "the model to be built")
    assert calls.calls == [("learner-main", False)]


def test_a_learner_that_knows_its_spaces_builds_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    learner = _learner(tmp_path / "run")
    calls = Calls(learner)
    monkeypatch.setattr(torch_preload, "preload", calls)
    _fix_spaces(learner)  # `--spaces`, or a resumed run's saved spaces
    with running(learner):
        wait_until(lambda: learner.model is not None, 30, "the model to be built")
    assert calls.calls == []
