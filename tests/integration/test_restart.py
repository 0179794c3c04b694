"""A killed learner restarts from its checkpoint; its actor keeps acting, waits, and carries on."""

import signal
import time
from pathlib import Path

from .conftest import Processes, read_json, wait_exit, wait_until


def test_killed_learner_resumes_from_its_checkpoint(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    args = ["-p", "n_timesteps=2000", "--checkpoint-every-steps", "200", "--publish-every-updates", "32"]
    first = processes.learner(run_dir, *args, name="learner-1")
    actor = processes.actor("a0", "--control-hz", "100", "--swap-at", "immediate")
    state_file = run_dir / "checkpoint" / "state.json"

    def checkpointed() -> bool:
        return state_file.exists() and read_json(state_file)["num_timesteps"] >= 300

    wait_until(checkpointed, 60, "a checkpoint")
    time.sleep(1.0)  # publish a few versions after the checkpoint: the new learner must not reuse them
    first.process.send_signal(signal.SIGKILL)
    first.process.wait(timeout=10)
    at_kill = read_json(state_file)
    published_before_kill = int((run_dir / "checkpoint" / "published_version").read_text())
    assert published_before_kill > at_kill["weights_version"]

    second = processes.learner(run_dir, *args, name="learner-2")
    assert wait_exit(second, 120) == 0
    assert wait_exit(actor, 60) == 0

    log = second.log_path.read_text()
    assert f"resumed run test at {at_kill['num_timesteps']} steps" in log
    assert f"weights version {published_before_kill}" in log
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == 2000
    assert summary["weights_version"] > published_before_kill
    sent = read_json(tmp_path / "a0.json")
    # every batch number is accounted for: received by the new learner, or counted lost with the old one
    assert summary["actors"]["a0"]["next_seq"] == sent["sent_batches"]
    versions = sent["weights_versions_installed"]
    assert versions == sorted(set(versions))
    assert any(v > published_before_kill for v in versions)  # it took weights from the new learner
