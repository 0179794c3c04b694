"""Demonstrations and interventions against neither (issue 16): SAC with gSDE on Pendulum-v1 trained by
steady-local (one unpaced robot and an evaluation actor), in three arms over the same seeds:

- none: the robot explores on its own;
- demos: the run also learns from expert demonstrations (`--demos`, `--demo-ratio 0.5`), recorded first
  with Steady's own recorder (`steady_actor.recorder`, a Minari dataset) from the scripted swing-up
  expert (`steady_actor.intervention.experts:pendulum_swingup`);
- demos + interventions: the same, and a scripted person catches the pendulum near the top during
  training for at most 20 steps at a time, then leaves the policy alone for 20
  (`--intervene ...:pendulum_rescue`).

The figure is the env steps each run needs until a deterministic evaluation of the policy alone
(never intervened) reaches the threshold return, from the learner's evaluations (every
--eval-every steps, 5 episodes); a run that never reaches it counts as its budget and is marked.

    .venv/bin/python bench/demos.py                     # 3 seeds, 6000 steps, threshold -400
    .venv/bin/python bench/demos.py --seeds 0 --budget 3000
    .venv/bin/python bench/demos.py --smoke             # 1 seed, 300 steps: SMOKE figures only
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import _smoke as smoke
import gymnasium as gym
from _common import RESULTS, machine_line, write_json

REPO = Path(__file__).resolve().parents[1]
ARMS = {
    "none": [],
    "demos": ["--demos", "{demos}", "--demo-ratio", "0.5"],
    "demos+interventions": [
        "--demos",
        "{demos}",
        "--demo-ratio",
        "0.5",
        "--intervene",
        "steady_actor.intervention.experts:pendulum_rescue",
    ],
}


def record_expert(folder: Path, episodes: int) -> dict[str, float]:
    """`episodes` swing-up episodes into a Minari dataset at `folder`; their mean return."""
    from steady_actor.intervention.experts import pendulum_swingup
    from steady_actor.recorder import EpisodeRecorder

    env = gym.make("Pendulum-v1")
    recorder = EpisodeRecorder(folder, env, "expert")
    returns = []
    for seed in range(episodes):
        obs, _ = env.reset(seed=10_000 + seed)
        recorder.begin(obs, deterministic=False, seed=10_000 + seed)
        total, done = 0.0, False
        while not done:
            action = pendulum_swingup(obs, 0)
            obs, reward, terminated, truncated, _ = env.step(action)
            recorder.step(action, float(reward), obs, terminated, truncated, intervened=True)
            total += float(reward)
            done = terminated or truncated
        recorder.end(cut=False)
        returns.append(total)
    recorder.close()
    if recorder.episodes_written != episodes:
        raise SystemExit(f"recorded {recorder.episodes_written} of {episodes} expert episodes")
    return {"episodes": episodes, "mean_return": statistics.fmean(returns)}


def run_arm(arm: str, seed: int, args: argparse.Namespace, demos: Path, out: Path) -> dict[str, Any]:
    run_id = f"{arm.replace('+', '-and-')}-{seed}"
    command = [
        sys.executable,
        "-m",
        "steady_launcher.main",
        "--env",
        "Pendulum-v1",
        "--hyperparams",
        str(REPO / "configs" / "sac.yml"),
        "--hyperparams-entry",
        "Pendulum-demo",
        "-p",
        f"learning_starts={args.learning_starts}",
        "--total-timesteps",
        str(args.budget),
        "--actors",
        "1",
        "--seed",
        str(seed),
        "--eval-every-steps",
        str(args.eval_every),
        "--eval-episodes",
        "5",
        "--final-eval-episodes",
        "0",
        "--run-id",
        run_id,
        "--runs-dir",
        str(out / "runs"),
        "--quiet",
        *[part.format(demos=demos) for part in ARMS[arm]],
    ]
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, timeout=args.job_timeout_s)
    wall = time.perf_counter() - started
    summary_path = out / "runs" / run_id / "summary.json"
    if done.returncode != 0 or not summary_path.exists():
        print(done.stdout[-2000:], done.stderr[-2000:], file=sys.stderr)
        raise SystemExit(f"{run_id}: steady-local exited {done.returncode}")
    summary = json.loads(summary_path.read_text())
    evaluations = [(e["num_timesteps"], e["mean_return"]) for e in summary.get("evaluations", [])]
    reached = next((steps for steps, mean in evaluations if mean >= args.threshold), None)
    return {
        "arm": arm,
        "seed": seed,
        "steps_to_threshold": reached if reached is not None else args.budget,
        "reached": reached is not None,
        "evaluations": evaluations,
        "last_eval_return": evaluations[-1][1] if evaluations else None,
        "intervention_rate": summary["metrics"].get("rollout/intervention_rate", 0.0),
        "demo_transitions": summary["counters"].get("demos/transitions", 0),
        "wall_s": wall,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--budget", type=int, default=6000, help="env steps per run")
    parser.add_argument("--threshold", type=float, default=-400.0, help="the evaluation return to reach")
    parser.add_argument("--eval-every", type=int, default=500)
    parser.add_argument("--expert-episodes", type=int, default=10)
    parser.add_argument("--learning-starts", type=int, default=100)
    parser.add_argument("--arms", default=",".join(ARMS))
    parser.add_argument("--job-timeout-s", type=float, default=900.0)
    parser.add_argument("--out", type=Path, default=None)
    smoke.add_flag(parser)
    args = parser.parse_args(argv)
    if args.smoke:
        smoke.banner("demos")
        args.seeds, args.budget, args.eval_every, args.expert_episodes = "0", 300, 150, 2
    out = args.out or (
        smoke.out("demos") if args.smoke else RESULTS / f"demos-{time.strftime('%Y%m%d-%H%M%S')}"
    )
    arms = [a for a in args.arms.split(",") if a]
    unknown = set(arms) - set(ARMS)
    if unknown:
        parser.error(f"--arms: unknown {sorted(unknown)} (known: {', '.join(ARMS)})")
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    print(f"machine: {machine_line()}", flush=True)
    expert = record_expert(out / "expert-demos", args.expert_episodes)
    print(
        f"expert demonstrations: {expert['episodes']} episodes, mean return {expert['mean_return']:.1f}",
        flush=True,
    )
    results = []
    for seed in seeds:
        for arm in arms:
            result = run_arm(arm, seed, args, out / "expert-demos", out)
            results.append(result)
            print(
                f"{arm:>20} seed {seed}: {result['steps_to_threshold']} steps to {args.threshold:g}"
                f"{'' if result['reached'] else ' (not reached: the budget)'}, last evaluation "
                f"{result['last_eval_return']}, intervention rate {result['intervention_rate']:.1%}, "
                f"{result['wall_s']:.0f} s",
                flush=True,
            )
    table = {}
    for arm in arms:
        own = [r for r in results if r["arm"] == arm]
        steps = [r["steps_to_threshold"] for r in own]
        table[arm] = {
            "steps_to_threshold_mean": statistics.fmean(steps),
            "steps_to_threshold": steps,
            "reached": sum(r["reached"] for r in own),
            "runs": len(own),
        }
    print(
        f"\nsteps to an evaluation return of {args.threshold:g} ({len(seeds)} seeds, budget {args.budget}):"
    )
    base = table.get("none", {}).get("steps_to_threshold_mean")
    for arm, row in table.items():
        ratio = f", x{base / row['steps_to_threshold_mean']:.2f} faster than none" if base else ""
        print(
            f"  {arm:>20}: mean {row['steps_to_threshold_mean']:.0f} {row['steps_to_threshold']}, "
            f"reached {row['reached']}/{row['runs']}{ratio}"
        )
    write_json(
        out / "summary.json",
        {
            "machine": machine_line(),
            "expert": expert,
            "threshold": args.threshold,
            "table": table,
            "runs": results,
        },
    )
    print(f"results: {out / 'summary.json'}")
    if args.smoke:
        smoke.require(len(results) == len(arms) * len(seeds), "a run is missing")
        smoke.require(all(r["evaluations"] for r in results), "a run has no evaluation")
        demo = [r for r in results if r["arm"] != "none"]
        smoke.require(all(r["demo_transitions"] == 400 for r in demo), "the demonstrations did not all load")
        smoke.figures("demos", {arm: row["steps_to_threshold_mean"] for arm, row in table.items()})


if __name__ == "__main__":
    main()
