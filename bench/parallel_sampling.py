"""Parallel-sampling ablation (the paper's `fig:ablation-parallel`): Steady PPO/A2C where every worker
samples its own gSDE exploration matrix vs one where all workers share one noise stream, for several
worker counts, same budget and seeds. Prints deterministic eval return and continuity cost (of the
training episodes, from the learner's summary, and of the evaluation episodes) side by side.

    .venv/bin/python bench/parallel_sampling.py --algo ppo --env Pendulum-v1 --workers 4,16 --seeds 0,1,2
    .venv/bin/python bench/parallel_sampling.py --smoke   # A2C Pendulum-v1, 2 workers, 400 steps: SMOKE
"""

from __future__ import annotations

import argparse
import time

import _smoke as smoke
from _common import RESULTS, machine_line, write_json
from _on_policy_jobs import Job
from _zoo_on_policy import load_entry
from on_policy_parity import Runner, add_common_arguments, apply_smoke, seeds_of, smoke_report, summarize


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_common_arguments(parser)
    parser.add_argument("--workers", default="4,16", help="comma-separated worker counts")
    args = parser.parse_args(argv)
    if args.smoke:
        apply_smoke(args, "parallel_sampling")
        args.workers = "2"
    budget = args.budget or int(load_entry(args.algo, args.env)["n_timesteps"])
    counts = [int(n) for n in args.workers.split(",") if n.strip()]
    out = args.out or RESULTS / f"parallel-sampling-{args.algo}-{args.env}"
    runner = Runner(out, nice=args.nice, episodes=args.eval_episodes, timeout_s=args.job_timeout_s)
    print(f"machine: {machine_line()}", flush=True)
    started = time.perf_counter()
    table = {}
    everything = []
    for workers in counts:
        jobs = [
            Job(
                args.algo,
                args.env,
                "steady",
                seed,
                workers,
                budget,
                shared_noise=shared,
                control_hz=args.control_hz,
            )
            for seed in seeds_of(args.seeds)
            for shared in (False, True)
        ]
        results = runner.run_all(jobs, args.jobs)
        if args.smoke:
            smoke.require(len(results) == len(jobs), f"{len(jobs) - len(results)} of {len(jobs)} jobs failed")
        everything += results
        print(f"\n{args.algo} {args.env}, {budget} steps, {workers} workers (shared_noise False / True):")
        table[workers] = summarize(results, "shared_noise")
    write_json(
        out / "summary.json",
        {"machine": machine_line(), "wall_s": time.perf_counter() - started, "by_workers": table},
    )
    if args.smoke:
        smoke_report("parallel_sampling", everything, len(everything))


if __name__ == "__main__":
    main()
