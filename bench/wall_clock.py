"""Wall-clock time to a fixed number of episodes on an env that steps in real time (a stand-in robot).

The env is `realtime_env:make` (this folder): Pendulum-v1 whose every step lasts one period of
`--hz` (30) of wall time. Both systems train SAC with gSDE on it with the Zoo Pendulum entry in
ratio mode (train_freq=1, gradient_steps=1: one gradient step per env step) for `--episodes`
episodes (200 steps each):

* **SB3**, one process: `SAC(...).learn(episodes * 200)` on the wrapped env. Training runs between
  env steps, so its time adds to the robot's (the robot holds still while the learner trains).
* **Steady**: the real CLIs, a `steady-learner --train-mode ratio` and one `steady-actor --env
  realtime_env:make --control-hz 0` (the env itself keeps the 30 Hz), learning while the robot moves.

Figures: `loop_s`, from the first env step to the moment the trained model exists (SB3: `learn()`
start to return; Steady: the first episode's start, its report's receipt time minus length /
achieved_hz, to the learner's "budget of N steps done" log line, written once its last gradient
step is done; `loop_to_learner_exit_s` runs on to the process exit, final checkpoint included), and
`process_s`, from spawning the process(es) to that moment (interpreter start, imports, Zenoh
handshake included). Ratios are Steady / SB3. Both final models are then evaluated like in
learning_parity.py (10 deterministic episodes on plain Pendulum-v1, seed 10000 + seed).

    .venv/bin/python bench/wall_clock.py --episodes 10 --hz 30
    .venv/bin/python bench/wall_clock.py --smoke   # 1 episode at 100 Hz, 2 eval episodes: SMOKE figures
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from pathlib import Path
from typing import Any

import _smoke as smoke
from _common import (
    BENCH,
    PYTHON,
    REPO,
    RESULTS,
    RunWatcher,
    actor_argv,
    append_csv,
    free_port,
    learner_argv,
    machine_line,
    no_sb3_log_folder,
    read_json,
    spawn,
    stamp,
    write_json,
)
from _zoo import ZOO_FILE, load_entry, sb3_kwargs

SCRIPT = Path(__file__).resolve()
EPISODE_STEPS = 200
ENV_ID = "Pendulum-v1"


def worker_sb3(args: argparse.Namespace) -> None:
    """SB3 learn() on the real-time env; print a JSON line with the learn() wall time."""
    import torch
    from realtime_env import make
    from stable_baselines3 import SAC

    torch.set_num_threads(1)
    env = make(ENV_ID, args.hz)
    model = SAC("MlpPolicy", env, seed=args.seed, device="cpu", verbose=0, **sb3_kwargs(load_entry(ENV_ID)))
    no_sb3_log_folder(model)
    started = time.perf_counter()
    model.learn(total_timesteps=args.episodes * EPISODE_STEPS)
    done = time.perf_counter()
    model.save(args.model)
    print(json.dumps({"learn_start": started, "learn_end": done, "n_updates": int(model._n_updates)}))


def evaluate(model: str, seed: int, nice: int, episodes: int = 10) -> float:
    """Mean deterministic return over `episodes` episodes, with learning_parity.py's evaluation worker."""
    prefix = ["nice", "-n", str(nice)] if nice else []
    argv = [str(BENCH / "learning_parity.py"), "--worker", "eval", "--env", ENV_ID, "--model", model]
    argv += ["--seed", str(10_000 + seed), "--episodes", str(episodes)]
    proc = subprocess.run(
        [*prefix, PYTHON, *argv], capture_output=True, text=True, cwd=str(REPO), timeout=600
    )
    if proc.returncode != 0:
        raise RuntimeError(f"evaluation failed:\n{proc.stderr[-2000:]}")
    returns = json.loads(next(x for x in reversed(proc.stdout.splitlines()) if x.startswith("{")))["returns"]
    return sum(returns) / len(returns)


def run_sb3(args: argparse.Namespace, out: Path, seed: int) -> dict[str, Any]:
    model = out / f"sb3-s{seed}.zip"
    prefix = ["nice", "-n", str(args.nice)] if args.nice else []
    argv = [str(SCRIPT), "--worker", "sb3", "--hz", str(args.hz), "--episodes", str(args.episodes)]
    argv += ["--seed", str(seed), "--model", str(model)]
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(BENCH), os.environ.get("PYTHONPATH")])),
    }
    spawned = time.perf_counter()
    proc = subprocess.run([*prefix, PYTHON, *argv], capture_output=True, text=True, cwd=str(REPO), env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"SB3 run failed:\n{proc.stderr[-3000:]}")
    info = json.loads(next(x for x in reversed(proc.stdout.splitlines()) if x.startswith("{")))
    return {
        "system": "sb3",
        "seed": seed,
        "loop_s": info["learn_end"] - info["learn_start"],
        "process_s": info["learn_end"] - spawned,
        "n_updates": info["n_updates"],
        "model": str(model),
    }


def _logged_at(log: Path, text: str, ref_perf: float, ref_wall: float) -> float | None:
    """perf_counter time of the first learner log line containing `text` (its asctime, ms resolution)."""
    for line in log.read_text(errors="replace").splitlines():
        if text in line:
            stamp_text = line[:23]  # "2026-01-01 12:00:00,123"
            wall = (
                time.mktime(time.strptime(stamp_text[:19], "%Y-%m-%d %H:%M:%S")) + int(stamp_text[20:]) / 1000
            )
            return ref_perf + (wall - ref_wall)
    return None


