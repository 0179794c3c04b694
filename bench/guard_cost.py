"""What the learner's training fail-safe costs (steady_learner.sac.guard): one snapshot (taken after each
weights publish), the finiteness check (after each train() chunk) and a restore, next to the train()
chunk itself, for the paper's network (net_arch [400, 300]) and the demo's ([64, 64]).

    .venv/bin/python bench/guard_cost.py [--repeats 50] [--chunk 16] [--threads 1]
    .venv/bin/python bench/guard_cost.py --smoke   # 3 repeats of 2-step chunks: SMOKE figures

Prints one JSON line per network with median milliseconds.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import _smoke as smoke
import numpy as np
import torch
from stable_baselines3.common.logger import configure
from steady_learner.sac.guard import TrainingGuard
from steady_learner.sac.model import build_sac
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.sac import SACParams
from steady_shared.protocol.messages import BoxSpace


def median_ms(action: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        action()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def measure(net_arch: list[int], obs_dim: int, act_dim: int, repeats: int, chunk: int, logs: Path) -> dict:
    params = SACParams.from_zoo(
        {
            "learning_starts": 0,
            "batch_size": 256,
            "buffer_size": 10_000,
            "policy_kwargs": {"net_arch": net_arch},
        }
    )
    model = build_sac(
        params,
        Exploration.parse("gsde"),
        BoxSpace.of(np.full(obs_dim, -10.0, np.float32), np.full(obs_dim, 10.0, np.float32)),
        BoxSpace.of(np.full(act_dim, -1.0, np.float32), np.full(act_dim, 1.0, np.float32)),
        seed=0,
        tensorboard_log=None,
        device="cpu",
    )
    model.set_logger(configure(str(logs), []))
    model._total_timesteps = 10**6
    rng = np.random.default_rng(0)
    for _ in range(2000):
        obs = rng.normal(size=(1, obs_dim)).astype(np.float32)
        action = rng.uniform(-1, 1, (1, act_dim)).astype(np.float32)
        model.replay_buffer.add(obs, obs, action, rng.normal(size=1), np.array([False]), [{}])  # type: ignore[union-attr]
    guard = TrainingGuard(model)
    guard.train(chunk, 256)  # Adam moments exist from here on, so the snapshot copies them too
    parameters = sum(p.numel() for p in model.policy.parameters())
    return {
        "net_arch": net_arch,
        "obs_dim": obs_dim,
        "act_dim": act_dim,
        "parameters": parameters,
        "train_chunk_ms": median_ms(
            lambda: model.train(gradient_steps=chunk, batch_size=256), max(5, repeats // 5)
        ),
        "chunk": chunk,
        "snapshot_ms": median_ms(guard.snapshot, repeats),
        "check_ms": median_ms(guard.finite, repeats),
        "restore_ms": median_ms(guard.restore, repeats),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--chunk", type=int, default=16)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--logs", type=Path, default=Path("/tmp/steady-guard-cost"))
    smoke.add_flag(parser)
    args = parser.parse_args()
    if args.smoke:
        smoke.banner("guard_cost")
        args.repeats, args.chunk, args.logs = 3, 2, smoke.out("guard_cost")
    torch.set_num_threads(args.threads)
    rows = []
    for net_arch, obs_dim, act_dim in (([400, 300], 26, 6), ([64, 64], 3, 1)):
        rows.append(measure(net_arch, obs_dim, act_dim, args.repeats, args.chunk, args.logs))
        print(json.dumps(rows[-1]), flush=True)
    if args.smoke:
        smoke.figures("guard_cost", {str(row["net_arch"]): row for row in rows})


if __name__ == "__main__":
    main()
