"""Learning parity for PPO / A2C: Steady with N worker processes vs SB3 with `n_envs=N`, same Zoo entry.

Per seed it trains both (at most `--jobs` at a time; `_on_policy_jobs.py` says how each is run) and
evaluates both final models with the same code: deterministic episodes on a fresh env seeded
`10_000 + seed`, observation statistics frozen. Results go to `--out` as they come (one JSON per
job, `results.csv`); a rerun with the same `--out` skips finished jobs.

    .venv/bin/python bench/on_policy_parity.py --algo ppo --env Pendulum-v1 --seeds 0,1,2
    .venv/bin/python bench/on_policy_parity.py --algo a2c --env Pendulum-v1 --budget 200000
    .venv/bin/python bench/on_policy_parity.py --smoke   # A2C Pendulum-v1, 2 workers, 400 steps: SMOKE
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import _smoke as smoke
from _common import (
    RESULTS,
    append_csv,
    earlier_result,
    machine_line,
    write_json,
)
from _on_policy_jobs import Job, evaluate, mean_std, sb3_job, steady_job
from _zoo_on_policy import load_entry

CSV_COLUMNS = (
    "algo",
    "env",
    "system",
    "shared_noise",
    "workers",
    "seed",
    "budget",
    "eval_mean",
    "eval_std",
    "eval_continuity_cost",
    "train_continuity_cost",
    "wall_s",
    "num_timesteps",
)


class Runner:
    """Runs jobs once each (results cached under `out`), thread-safe."""

    def __init__(self, out: Path, *, nice: int, episodes: int, timeout_s: float) -> None:
        self.out = out
        self.nice = nice
        self.episodes = episodes
        self.timeout_s = timeout_s
        self.lock = threading.Lock()
        out.mkdir(parents=True, exist_ok=True)

    def run(self, job: Job) -> dict[str, Any]:
        job_dir = self.out / job.name
        path = job_dir / "result.json"
        if (earlier := earlier_result(path, job.name)) is not None:
            return earlier
        print(f"[{time.strftime('%H:%M:%S')}] start {job.name}", flush=True)
        if job.system == "steady":
            trained = steady_job(job, job_dir, nice=self.nice, timeout_s=self.timeout_s)
        else:
            trained = sb3_job(job, job_dir, nice=self.nice, timeout_s=self.timeout_s)
        result = {
            "algo": job.algo,
            "env": job.env,
            "system": job.system,
            "shared_noise": job.shared_noise,
            "workers": job.workers,
            "seed": job.seed,
            "budget": job.budget,
            "train_continuity_cost": trained.get("metrics", {}).get("rollout/continuity_cost"),
            **trained,
            **evaluate(job, trained, episodes=self.episodes, nice=self.nice),
        }
        write_json(path, result)
        with self.lock:
            append_csv(self.out / "results.csv", {k: result.get(k) for k in CSV_COLUMNS})
        print(
            f"[{time.strftime('%H:%M:%S')}] done {job.name}: eval {result['eval_mean']:.1f} "
            f"+- {result['eval_std']:.1f}, {result['wall_s']:.0f} s",
            flush=True,
        )
        return result

    def run_all(self, jobs: list[Job], parallel: int) -> list[dict[str, Any]]:
        results: list[dict[str, Any]] = []
        with ThreadPoolExecutor(parallel) as pool:
            for future in [pool.submit(self.run, job) for job in jobs]:
                try:
                    results.append(future.result())
                except Exception as error:  # keep the other jobs' results
                    print(f"job failed: {error}", file=sys.stderr, flush=True)
        return results


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", choices=("ppo", "a2c"), default="ppo")
    parser.add_argument("--env", default="Pendulum-v1", help="an entry of the Zoo's ppo.yml / a2c.yml")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--budget", type=int, default=None, help="env steps (default: the Zoo n_timesteps)")
    parser.add_argument("--jobs", type=int, default=1, help="jobs at once")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--control-hz", type=float, default=0.0, help="Steady workers' rate (0: free)")
    parser.add_argument("--nice", type=int, default=5)
    parser.add_argument("--job-timeout-s", type=float, default=5400.0)
    parser.add_argument("--out", type=Path, default=None)
    smoke.add_flag(parser)


def apply_smoke(args: argparse.Namespace, name: str) -> None:
    """--smoke for the on-policy benchmarks: A2C on Pendulum-v1 (8-step rounds, normalization) with 2
    workers, 400 steps, one seed, one evaluation episode, results in a temporary folder."""
    smoke.banner(name)
    args.algo, args.env, args.seeds, args.budget, args.eval_episodes = "a2c", "Pendulum-v1", "0", 400, 1
    args.jobs, args.control_hz, args.job_timeout_s = 1, 0.0, 300.0
    args.out = args.out or smoke.out(name)


def smoke_report(name: str, results: list[dict[str, Any]], expected: int) -> None:
    """Fail unless every job finished; print their figures labelled as smoke figures."""
    smoke.require(len(results) == expected, f"{expected - len(results)} of {expected} jobs failed")
    keys = ("num_timesteps", "wall_s", "eval_mean", "eval_continuity_cost", "train_continuity_cost")
    smoke.figures(
        name,
        {
            f"{r['system']}{'-shared' if r.get('shared_noise') else ''}-n{r['workers']}": {
                k: r.get(k) for k in keys
            }
            for r in results
        },
    )


def seeds_of(text: str) -> list[int]:
    return [int(s) for s in text.split(",") if s.strip()]


def summarize(results: list[dict[str, Any]], key: str) -> dict[str, Any]:
    """Mean/std of eval return and continuity cost per value of `key` (e.g. system)."""
    table: dict[str, Any] = {}
    for value in sorted({str(r[key]) for r in results}):
        rows = sorted((r for r in results if str(r[key]) == value), key=lambda r: r["seed"])
        returns = [r["eval_mean"] for r in rows]
        mean, std = mean_std(returns)
        costs = [r["train_continuity_cost"] for r in rows if r.get("train_continuity_cost") is not None]
        table[value] = {
            "per_seed": {r["seed"]: r["eval_mean"] for r in rows},
            "eval_mean": mean,
            "eval_std": std,
            "eval_continuity_cost": mean_std([r["eval_continuity_cost"] for r in rows])[0],
            "train_continuity_cost": mean_std(costs)[0] if costs else None,
            "wall_s": [round(r["wall_s"], 1) for r in rows],
        }
        print(
            f"  {value:14s} return {mean:9.1f} +- {std:6.1f}  per seed "
            f"{', '.join(f'{v:.1f}' for v in returns)}  "
            f"eval continuity {table[value]['eval_continuity_cost']:.3f}"
            + (f"  train continuity {table[value]['train_continuity_cost']:.3f}" if costs else ""),
            flush=True,
        )
    return table


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_common_arguments(parser)
    parser.add_argument("--workers", type=int, default=None, help="default: the entry's n_envs")
    args = parser.parse_args(argv)
    if args.smoke:
        apply_smoke(args, "on_policy_parity")
        args.workers = 2
    entry = load_entry(args.algo, args.env)
    budget = args.budget or int(entry["n_timesteps"])
    workers = args.workers or int(entry.get("n_envs", 1))
    out = args.out or RESULTS / f"on-policy-parity-{args.algo}-{args.env}"
    runner = Runner(out, nice=args.nice, episodes=args.eval_episodes, timeout_s=args.job_timeout_s)
    print(f"machine: {machine_line()}", flush=True)
    print(
        f"{args.algo} {args.env}: budget {budget}, {workers} workers, seeds {args.seeds}, out {out}",
        flush=True,
    )
    jobs = [
        Job(args.algo, args.env, system, seed, workers, budget, control_hz=args.control_hz)
        for seed in seeds_of(args.seeds)
        for system in ("steady", "sb3")
    ]
    started = time.perf_counter()
    results = runner.run_all(jobs, args.jobs)
    print(f"\n{args.algo} {args.env}, {budget} steps, {workers} workers: deterministic eval return")
    table = summarize(results, "system")
    if args.smoke:
        smoke_report("on_policy_parity", results, len(jobs))
    write_json(
        out / "summary.json",
        {
            "machine": machine_line(),
            "wall_s": time.perf_counter() - started,
            "budget": budget,
            "systems": table,
        },
    )


if __name__ == "__main__":
    main()
