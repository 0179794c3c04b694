"""`steady` for a PPO run against a real api: created from flags, its workers listed with the rollout
columns the learner's per-worker counters fill, and `runs get` showing the last update and the rounds."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import pytest
from steady_cli.main import EXIT_OK, EXIT_USAGE, main, update_pairs, worker_table

from .conftest import ApiServer


def _run(api: ApiServer, capsys: pytest.CaptureFixture[str]) -> Callable[..., tuple[int, str, str]]:
    def run(*argv: str) -> tuple[int, str, str]:
        capsys.readouterr()
        code = main(["--api-url", api.url, "--token", api.token, *argv])
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run


def _publish(api: ApiServer, run_id: str, messages: list[tuple[str, Any]]) -> None:
    from steady_shared.protocol.codec import encode
    from steady_shared.zenoh.session import ZenohSettings, open_session

    session = open_session(ZenohSettings(connect=(api.zenoh_endpoint,), listen=("tcp/127.0.0.1:0",)))
    try:
        time.sleep(0.5)  # let the session reach the api before publishing
        for key, message in messages:
            session.put(key, encode(message))
        time.sleep(0.5)
    finally:
        session.close()


def test_worker_table_shows_rollout_columns_only_when_reported() -> None:
    sac = [{"slot": 0, "actor_id": "a", "steps": 10, "rollouts": None, "stragglers": None, "stale": None}]
    assert "ROLLOUTS" not in worker_table(sac).splitlines()[0]
    ppo = [
        {"slot": 0, "actor_id": "a", "weights_version": 3, "rollouts": 3, "stragglers": 0, "stale": 0},
        {"slot": 1, "actor_id": "b", "weights_version": 2, "rollouts": 2, "stragglers": 1, "stale": 64},
    ]
    header, first, second = worker_table(ppo).splitlines()
    assert "VERSION" in header and "ROLLOUTS  STRAGGLERS  STALE" in header
    end = header.index("STALE") + len("STALE")
    assert first[:end].endswith("3           0      0") and second[:end].endswith("2           1     64")


def test_update_lines_name_only_what_the_learner_reports() -> None:
    run = {
        "metrics": {"train/approx_kl": 0.0123, "train/clip_fraction": 0.25, "train/actor_loss": 1.0},
        "counters": {"rollout/rounds": 4, "rollout/stragglers": 1, "transport/lost": 0},
    }
    assert update_pairs(run) == [
        ("rollout/rounds", "4"),
        ("rollout/stragglers", "1"),
        ("train/approx_kl", "0.0123"),
        ("train/clip_fraction", "0.25"),
    ]
    assert update_pairs({"metrics": {}, "counters": {}}) == []
    # the learner reports rounds as a metric: shown the same way
    assert update_pairs({"metrics": {"rollout/rounds": 2.0, "rollout/last_round_workers": 4.0}}) == [
        ("rollout/rounds", "2"),
        ("rollout/last_round_workers", "4"),
    ]


def test_a_ppo_run_from_flags_workers_and_update(api: ApiServer, capsys: pytest.CaptureFixture[str]) -> None:
    from steady_shared.protocol.keys import Keys
    from steady_shared.protocol.messages import EpisodeReport, LearnerStatus

    steady = _run(api, capsys)
    code, out, err = steady(
        "runs", "create", "--name", "cli-ppo", "--env", "Pendulum-v1", "--algorithm", "ppo",
        "--workers", "2", "--shared-noise", "--min-workers", "1", "--rollout-timeout-s", "5",
        "-p", "n_steps=64", "-p", "batch_size=32", "--json",
    )  # fmt: skip
    assert code == EXIT_OK, err
    run = json.loads(out)
    spec = run["spec"]
    assert (spec["algorithm"], spec["workers"], spec["shared_noise"], spec["min_workers"]) == (
        "ppo",
        2,
        True,
        1,
    )
    assert spec["rollout_timeout_s"] == 5.0 and spec["hyperparams"] == {"n_steps": 64, "batch_size": 32}
    run_id = run["id"]
    # a key PPO does not have is named before anything is sent
    code, _, err = steady("runs", "create", "--name", "bad", "--env", "Pendulum-v1", "--algorithm", "ppo",
                          "-p", "tau=0.01")  # fmt: skip
    assert code == EXIT_USAGE and "hyperparams.tau: unknown PPO hyperparameter" in err

    assert steady("runs", "start", run_id)[0] == EXIT_OK
    with api.client() as http:
        seeds = [
            http.post(f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": name}).json()["noise_seed"]
            for name in ("arm-a", "arm-b")
        ]
    assert seeds[0] == seeds[1]  # shared_noise: one stream for both
    keys = Keys(run_id)
    status = LearnerStatus(
        run_id=run_id, seq=0, num_timesteps=256, total_timesteps=20_000, n_updates=20, weights_version=2,
        episodes=1,
        counters={
            "rollout/rounds": 2, "rollout/stragglers": 1, "rollout/stale": 64,
            "worker/arm-a/fragments": 2, "worker/arm-a/stragglers": 0, "worker/arm-a/stale": 0,
            "worker/arm-b/fragments": 1, "worker/arm-b/stragglers": 1, "worker/arm-b/stale": 64,
        },
        metrics={"train/approx_kl": 0.0125, "train/clip_fraction": 0.0625, "train/explained_variance": -0.5},
    )  # fmt: skip
    report = EpisodeReport(
        run_id=run_id, actor_id="arm-a", seq=0, policy_version=2, episode=0, steps_total=200, length=200,
        episode_return=-1234.5, continuity_cost=0.75, deterministic=False, achieved_hz=0.0,
        jitter_p99_ms=0.0, dropped_batches=0,
    )  # fmt: skip
    _publish(api, run_id, [(keys.learner_status(), status), (keys.episodes("arm-a"), report)])

    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        workers = json.loads(steady("workers", run_id, "--json")[1])
        if workers[0]["episodes"] == 1 and workers[1]["rollouts"] == 1:
            break
        time.sleep(0.2)
    assert [(w["actor_id"], w["rollouts"], w["stragglers"], w["stale"]) for w in workers] == [
        ("arm-a", 2, 0, 0),
        ("arm-b", 1, 1, 64),
    ]
    table = steady("workers", run_id)[1].splitlines()
    header = table[0]
    assert header.split()[:12] == [
        "SLOT", "ACTOR", "ONLINE", "LAST", "SEEN", "STEPS", "EPISODES", "VERSION", "RETURN", "CONTINUITY",
        "ROLLOUTS", "STRAGGLERS",
    ]  # fmt: skip
    first = table[1][: header.index("STALE") + len("STALE")]
    assert (
        "-1234" in first and "0.75" in first and first.split()[-6:] == ["2", "-1234", "0.75", "2", "0", "0"]
    )
    shown = steady("runs", "get", run_id)[1]
    for line in ("rollout/rounds:", "rollout/stragglers:", "train/approx_kl:", "train/explained_variance:"):
        assert line in shown, shown
    assert "0.0125" in shown and "train/value_loss" not in shown  # only what the learner reported
