"""Learning parity: Steady with one actor vs plain SB3 `SAC(use_sde=True).learn`, same hyperparameters.

For each seed and training mode the script runs two jobs, at most `--jobs` at a time (a Steady job,
learner plus actor, counts as one: its actor mostly sleeps or waits):

* **sb3**: `SAC("MlpPolicy", env, seed=seed, **zoo).learn(budget)` in a fresh process, torch on one
  thread, then `model.save(...)`;
* **steady**: the real CLIs, `python -m steady_learner.main` and one `python -m steady_actor.main`,
  over Zenoh on a free loopback port, with the same Zoo entry (`--hyperparams bench/configs/zoo_sac.yml`);
  the learner writes `checkpoint/model.zip` when the budget is done.

Modes (the Zoo entry, plus these overrides on both sides):

* ``episodic``: ``train_freq=[1, episode]``, ``gradient_steps=-1`` (and ``sde_sample_freq=8`` for
  HalfCheetah, the paper's value); the learner runs ``--train-mode episodic`` and the actor
  ``--sync-at-reset``: it waits at each reset until the learner has trained on the episode, as in the
  paper. SB3 trains at each episode end while its env waits, which is the same protocol.
* ``ratio``: the Zoo's own train_freq / gradient_steps (1 update per env step for both envs); the
  learner runs ``--train-mode ratio`` and the actor a fixed ``--control-hz``, by default
  ``--hz-fraction`` (0.7) of the update rate measured first by timing SB3 ``train()`` on this machine
  with ``--jobs`` copies running at once (the load the real runs see). The learner's owed updates are
  followed from its LearnerStatus messages and reported.

Both final models are evaluated by the same code in a fresh process: ``SAC.load(zip)`` and
``evaluate_policy(model, env, n_eval_episodes, deterministic=True)`` on a new env seeded
``10_000 + seed`` (training used ``seed``). Results go to ``--out`` as they come (one JSON per job,
``results.csv``); a rerun with the same ``--out`` skips finished jobs.

    .venv/bin/python bench/learning_parity.py --env Pendulum-v1 --seeds 0,1,2 --modes ratio,episodic
    .venv/bin/python bench/learning_parity.py --env HalfCheetahBulletEnv-v0 --budget 10000 --modes episodic
    .venv/bin/python bench/learning_parity.py --smoke   # Pendulum-v1 episodic, 400 steps, 1 seed: SMOKE
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import _smoke as smoke
from _common import (
    RESULTS,
    RunWatcher,
    actor_argv,
    append_csv,
    free_port,
    learner_argv,
    machine_line,
    read_json,
    run_json_script,
    spawn,
    write_json,
)
from _zoo import ZOO_FILE, load_entry, make_env, sb3_kwargs

SCRIPT = Path(__file__).resolve()
MODES = ("ratio", "episodic")
EVAL_SEED_OFFSET = 10_000


def mode_overrides(env_id: str, mode: str) -> dict[str, Any]:
    """Hyperparameters each mode changes in the Zoo entry (applied to Steady and SB3 alike)."""
    if mode == "episodic":
        extra: dict[str, Any] = {"train_freq": [1, "episode"], "gradient_steps": -1}
        if "HalfCheetah" in env_id:
            extra["sde_sample_freq"] = 8  # the paper's value for its episodic runs
        return extra
    return {}


def run_entry(env_id: str, mode: str, budget: int, learning_starts: int | None) -> dict[str, Any]:
    """The Zoo entry with the mode's overrides, the budget and (if given) learning_starts applied."""
    entry = load_entry(env_id)
    entry.update(mode_overrides(env_id, mode))
    entry["n_timesteps"] = budget
    if learning_starts is not None:
        entry["learning_starts"] = learning_starts
    return entry


# -- workers (run in their own process) -----------------------------------------------------------
def worker_sb3(args: argparse.Namespace) -> None:
    """Train the plain-SB3 baseline and save it; print a JSON line with wall time and update count."""
    import torch
    from stable_baselines3 import SAC

    torch.set_num_threads(1)
    entry = json.loads(args.entry)
    env = make_env(args.env)
    started = time.perf_counter()
    model = SAC("MlpPolicy", env, seed=args.seed, device="cpu", verbose=0, **sb3_kwargs(entry))
    model.learn(total_timesteps=int(entry["n_timesteps"]))
    wall = time.perf_counter() - started
    model.save(args.model)
    print(
        json.dumps({"wall_s": wall, "n_updates": int(model._n_updates), "num_timesteps": model.num_timesteps})
    )


