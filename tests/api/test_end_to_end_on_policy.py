"""End to end, PPO and A2C with gSDE through the api: the api starts the real learner with `--algo`,
two real actors join with only the api URL, a robot token and the run id and run the rollout loop, the
run trains its rounds and finishes; the per-worker rollouts, the update's metrics, each worker's
matrix (one stream with `shared_noise`, one per worker without) show over REST, and the checkpoint
opens with PPO.load / A2C.load."""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from .conftest import ApiServer, make_token, start_api, wait_until
from .test_end_to_end import Actor, create, run_state

pytestmark = pytest.mark.timeout(240)

WORKERS = 2
CASES: dict[str, tuple[int, int, dict[str, Any], bool]] = {
    # algorithm: (n_steps, rounds, extra hyperparameters, shared_noise); each worker steps 256 > 200
    "ppo": (128, 2, {"batch_size": 64, "n_epochs": 2}, True),
    "a2c": (32, 8, {}, False),
}
UPDATE = {
    # what SB3 logs for each update (A2C has no ratio to clip, so no approx_kl or clip_fraction)
    "ppo": ("train/approx_kl", "train/clip_fraction", "train/explained_variance", "train/std"),
    "a2c": ("train/policy_loss", "train/value_loss", "train/explained_variance", "train/std"),
}


@pytest.fixture(scope="module")
def local_api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ApiServer]:
    server = start_api(
        tmp_path_factory.mktemp("e2e-ppo"),
        executor="local",
        env={"STEADY_LEARNER_EXTRA_ARGS": '["--log-every-s", "1"]'},
    )
    try:
        yield server
    finally:
        server.stop()
        server.kill_learners()


@pytest.mark.process
@pytest.mark.parametrize("algorithm", sorted(CASES))
def test_on_policy_run_over_rest(local_api: ApiServer, tmp_path: Path, algorithm: str) -> None:
    from stable_baselines3 import A2C, PPO

    n_steps, rounds, extra, shared = CASES[algorithm]
    budget = rounds * WORKERS * n_steps
    with local_api.client() as admin:
        run_id = create(
            admin,
            name=f"e2e-{algorithm}",
            algorithm=algorithm,
            hyperparams={
                "n_envs": WORKERS,
                "n_steps": n_steps,
                "use_sde": True,
                "sde_sample_freq": 4,
                "policy_kwargs": {"net_arch": {"pi": [16], "vf": [16]}},
                **extra,
            },
            shared_noise=shared,
            rollout_timeout_s=0.0,  # a round waits for both workers: no straggler on a loaded machine
            total_timesteps=budget,
            seed=5,
        )
        admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
        token = make_token(admin, "robot", run_id)
        for i in range(WORKERS):
            (tmp_path / f"w{i}").mkdir()
        actors = [Actor(local_api, token, run_id, tmp_path / f"w{i}") for i in range(WORKERS)]
        try:
            finished = wait_until(
                lambda: (r := run_state(admin, run_id))["state"] in ("finished", "failed") and r,
                180,
                "the run to finish its budget",
                every_s=0.5,
            )
            assert finished["state"] == "finished", finished["error"]
            for actor in actors:
                assert actor.wait(60) == 0, actor.log()
        finally:
            for actor in actors:
                actor.kill()

        assert finished["num_timesteps"] == budget and finished["n_updates"] > 0
        counters, metrics = finished["counters"], finished["metrics"]
        assert metrics["rollout/rounds"] == rounds and metrics["rollout/last_round_workers"] == WORKERS
        assert counters.get("rollout/stragglers", 0) == 0
        for name in UPDATE[algorithm]:
            assert name in metrics, (name, sorted(metrics))

        workers: list[dict[str, Any]] = admin.get(f"/api/v1/runs/{run_id}/workers").json()
        assert [w["slot"] for w in workers] == [0, 1]
        # shared_noise: one stream for both; else one per worker
        assert (workers[0]["noise_seed"] == workers[1]["noise_seed"]) == shared
        per_worker = any(name.startswith("worker/") for name in counters)
        for worker in workers:
            # the learner's worker/{actor_id}/* counters, or null where it reports none
            expected = (rounds, 0, 0) if per_worker else (None, None, None)
            assert (worker["rollouts"], worker["stragglers"], worker["stale"]) == expected, (worker, counters)
            # each worker stepped rounds * n_steps = 256 > 200: its first episode was reported
            assert worker["episodes"] >= 1 and worker["last_return"] is not None, worker
            assert worker["weights_version"] is not None and worker["continuity_cost"] is not None
        summaries = [actor.summary() for actor in actors]
        # a worker may collect one more rollout with the last weights before the stop reaches it
        assert all(s["rollouts"] >= rounds for s in summaries), summaries

        noises = [admin.get(f"/api/v1/runs/{run_id}/workers/{slot}/noise").json() for slot in (0, 1)]
        for noise in noises:
            assert (noise["latent_dim"], noise["action_dim"], noise["strategy"]) == (16, 1, "gsde"), noise
            assert noise["resample_count"] > 0 and noise["exploration_matrix"] is not None
        if noises[0]["resample_count"] == noises[1]["resample_count"]:  # the same draw of each stream
            same = noises[0]["exploration_matrix"] == noises[1]["exploration_matrix"]
            assert same == shared

        series = admin.get(f"/api/v1/runs/{run_id}/metrics").json()["series"]
        for name in ("episode/return", UPDATE[algorithm][0], "policy/std"):
            assert series.get(name), (name, sorted(series))

        checkpoints = {c["name"]: c for c in admin.get(f"/api/v1/runs/{run_id}/checkpoints").json()}
        assert checkpoints["model.zip"]["num_timesteps"] == budget
        download = admin.get(f"/api/v1/runs/{run_id}/checkpoints/model.zip")
        assert download.status_code == 200
        loader: type[PPO] | type[A2C] = PPO if algorithm == "ppo" else A2C
        model = loader.load(io.BytesIO(download.content), device="cpu")
        assert model.num_timesteps == budget and model.use_sde
        action, _ = model.predict(np.zeros(3, np.float32), deterministic=True)
        assert action.shape == (1,)
