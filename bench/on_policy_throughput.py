"""Throughput of on-policy sampling: env steps per second of Steady PPO with N worker processes vs SB3 PPO
with `SubprocVecEnv(n_envs=N)` (and DummyVecEnv), same Zoo entry and budget, same run; and the per-
rollout barrier wait of Steady's workers (p50/p99: the slowest worker's) free-running and at a fixed
control rate (a smaller budget, `--paced-budget`), with the learner's side of a round (p50 over the last
100 rounds: publish -> every fragment in, the update, the next publish; `round_timing`), and Steady's
steps/s over its training alone (first publish to last round: `rollout/rounds_wall_s`). Steady's wall
time runs from starting the learner to its exit (process starts included); SB3's is `learn()` alone.

    .venv/bin/python bench/on_policy_throughput.py --algo ppo --env Pendulum-v1 --workers 4
    .venv/bin/python bench/on_policy_throughput.py --smoke   # A2C Pendulum-v1, 2 workers, 400 steps: SMOKE
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import _smoke as smoke
from _common import RESULTS, machine_line, write_json
from _on_policy_jobs import Job
from on_policy_parity import Runner, add_common_arguments, apply_smoke


def _barrier(result: dict[str, Any]) -> dict[str, Any]:
    workers = result.get("worker_summaries", [])
    if not workers:
        return {}
    metrics = result.get("metrics", {})
    return {
        **{
            f"learner_{phase}_ms_p50": metrics[f"rollout/round_{phase}_ms"]
            for phase in ("collect", "train", "publish")
            if f"rollout/round_{phase}_ms" in metrics
        },
        "barrier_wait_p50_ms": max(w.get("barrier_wait_p50_ms", 0.0) for w in workers),
        "barrier_wait_p99_ms": max(w.get("barrier_wait_p99_ms", 0.0) for w in workers),
        "rollouts": sum(w.get("rollouts", 0) for w in workers),
        "achieved_hz": min(w.get("achieved_hz", 0.0) for w in workers),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_common_arguments(parser)
    parser.add_argument("--workers", type=int, default=4)
    parser.add_argument("--rates", default="0,30", help="Steady control rates to run (0: free-running)")
    parser.add_argument("--paced-budget", type=int, default=12288, help="budget of the paced Steady runs")
    parser.set_defaults(seeds="0", budget=65536, eval_episodes=1)
    args = parser.parse_args(argv)
    if args.smoke:
        apply_smoke(args, "on_policy_throughput")
        args.workers, args.rates = 2, "0"
    out = args.out or RESULTS / f"on-policy-throughput-{args.algo}-{args.env}-n{args.workers}"
    runner = Runner(out, nice=args.nice, episodes=args.eval_episodes, timeout_s=args.job_timeout_s)
    print(f"machine: {machine_line()}", flush=True)
    seed = int(args.seeds.split(",")[0])
    # the smoke run leaves out DummyVecEnv (on_policy_parity's smoke runs it; the same worker code)
    references = ("sb3-subproc",) if args.smoke else ("sb3-subproc", "sb3")
    jobs = [Job(args.algo, args.env, system, seed, args.workers, args.budget) for system in references]
    jobs += [
        Job(
            args.algo,
            args.env,
            "steady",
            seed,
            args.workers,
            args.paced_budget if float(hz) else args.budget,
            control_hz=float(hz),
        )
        for hz in args.rates.split(",")
    ]
    started = time.perf_counter()
    rows = {}
    for job in jobs:  # one at a time: a throughput figure needs the machine to itself
        result = runner.run(job)
        label = job.system if job.system != "steady" else f"steady@{job.control_hz:g}Hz"
        rows[label] = {
            "steps_per_s": result["num_timesteps"] / result["wall_s"],
            "wall_s": result["wall_s"],
            **_barrier(result),
        }
        rounds_s = result.get("metrics", {}).get("rollout/rounds_wall_s")
        if rounds_s:  # Steady's training alone, as SB3's learn() is timed
            rows[label]["training_steps_per_s"] = result["num_timesteps"] / rounds_s
    base = rows["sb3-subproc"]["steps_per_s"]
    print(
        f"\n{args.algo} {args.env}, {args.workers} workers, {args.budget} steps (ratio to SB3 SubprocVecEnv):"
    )
    for label, row in rows.items():
        extra = ""
        if "barrier_wait_p50_ms" in row:
            p50, p99 = row["barrier_wait_p50_ms"], row["barrier_wait_p99_ms"]
            extra = f"  barrier wait p50 {p50:.1f} ms, p99 {p99:.1f} ms"
            if "learner_train_ms_p50" in row:
                collect, publish = row.get("learner_collect_ms_p50", 0), row.get("learner_publish_ms_p50", 0)
                extra += (
                    f"; learner per round (p50): collect {collect:.1f} ms, "
                    f"train {row['learner_train_ms_p50']:.1f} ms, publish {publish:.1f} ms"
                )
        if "training_steps_per_s" in row:
            training = row["training_steps_per_s"]
            extra = f"  (training alone {training:.0f} steps/s, x{training / base:.2f}){extra}"
        print(f"  {label:16s} {row['steps_per_s']:9.0f} steps/s  x{row['steps_per_s'] / base:.2f}{extra}")
    write_json(
        out / "summary.json",
        {"machine": machine_line(), "wall_s": time.perf_counter() - started, "rows": rows},
    )
    if args.smoke:
        smoke.figures("on_policy_throughput", rows)


if __name__ == "__main__":
    main()
