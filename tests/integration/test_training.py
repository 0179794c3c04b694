"""A learner and two actors as separate processes train over Zenoh, and nothing is lost on the way."""

from pathlib import Path

import numpy as np
from stable_baselines3 import SAC

from .conftest import Processes, read_json, wait_exit


def test_two_actors_train_and_every_transition_arrives_once(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    learner = processes.learner(run_dir, "-p", "n_timesteps=800", "--publish-every-updates", "32")
    # 50 Hz: 8 s of steps, so that new weights reach both actors before they finish even when a loaded
    # machine takes seconds to build the model (the steps before it run on the first weights)
    actors = [processes.actor(f"a{i}", "--control-hz", "50", "--seed", str(i + 1)) for i in range(2)]
    assert wait_exit(learner, 120) == 0
    for actor in actors:
        assert wait_exit(actor, 30) == 0

    summary = read_json(run_dir / "summary.json")
    counters = summary["counters"]
    sent = {a.name: read_json(tmp_path / f"{a.name}.json") for a in actors}
    # every transition sent was received exactly once (the ones past the budget are counted, not trained on)
    assert counters["transport/transitions"] == sum(s["sent_transitions"] for s in sent.values())
    assert counters.get("transport/lost", 0) == 0 and counters.get("transport/duplicates", 0) == 0
    assert counters.get("transport/rejected", 0) == 0
    assert summary["num_timesteps"] == 800
    assert summary["n_updates"] >= 700 - 16  # learning_starts=100, one update per step, paid before exit
    for name, actor in sent.items():
        assert actor["dropped_batches"] == 0 and actor["queued"] == 0, name
        assert summary["actors"][name]["next_seq"] == actor["sent_batches"], name
        versions = actor["weights_versions_installed"]
        assert len(versions) >= 2 and versions == sorted(set(versions)), (name, versions)
        assert actor["heavy_modules_loaded"] == [], name

    model = SAC.load(run_dir / "checkpoint" / "model.zip", device="cpu")
    assert model.num_timesteps == 800
    action, _ = model.predict(np.zeros(3, np.float32), deterministic=True)
    assert action.shape == (1,)