def worker_eval(args: argparse.Namespace) -> None:
    """Evaluate a saved SAC zip deterministically on a fresh env; print a JSON line of returns."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    model = SAC.load(args.model, device="cpu")
    env = DummyVecEnv([lambda: Monitor(make_env(args.env))])
    env.seed(args.seed)
    returns, lengths = evaluate_policy(
        model, env, n_eval_episodes=args.episodes, deterministic=True, return_episode_rewards=True
    )
    assert isinstance(returns, list) and isinstance(lengths, list)  # return_episode_rewards=True
    print(json.dumps({"returns": [float(r) for r in returns], "lengths": [int(n) for n in lengths]}))


def worker_calibrate(args: argparse.Namespace) -> None:
    """Time SB3 `train()` (the learner's own update call) on a buffer of random transitions."""
    import torch
    from stable_baselines3 import SAC

    torch.set_num_threads(1)
    entry = json.loads(args.entry)
    kwargs = sb3_kwargs(entry)
    kwargs["learning_starts"] = 1000
    env = make_env(args.env)
    model = SAC("MlpPolicy", env, seed=0, device="cpu", verbose=0, **kwargs)
    model.learn(total_timesteps=1000)  # fills the buffer with 1000 random steps (no update yet)
    batch = int(kwargs.get("batch_size", 256))
    model.train(gradient_steps=16, batch_size=batch)
    done, started = 0, time.perf_counter()
    while time.perf_counter() - started < args.duration_s:
        model.train(gradient_steps=16, batch_size=batch)  # the learner's default train chunk
        done += 16
    print(json.dumps({"updates_per_s": done / (time.perf_counter() - started)}))


def _worker(argv: list[str], nice: int, timeout_s: float) -> dict[str, Any]:
    return run_json_script(SCRIPT, argv, nice=nice, timeout_s=timeout_s)


# -- orchestration --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    system: str
    mode: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.system}-{self.mode}-s{self.seed}"


