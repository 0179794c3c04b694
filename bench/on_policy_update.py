"""The learner's share of an on-policy barrier: seconds from a round's last fragment to the next version.

For the RL Zoo entries in ``configs/ppo.yml`` / ``configs/a2c.yml`` (Pendulum-v1: PPO 4 workers x 1024
steps, 10 epochs of minibatch 64; A2C 8 workers x 8 steps, normalize), ``OnPolicyAlgorithm`` is built
for Pendulum's spaces and fed ``--rounds`` synthetic rounds (random observations and unclipped
actions, rewards of Pendulum's scale, some time-limit truncations). For each round three phases are
timed with ``time.perf_counter``:

- ``assemble``: stacking the fragments, normalization (A2C) and ``fill_rollout_buffer`` (values and
  log-probabilities recomputed, GAE);
- ``train``: ``model.train()`` through the guard (the policy/optimizer snapshot included);
- ``export``: ``export()`` of the next version's arrays (what publishing encodes).

Median and max over the rounds, in ms. The first round is left out (torch warm-up). CPU, torch
threads as given (``--threads``, default 1 like the tests).

    .venv/bin/python bench/on_policy_update.py --rounds 10
    .venv/bin/python bench/on_policy_update.py --smoke   # 1 timed round per entry: SMOKE figures
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import _smoke as smoke
import numpy as np
import torch
from steady_learner.common.params import load_params_for
from steady_learner.on_policy.algorithm import OnPolicyAlgorithm
from steady_learner.settings import LearnerSettings
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.on_policy import A2CParams, PPOParams
from steady_shared.protocol.messages import BoxSpace, TransitionBatch
from steady_shared.zenoh.session import ZenohSettings

ROOT = Path(__file__).resolve().parent.parent
OBS = BoxSpace.of(np.array([-1.0, -1.0, -8.0]), np.array([1.0, 1.0, 8.0]))
ACT = BoxSpace.of(np.array([-2.0]), np.array([2.0]))


def fragment(actor: str, seq: int, version: int, n: int, rng: np.random.Generator) -> TransitionBatch:
    truncated = np.zeros(n, bool)
    truncated[199::200] = True  # Pendulum's 200-step time limit
    return TransitionBatch(
        run_id="bench",
        actor_id=actor,
        seq=seq,
        policy_version=version,
        observations=rng.uniform(-1, 1, (n, 3)).astype(np.float32),
        actions=rng.normal(0, 1.5, (n, 1)).astype(np.float32),
        rewards=rng.uniform(-16, 0, n).astype(np.float32),
        next_observations=rng.uniform(-1, 1, (n, 3)).astype(np.float32),
        terminated=np.zeros(n, bool),
        truncated=truncated,
        incarnation=1,
    )


def measure(algo: str, rounds: int, run_dir: Path) -> dict[str, Any]:
    params = load_params_for(algo, str(ROOT / "configs" / f"{algo}.yml"), [], env_id="Pendulum-v1")
    assert isinstance(params, PPOParams | A2CParams)
    # the Zoo's budget ends PPO after 25 rounds; the timing wants --rounds of them (the schedules'
    # progress is not what is timed)
    needed = (rounds + 1) * params.n_envs * params.n_steps
    params = dataclasses.replace(params, n_timesteps=max(params.n_timesteps, needed))
    settings = LearnerSettings(run_id="bench", run_dir=run_dir, zenoh=ZenohSettings(), algorithm=algo)
    algorithm = OnPolicyAlgorithm(settings, params, Exploration.parse("gsde"))
    algorithm.build(OBS, ACT)
    algorithm.export()
    algorithm.on_published(0, 0.0)
    rng = np.random.default_rng(0)
    phases: dict[str, list[float]] = {"assemble": [], "train": [], "export": []}
    guard = algorithm._guard
    assert guard is not None
    inner_train = guard.train
    timed: dict[str, float] = {}

    def train_timed() -> bool:
        start = time.perf_counter()
        ok = inner_train()
        timed["train"] = time.perf_counter() - start
        return ok

    setattr(guard, "train", train_timed)  # noqa: B010 - time the update inside algorithm.train()
    for version in range(rounds + 1):
        for k in range(params.n_envs):
            algorithm.add(fragment(f"w{k}", version, version, params.n_steps, rng), 0)
        start = time.perf_counter()
        assert algorithm.train(float(version))
        total = time.perf_counter() - start
        start = time.perf_counter()
        algorithm.export()
        exported = time.perf_counter() - start
        algorithm.on_published(version + 1, float(version))
        if version == 0:
            continue  # warm-up
        phases["assemble"].append(total - timed["train"])
        phases["train"].append(timed["train"])
        phases["export"].append(exported)
    return {
        "algo": algo,
        "workers": params.n_envs,
        "n_steps": params.n_steps,
        "rounds": rounds,
        **{
            f"{name}_ms": {"median": 1000 * statistics.median(v), "max": 1000 * max(v)}
            for name, v in phases.items()
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    smoke.add_flag(parser)
    args = parser.parse_args()
    if args.smoke:
        smoke.banner("on_policy_update")
        args.rounds = 1
    torch.set_num_threads(args.threads)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for algo in ("ppo", "a2c"):
            rows.append(measure(algo, args.rounds, Path(tmp) / algo))
            print(json.dumps(rows[-1]), flush=True)
    if args.smoke:
        smoke.figures("on_policy_update", {row["algo"]: row for row in rows})


if __name__ == "__main__":
    main()
