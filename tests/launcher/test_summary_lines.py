"""steady-local's closing lines say what the lead bound did: a real-time actor ahead of training by
more than max_lead_steps is not a violation (the bound holds back only free-running actors)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from steady_launcher.main import print_summary

REAL_TIME = {"lead/max_lead_steps": 128, "lead/max_steps": 2768, "lead/actor_wait_s": 0.0}
HELD = {"lead/max_lead_steps": 128, "lead/max_steps": 128, "lead/actor_wait_s": 4.2}


@pytest.mark.parametrize(
    ("metrics", "said"),
    [
        (
            REAL_TIME,
            "never waited for training (at most 2768 steps ahead of it; max_lead_steps 128 holds back only",
        ),
        (HELD, "actors waited 4.2 s for training (at most 128 steps ahead, bound 128)"),
        ({"lead/max_lead_steps": 0}, "actors never waited for training (max_lead_steps 0)"),
    ],
)
def test_the_lead_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], metrics: dict[str, float], said: str
) -> None:
    summary = {"num_timesteps": 100, "n_updates": 50, "episodes": 1, "weights_version": 3, "wall_s": 5.0}
    summary |= {"checkpoint": str(tmp_path / "model.zip"), "algorithm": "sac"}
    (tmp_path / "summary.json").write_text(json.dumps({**summary, "counters": {}, "metrics": metrics}))
    print_summary(tmp_path, interrupted=False)
    assert said in capsys.readouterr().out


def test_the_deployable_policy_is_named_with_its_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    summary = {"num_timesteps": 100, "n_updates": 50, "episodes": 1, "weights_version": 3, "wall_s": 5.0}
    summary |= {"checkpoint": str(tmp_path / "model.zip"), "algorithm": "sac", "counters": {}, "metrics": {}}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    policies = tmp_path / "checkpoint" / "policies"
    policies.mkdir(parents=True)
    for version in (2, 10):  # the newest by number, not by name
        (policies / f"v{version}.steady").write_bytes(b"")
    print_summary(tmp_path, interrupted=False, env_args="--env Pendulum-v1 --wrapper history")
    said = capsys.readouterr().out
    assert f"deployable policy: {policies / 'v10.steady'}" in said
    assert (
        f"steady-actor --policy {policies / 'v10.steady'} --deterministic --env Pendulum-v1 --wrapper history"
        in said
    )