class Parity:
    """Runs the jobs of one environment and collects their results."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.out: Path = args.out
        self.out.mkdir(parents=True, exist_ok=True)
        self.lock = threading.Lock()
        self.control_hz: float = 0.0

    def entry(self, mode: str) -> dict[str, Any]:
        return run_entry(self.args.env, mode, self.args.budget, self.args.learning_starts)

    def calibrate(self) -> None:
        """Pick the ratio-mode control rate: hz_fraction x SB3 train() rate under --jobs parallel load."""
        args = self.args
        if args.control_hz:
            self.control_hz = args.control_hz
            return
        path = self.out / "calibration.json"
        if path.exists():
            self.control_hz = float(read_json(path)["control_hz"])
            print(f"calibration (reused): control rate {self.control_hz:.1f} Hz", flush=True)
            return
        argv = [
            "--worker",
            "calibrate",
            "--env",
            args.env,
            "--entry",
            json.dumps(self.entry("ratio")),
            "--duration-s",
            str(args.calibrate_s),
        ]
        with ThreadPoolExecutor(args.jobs) as pool:
            rates = [
                r["updates_per_s"]
                for r in pool.map(lambda _: _worker(argv, args.nice, 600), range(args.jobs))
            ]
        entry = self.entry("ratio")
        freq = entry.get("train_freq", 1)
        updates_per_step = int(entry.get("gradient_steps", 1)) / int(
            freq if isinstance(freq, int) else freq[0]
        )
        rate = min(rates)
        self.control_hz = round(args.hz_fraction * rate / updates_per_step, 1)
        write_json(
            path,
            {
                "updates_per_s": rates,
                "updates_per_step": updates_per_step,
                "hz_fraction": args.hz_fraction,
                "control_hz": self.control_hz,
                "parallel_copies": args.jobs,
            },
        )
        print(
            f"calibration: SB3 train() {', '.join(f'{r:.1f}' for r in rates)} updates/s with {args.jobs} "
            f"copies at once; ratio-mode control rate {self.control_hz:.1f} Hz",
            flush=True,
        )

    def run_job(self, job: Job) -> dict[str, Any]:
        job_dir = self.out / job.name
        result_path = job_dir / "result.json"
        if result_path.exists():
            return read_json(result_path)
        job_dir.mkdir(parents=True, exist_ok=True)
        print(f"[{time.strftime('%H:%M:%S')}] start {job.name}", flush=True)
        result = self._sb3(job, job_dir) if job.system == "sb3" else self._steady(job, job_dir)
        eval_result = _worker(
            [
                "--worker",
                "eval",
                "--env",
                self.args.env,
                "--model",
                result["model"],
                "--seed",
                str(EVAL_SEED_OFFSET + job.seed),
                "--episodes",
                str(self.args.eval_episodes),
            ],
            self.args.nice,
            1800,
        )
        returns = eval_result["returns"]
        result.update(
            eval_returns=returns,
            eval_mean=statistics.fmean(returns),
            eval_std=statistics.pstdev(returns),
        )
        write_json(result_path, result)
        with self.lock:
            append_csv(
                self.out / "results.csv",
                {
                    k: result.get(k)
                    for k in (
                        "env",
                        "system",
                        "mode",
                        "seed",
                        "budget",
                        "learning_starts",
                        "eval_mean",
                        "eval_std",
                        "wall_s",
                        "n_updates",
                        "control_hz",
                        "owed_at_budget",
                        "owed_max",
                    )
                },
            )
        print(
            f"[{time.strftime('%H:%M:%S')}] done {job.name}: eval {result['eval_mean']:.1f} "
            f"+- {result['eval_std']:.1f}, {result['n_updates']} updates, {result['wall_s']:.0f} s",
            flush=True,
        )
        return result

    def _base(self, job: Job) -> dict[str, Any]:
        entry = self.entry(job.mode)
        return {
            "env": self.args.env,
            "system": job.system,
            "mode": job.mode,
            "seed": job.seed,
            "budget": self.args.budget,
            "learning_starts": entry.get("learning_starts", 100),
            "hyperparams": entry,
        }

    def _sb3(self, job: Job, job_dir: Path) -> dict[str, Any]:
        model = job_dir / "model.zip"
        argv = ["--worker", "sb3", "--env", self.args.env, "--seed", str(job.seed), "--model", str(model)]
        argv += ["--entry", json.dumps(self.entry(job.mode))]
        trained = _worker(argv, self.args.nice, self.args.job_timeout_s)
        return {**self._base(job), **trained, "model": str(model)}

    def _steady(self, job: Job, job_dir: Path) -> dict[str, Any]:
        args = self.args
        entry = self.entry(job.mode)
        run_id = f"parity-{job.name}-{int(time.time())}"
        run_dir = job_dir / "run"
        port = free_port()
        overrides = {
            k: v for k, v in entry.items() if k not in load_entry(args.env) or load_entry(args.env)[k] != v
        }
        learner = spawn(
            "learner",
            learner_argv(
                run_id,
                run_dir,
                port,
                train_mode=job.mode,
                hyperparams=ZOO_FILE,
                env_id=args.env,
                params=overrides,
                seed=job.seed,
                extra=["--checkpoint-every-steps", str(10**9)],
            ),
            job_dir / "logs",
            nice=args.nice,
        )
        started = time.perf_counter()
        watcher = RunWatcher(run_id, port)
        actor_extra = ["--max-steps", str(args.budget)]
        control_hz = 0.0
        if job.mode == "episodic":
            actor_extra += ["--sync-at-reset", "--sync-timeout-s", "900"]
        else:
            control_hz = self.control_hz
        actor_summary = job_dir / "actor.json"
        actor = spawn(
            "actor",
            actor_argv(
                run_id,
                "actor-0",
                args.env,
                port,
                seed=job.seed,
                control_hz=control_hz,
                summary_file=actor_summary,
                extra=actor_extra,
            ),
            job_dir / "logs",
            nice=args.nice,
        )
        try:
            rc = learner.wait(args.job_timeout_s)
            learner_done = time.perf_counter()
            actor_rc = actor.wait(120)
        finally:
            actor.stop(30)
            learner.stop(60)
            watcher.close()
        if rc != 0 or not (run_dir / "summary.json").exists():
            raise RuntimeError(f"{job.name}: learner exited {rc}:\n{learner.tail()}")
        summary = read_json(run_dir / "summary.json")
        actor_info = read_json(actor_summary) if actor_summary.exists() else {}
        owed = [(t, s.num_timesteps, s.metrics.get("learner/owed_updates", 0.0)) for t, s in watcher.status]
        at_budget = next(((t, o) for t, n, o in owed if n >= args.budget), None)
        return {
            **self._base(job),
            "model": summary["checkpoint"],
            "wall_s": learner_done - started,
            "n_updates": summary["n_updates"],
            "num_timesteps": summary["num_timesteps"],
            "control_hz": control_hz,
            "owed_at_budget": at_budget[1] if at_budget else None,
            "catch_up_s": learner_done - at_budget[0] if at_budget else None,
            "owed_max": max((o for _, _, o in owed), default=None),
            "owed_trace": [(round(t - started, 2), n, o) for t, n, o in owed],
            "learner_counters": summary["counters"],
            "actor_rc": actor_rc,
            "actor": actor_info,
        }


def _stats(values: list[float]) -> tuple[float, float]:
    return statistics.fmean(values), statistics.pstdev(values) if len(values) > 1 else 0.0


def report(results: list[dict[str, Any]], env_id: str) -> dict[str, Any]:
    """Print the per-mode table and verdict; return it as a mapping."""
    table: dict[str, Any] = {}
    for mode in sorted({r["mode"] for r in results}):
        rows = {
            s: sorted((r for r in results if r["mode"] == mode and r["system"] == s), key=lambda r: r["seed"])
            for s in ("sb3", "steady")
        }
        if not rows["sb3"] or not rows["steady"]:
            continue
        sb3 = [r["eval_mean"] for r in rows["sb3"]]
        steady = [r["eval_mean"] for r in rows["steady"]]
        sb3_mean, sb3_std = _stats(sb3)
        st_mean, st_std = _stats(steady)
        lo, hi = min(sb3), max(sb3)
        outside = 0.0 if lo <= st_mean <= hi else (lo - st_mean if st_mean < lo else st_mean - hi)
        entry = {
            "sb3_per_seed": dict(zip([r["seed"] for r in rows["sb3"]], sb3, strict=True)),
            "steady_per_seed": dict(zip([r["seed"] for r in rows["steady"]], steady, strict=True)),
            "sb3_mean": sb3_mean,
            "sb3_std": sb3_std,
            "steady_mean": st_mean,
            "steady_std": st_std,
            "steady_mean_within_sb3_range": outside == 0.0,
            "steady_mean_outside_sb3_range_by": outside,
            "difference_in_sb3_stds": (st_mean - sb3_mean) / sb3_std if sb3_std > 0 else None,
            "steady_control_hz": [r.get("control_hz") for r in rows["steady"]],
            "steady_owed_at_budget": [r.get("owed_at_budget") for r in rows["steady"]],
            "steady_owed_max": [r.get("owed_max") for r in rows["steady"]],
            "steady_sync_timeouts": [r.get("actor", {}).get("sync_timeouts") for r in rows["steady"]],
            "sb3_wall_s": [r["wall_s"] for r in rows["sb3"]],
            "steady_wall_s": [r["wall_s"] for r in rows["steady"]],
        }
        table[mode] = entry
        print(f"\n{env_id} {mode}: deterministic eval return (mean of episodes per seed)")
        print(f"  SB3    {sb3_mean:9.1f} +- {sb3_std:6.1f}   per seed {', '.join(f'{v:.1f}' for v in sb3)}")
        print(f"  Steady {st_mean:9.1f} +- {st_std:6.1f}   per seed {', '.join(f'{v:.1f}' for v in steady)}")
        verdict = "inside" if outside == 0.0 else f"outside by {outside:.1f}"
        print(f"  Steady mean is {verdict} SB3's per-seed range [{lo:.1f}, {hi:.1f}]", end="")
        if entry["difference_in_sb3_stds"] is not None:
            print(f"; difference {entry['difference_in_sb3_stds']:+.2f} SB3 stds", end="")
        print()
        if mode == "ratio":
            print(
                f"  Steady control rate {entry['steady_control_hz']} Hz, owed updates when the budget "
                f"arrived {entry['steady_owed_at_budget']}, max owed {entry['steady_owed_max']}"
            )
    return table


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="Pendulum-v1", help="an entry of bench/configs/zoo_sac.yml")
    parser.add_argument("--modes", default="ratio,episodic", help="comma-separated: ratio, episodic")
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds")
    parser.add_argument("--budget", type=int, default=None, help="env steps (default: the Zoo n_timesteps)")
    parser.add_argument(
        "--learning-starts",
        type=int,
        default=None,
        help="default: the Zoo value, scaled by budget / Zoo n_timesteps when --budget is smaller",
    )
    parser.add_argument("--jobs", type=int, default=2, help="jobs at once (a Steady learner+actor is one)")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--control-hz", type=float, default=0.0, help="ratio-mode actor rate; 0: calibrate")
    parser.add_argument("--hz-fraction", type=float, default=0.7, help="control rate / measured update rate")
    parser.add_argument("--calibrate-s", type=float, default=20.0, help="seconds of train() timing")
    parser.add_argument("--nice", type=int, default=5)
    parser.add_argument("--job-timeout-s", type=float, default=5400.0)
    parser.add_argument("--out", type=Path, default=None, help="default bench/results/parity-ENV")
    smoke.add_flag(parser)
    parser.add_argument("--worker", choices=("sb3", "eval", "calibrate"), help=argparse.SUPPRESS)
    parser.add_argument("--entry", help=argparse.SUPPRESS)
    parser.add_argument("--model", help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--episodes", type=int, default=10, help=argparse.SUPPRESS)
    parser.add_argument("--duration-s", type=float, default=20.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        {"sb3": worker_sb3, "eval": worker_eval, "calibrate": worker_calibrate}[args.worker](args)
        return
    if args.smoke:
        smoke.banner("learning_parity")
        args.env, args.modes, args.seeds, args.budget, args.learning_starts = (
            "Pendulum-v1",
            "episodic",
            "0",
            400,
            100,
        )
        args.eval_episodes, args.job_timeout_s = 1, 300.0
        args.out = args.out or smoke.out("parity")
    zoo = load_entry(args.env)
    zoo_budget = int(zoo["n_timesteps"])
    if args.budget is None:
        args.budget = zoo_budget
    if args.learning_starts is None and args.budget < zoo_budget and "learning_starts" in zoo:
        args.learning_starts = max(1, round(int(zoo["learning_starts"]) * args.budget / zoo_budget))
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not set(modes) <= set(MODES):
        parser.error(f"--modes must be from {', '.join(MODES)}")
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    args.out = args.out or RESULTS / f"parity-{args.env}"
    parity = Parity(args)
    print(f"machine: {machine_line()}", flush=True)
    learning_starts = parity.entry(modes[0]).get("learning_starts", 100)
    print(
        f"{args.env}: budget {args.budget} steps, learning_starts {learning_starts}, "
        f"modes {modes}, seeds {seeds}, {args.jobs} jobs at once, out {args.out}",
        flush=True,
    )
    if "ratio" in modes:
        parity.calibrate()
    jobs = [Job(system, mode, seed) for seed in seeds for mode in modes for system in ("steady", "sb3")]
    started = time.perf_counter()
    results: list[dict[str, Any]] = []
    with ThreadPoolExecutor(args.jobs) as pool:
        futures = [pool.submit(parity.run_job, job) for job in jobs]
        for future in futures:
            try:
                results.append(future.result())
            except Exception as error:  # keep the other jobs' results
                print(f"job failed: {error}", file=sys.stderr, flush=True)
    table = report(results, args.env)
    if args.smoke:
        smoke.require(len(results) == len(jobs), f"{len(jobs) - len(results)} of {len(jobs)} jobs failed")
        smoke.figures(
            "learning_parity",
            {
                r["system"]: {k: r.get(k) for k in ("eval_mean", "n_updates", "wall_s", "num_timesteps")}
                for r in results
            },
        )
    write_json(
        args.out / "summary.json",
        {"env": args.env, "machine": machine_line(), "wall_s": time.perf_counter() - started, "modes": table},
    )


if __name__ == "__main__":
    main()