def run_steady(args: argparse.Namespace, out: Path, seed: int) -> dict[str, Any]:
    run_id = f"wallclock-s{seed}-{int(time.time())}"
    run_dir = out / run_id
    port = free_port()
    env_extra = {"PYTHONPATH": os.pathsep.join(filter(None, [str(BENCH), os.environ.get("PYTHONPATH")]))}
    spawned, spawned_wall = time.perf_counter(), time.time()
    learner = spawn(
        "learner",
        learner_argv(
            run_id,
            run_dir,
            port,
            hyperparams=ZOO_FILE,
            env_id=ENV_ID,
            params={"n_timesteps": args.episodes * EPISODE_STEPS},
            seed=seed,
            extra=["--final-eval-episodes", "0"],  # both models are evaluated below, the same way
        ),
        run_dir / "processes",
        nice=args.nice,
    )
    watcher = RunWatcher(run_id, port)
    actor = spawn(
        "actor",
        actor_argv(
            run_id,
            "actor-0",
            "realtime_env:make",
            port,
            seed=seed,
            summary_file=run_dir / "actor.json",
            extra=["--env-kwargs", json.dumps({"env_id": ENV_ID, "hz": args.hz})],
        ),
        run_dir / "processes",
        nice=args.nice,
        env_extra=env_extra,
    )
    try:
        rc = learner.wait(args.episodes * EPISODE_STEPS / args.hz * 4 + 300)
        done = time.perf_counter()
        actor.wait(60)
    finally:
        actor.stop(30)
        watcher.close()
    if rc != 0:
        raise RuntimeError(f"learner exited {rc}:\n{learner.tail()}")
    reports = [(t, r) for t, r in watcher.episodes if not r.deterministic]
    if not reports:
        raise RuntimeError("no episode report arrived")
    t_first, first = reports[0]
    loop_start = t_first - first.length / first.achieved_hz
    budget_done = _logged_at(learner.log_path, "budget of", spawned, spawned_wall)
    summary = read_json(run_dir / "summary.json")
    actor_info = read_json(run_dir / "actor.json") if (run_dir / "actor.json").exists() else {}
    return {
        "system": "steady",
        "seed": seed,
        "loop_s": (budget_done or done) - loop_start,
        "process_s": (budget_done or done) - spawned,
        "loop_to_learner_exit_s": done - loop_start,
        "n_updates": summary["n_updates"],
        "model": summary["checkpoint"],
        "last_report_to_exit_s": done - reports[-1][0],
        "episodes_reported": len(reports),
        "achieved_hz": [round(r.achieved_hz, 2) for _, r in reports],
        "actor_steps": actor_info.get("steps_total"),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=10, help="training episodes (200 steps each)")
    parser.add_argument("--hz", type=float, default=30.0, help="real-time rate of the env's steps")
    parser.add_argument("--seeds", default="0", help="comma-separated; each seed runs SB3 then Steady")
    parser.add_argument("--nice", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None, help="default bench/results/wallclock-STAMP")
    parser.add_argument("--eval-episodes", type=int, default=10, help="deterministic evaluation episodes")
    smoke.add_flag(parser)
    parser.add_argument("--worker", choices=("sb3",), help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--model", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        worker_sb3(args)
        return
    if args.smoke:
        smoke.banner("wall_clock")
        args.episodes, args.hz, args.seeds, args.eval_episodes = 1, 100.0, "0", 2
    out = args.out or (smoke.out("wallclock") if args.smoke else RESULTS / f"wallclock-{stamp()}")
    out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine_line()}", flush=True)
    steps = args.episodes * EPISODE_STEPS
    print(f"{args.episodes} episodes = {steps} steps at {args.hz} Hz = {steps / args.hz:.1f} s of env time")
    rows = []
    for seed in [int(s) for s in args.seeds.split(",") if s.strip()]:
        pair = {}
        for system, runner in (("sb3", run_sb3), ("steady", run_steady)):
            row = runner(args, out, seed)
            row["eval_mean"] = evaluate(row["model"], seed, args.nice, args.eval_episodes)
            pair[system] = row
            rows.append(row)
            append_csv(out / "wall_clock.csv", {k: v for k, v in row.items() if not isinstance(v, list)})
            write_json(out / "wall_clock.json", {"machine": machine_line(), "runs": rows})
            print(
                f"seed {seed} {system:6}: first step -> trained model {row['loop_s']:.1f} s, "
                f"spawn -> trained model {row['process_s']:.1f} s, {row['n_updates']} gradient steps, "
                f"eval {row['eval_mean']:.1f}",
                flush=True,
            )
        print(
            f"seed {seed}: Steady / SB3 = {pair['steady']['loop_s'] / pair['sb3']['loop_s']:.3f} (loop), "
            f"{pair['steady']['process_s'] / pair['sb3']['process_s']:.3f} (spawn to model)",
            flush=True,
        )
    if args.smoke:
        smoke.figures(
            "wall_clock",
            {r["system"]: {k: r[k] for k in ("loop_s", "process_s", "n_updates", "eval_mean")} for r in rows},
        )
    print(f"results in {out}")


if __name__ == "__main__":
    main()
