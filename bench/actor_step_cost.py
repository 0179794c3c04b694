"""Per-step cost of choosing a gSDE action: numpy policy (what actors run) vs SB3's ``predict``.

Both sides use the same weights (exported from one SB3 SAC with ``use_sde=True``), the same random
observations and the same resample schedule (a new exploration matrix every ``--sample-freq``
steps, timed inside the step that draws it, so the mean is the amortised cost):

1. numpy: ``GSDENoise.resample()`` when due, then ``SACActorPolicy.act(obs, theta)``;
2. SB3: ``model.actor.reset_noise()`` when due, then ``model.predict(obs, deterministic=False)``.

The SAC is built on a tiny custom Box env with the requested dims (HalfCheetah's 26/6 by default),
so no simulator is needed.  Prints median / p99 / mean per step in microseconds and the speed-up.
The implementations take turns of ``--block`` steps (numpy, resample alone, act alone, SB3, then
again), so a burst of load on a shared machine weighs on each alike; the ratio is within one run.

    .venv/bin/python bench/actor_step_cost.py --iterations 5000 --net-arch 400,300
    .venv/bin/python bench/actor_step_cost.py --smoke   # 200 steps of each: SMOKE figures
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import _smoke as smoke
import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from steady_learner.sac.export import action_bounds, export_actor
from steady_shared.exploration.gsde import NoiseSchedule
from steady_shared.policies.sac_actor import SACActorPolicy


class _BoxEnv(gym.Env[np.ndarray, np.ndarray]):
    """Stand-in env that only provides the observation and action spaces."""

    def __init__(self, obs_dim: int, act_dim: int) -> None:
        self._obs_dim = obs_dim
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(act_dim,), dtype=np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        return np.zeros(self._obs_dim, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return np.zeros(self._obs_dim, dtype=np.float32), 0.0, False, False, {}


def _time_interleaved(
    steps: dict[str, Callable[[int, np.ndarray], np.ndarray]],
    observations: np.ndarray,
    warmup: int,
    block: int,
) -> dict[str, np.ndarray]:
    """Wall time in microseconds of ``step(t, obs)`` for every observation and every step function,
    taken in turns of ``block`` steps (after ``warmup`` untimed calls of each), so a burst of load
    on this shared machine falls on all of them alike instead of on whichever ran at the time."""
    for step in steps.values():
        for t in range(warmup):
            step(t, observations[t % len(observations)])
    times = {name: np.empty(len(observations), dtype=np.float64) for name in steps}
    clock = time.perf_counter_ns
    for start in range(0, len(observations), block):
        for name, step in steps.items():
            out = times[name]
            for t in range(start, min(start + block, len(observations))):
                obs = observations[t]
                begin = clock()
                step(t, obs)
                out[t] = clock() - begin
    return {name: us / 1e3 for name, us in times.items()}


def _summary(name: str, us: np.ndarray) -> str:
    return (
        f"{name:<34} median {np.median(us):8.1f} us   p99 {np.percentile(us, 99):8.1f} us   "
        f"mean {us.mean():8.1f} us"
    )


def main(argv: list[str] | None = None) -> None:
    """Parse the arguments, run both timings and print the comparison."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--iterations", type=int, default=5000, help="timed steps per implementation")
    parser.add_argument("--warmup", type=int, default=200, help="untimed steps before timing")
    parser.add_argument("--net-arch", default="400,300", help="hidden layer sizes, comma separated")
    parser.add_argument("--obs-dim", type=int, default=26)
    parser.add_argument("--act-dim", type=int, default=6)
    parser.add_argument("--sample-freq", type=int, default=8, help="gSDE resample interval in steps")
    parser.add_argument("--torch-threads", type=int, default=1, help="torch intra-op threads for SB3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--block", type=int, default=200, help="steps each implementation takes per turn (timed in turns)"
    )
    smoke.add_flag(parser)
    args = parser.parse_args(argv)
    if args.smoke:
        smoke.banner("actor_step_cost")
        args.iterations, args.warmup = 200, 20
    if args.iterations < 1 or args.warmup < 0 or args.block < 1:
        parser.error("--iterations and --block must be >= 1 and --warmup >= 0")
    try:
        net_arch = [int(x) for x in args.net_arch.split(",") if x.strip()]
    except ValueError:
        parser.error(f"--net-arch must be comma-separated integers, got {args.net_arch!r}")
    schedule = NoiseSchedule(args.sample_freq)
    torch.set_num_threads(args.torch_threads)

    model = SAC(
        "MlpPolicy",
        _BoxEnv(args.obs_dim, args.act_dim),
        use_sde=True,
        buffer_size=1,
        device="cpu",
        seed=args.seed,
        policy_kwargs=dict(net_arch=net_arch),
    )
    arrays, config = export_actor(model)
    policy = SACActorPolicy.from_arrays(arrays, config, *action_bounds(model))
    noise = policy.new_noise(args.seed)
    rng = np.random.default_rng(args.seed)
    observations = rng.standard_normal((args.iterations, args.obs_dim)).astype(np.float32)
    period = schedule.sample_freq if schedule.sample_freq > 0 else 1_000

    def numpy_step(t: int, obs: np.ndarray) -> np.ndarray:
        if schedule.should_resample(t % period):
            noise.resample()
        return policy.act(obs, noise.exploration_matrix)

    def sb3_step(t: int, obs: np.ndarray) -> np.ndarray:
        if schedule.should_resample(t % period):
            model.actor.reset_noise()
        action, _ = model.predict(obs, deterministic=False)
        return action

    # sanity: with SB3's matrix copied into numpy, both produce the same action
    model.actor.reset_noise()
    theta = model.actor.action_dist.exploration_mat.detach().numpy()
    diff = max(
        float(np.abs(policy.act(o, theta) - model.predict(o, deterministic=False)[0]).max())
        for o in observations[:50]
    )

    timed = _time_interleaved(
        {
            "numpy": numpy_step,
            "resample": lambda t, obs: noise.resample(),
            "act": lambda t, obs: policy.act(obs, noise.exploration_matrix),
            "sb3": sb3_step,
        },
        observations,
        args.warmup,
        block=max(1, min(args.block, args.iterations)),
    )
    np_us, resample_us, act_us, sb3_us = timed["numpy"], timed["resample"], timed["act"], timed["sb3"]

    print(
        f"net_arch={net_arch} obs_dim={args.obs_dim} act_dim={args.act_dim} sample_freq={args.sample_freq} "
        f"iterations={args.iterations} block={args.block} torch_threads={args.torch_threads} "
        f"activation={config.activation}"
    )
    print(f"max |numpy - SB3| action difference on 50 observations: {diff:.2e}")
    print(_summary("numpy act() alone", act_us))
    print(_summary("numpy GSDENoise.resample() alone", resample_us))
    print(_summary("numpy policy + gSDE resample", np_us))
    print(_summary("SB3 predict(deterministic=False)", sb3_us))
    print(
        f"speed-up: median x{np.median(sb3_us) / np.median(np_us):.1f}, "
        f"p99 x{np.percentile(sb3_us, 99) / np.percentile(np_us, 99):.1f}, "
        f"mean x{sb3_us.mean() / np_us.mean():.1f}"
    )
    if args.smoke:
        smoke.require(diff < 1e-4, f"numpy and SB3 actions differ by {diff:.2e}")
        smoke.figures(
            "actor_step_cost",
            {
                "max_action_difference": diff,
                "numpy_policy_gsde_median_us": float(np.median(np_us)),
                "sb3_predict_median_us": float(np.median(sb3_us)),
            },
        )


if __name__ == "__main__":
    main()
