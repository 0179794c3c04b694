"""Learning parity and the paper's table: Steady with 1 or N actors vs plain SB3 `SAC.learn`, same
hyperparameters, for gSDE and Gaussian exploration side by side.

For each seed, training mode and exploration strategy (`--strategies gsde,gaussian`: the Zoo entry
with use_sde true or false, on both sides) the script runs one SB3 job and one Steady job per
`--actors` count, at most `--jobs` at a time (a Steady job, learner plus actors, counts as one):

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
* ``free``: the Zoo's own train_freq / gradient_steps with free-running actors (``--control-hz 0``):
  the learner's training credit holds the ratio (each actor at most ``max_lead_steps`` ahead of the
  training), so 1 actor follows SB3's ``learn()`` schedule and N actors share it. The only mode with
  more than one actor (``--actors 1,4``).
* ``ratio``: the Zoo's own train_freq / gradient_steps (1 update per env step for both envs); the
  learner runs ``--train-mode ratio`` and the actor a fixed ``--control-hz``, by default
  ``--hz-fraction`` (0.7) of the update rate measured first by timing SB3 ``train()`` on this machine
  with ``--jobs`` copies running at once (the load the real runs see). The learner's owed updates are
  followed from its LearnerStatus messages and reported.

Both final models are evaluated by the same code in a fresh process: ``SAC.load(zip)`` and
``evaluate_policy(model, env, n_eval_episodes, deterministic=True)`` on a new env seeded
``10_000 + seed`` (training used ``seed``). ``C_train`` is the paper's continuity cost of the training
episodes (warm-up included, both sides): Steady's from its summary, SB3's from the actions of its
replay buffer, episode by episode. The report gives mean +- standard error over the seeds, with the
paper's SAC figures beside them (1e6 steps, 10 runs) where it has them. Results go to ``--out`` as they
come (one JSON per job, ``results.csv``); a rerun with the same ``--out`` skips finished jobs.

    .venv/bin/python bench/learning_parity.py --env Pendulum-v1 --seeds 0,1,2 --modes ratio,episodic
    .venv/bin/python bench/learning_parity.py --env HalfCheetahBulletEnv-v0 --budget 100000 \
        --modes free --strategies gsde,gaussian --actors 1,4 --seeds 0,1,2     # the paper's table
    .venv/bin/python bench/learning_parity.py --smoke   # Pendulum-v1 free, 2 actors, 400 steps: SMOKE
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
    earlier_result,
    free_port,
    learner_argv,
    machine_line,
    no_sb3_log_folder,
    read_json,
    run_json_script,
    spawn,
    write_json,
)
from _zoo import ZOO_FILE, ZOO_TD3_FILE, load_entry, make_env, sb3_kwargs

SCRIPT = Path(__file__).resolve()
MODES = ("ratio", "episodic", "free")
STRATEGIES = {"sac": ("gsde", "gaussian"), "td3": ("gsde", "normal")}
"""Each algorithm's strategies: gSDE against its unstructured Gaussian (SAC's own, TD3's action noise)."""
ZOO_FILES = {"sac": ZOO_FILE, "td3": ZOO_TD3_FILE}
TD3_NORMAL = {"noise_type": "normal", "noise_std": 0.1}
"""TD3's Gaussian exploration: the Zoo's and the paper's NormalActionNoise."""
TD3_PAPER_GSDE = {
    "use_sde": True,
    "learning_rate": 6e-4,
    "train_freq": 64,
    "gradient_steps": 64,
    "lr_sde": 1.5e-3,
    "policy_kwargs": "dict(net_arch=[400, 300], log_std_init=-3.62)",
}
"""The gSDE column of the paper's TD3 table (its TD3 + gSDE trains every 64 steps, where the std's step
and the matrix's redraw come once per rollout), applied to every env."""
PAPER_SAC = {
    # table "results-bullet" of the paper: mean +- s.e. over 10 runs of 1e6 steps (return, C_train);
    # gsde is its gSDE-8 row, gaussian its "w/ unstructured" row
    ("HalfCheetahBulletEnv-v0", "gsde"): ((2850, 73), (4.1, 0.2)),
    ("HalfCheetahBulletEnv-v0", "gaussian"): ((2994, 89), (4.8, 0.2)),
    ("AntBulletEnv-v0", "gsde"): ((3459, 52), (3.9, 0.2)),
    ("AntBulletEnv-v0", "gaussian"): ((3394, 64), (5.1, 0.1)),
    ("HopperBulletEnv-v0", "gsde"): ((2646, 45), (2.4, 0.1)),
    ("HopperBulletEnv-v0", "gaussian"): ((2434, 190), (3.6, 0.1)),
    ("Walker2DBulletEnv-v0", "gsde"): ((2341, 45), (2.5, 0.1)),
    ("Walker2DBulletEnv-v0", "gaussian"): ((2225, 35), (3.6, 0.1)),
}
PAPER_TD3 = {
    # table "res-bullet-offpolicy": final return, mean +- s.e. over 10 runs of 1e6 steps (no C_train)
    ("HalfCheetahBulletEnv-v0", "gsde"): (2578, 44),
    ("HalfCheetahBulletEnv-v0", "normal"): (2687, 67),
    ("AntBulletEnv-v0", "gsde"): (3267, 34),
    ("AntBulletEnv-v0", "normal"): (2865, 278),
    ("HopperBulletEnv-v0", "gsde"): (2353, 78),
    ("HopperBulletEnv-v0", "normal"): (2470, 111),
    ("Walker2DBulletEnv-v0", "gsde"): (1989, 153),
    ("Walker2DBulletEnv-v0", "normal"): (2106, 67),
}
EVAL_SEED_OFFSET = 10_000


def mode_overrides(env_id: str, mode: str) -> dict[str, Any]:
    """Hyperparameters each mode changes in the Zoo entry (applied to Steady and SB3 alike)."""
    if mode == "episodic":
        extra: dict[str, Any] = {"train_freq": [1, "episode"], "gradient_steps": -1}
        if "HalfCheetah" in env_id:
            extra["sde_sample_freq"] = 8  # the paper's value for its episodic runs
        return extra
    return {}


def run_entry(
    env_id: str,
    mode: str,
    budget: int,
    learning_starts: int | None,
    strategy: str = "gsde",
    algo: str = "sac",
) -> dict[str, Any]:
    """The Zoo entry with the mode's and the strategy's overrides (SAC: use_sde true for gsde, false
    for gaussian; TD3: TD3_PAPER_GSDE for gsde, TD3_NORMAL for normal),
    the budget and (if given) learning_starts applied."""
    entry = load_entry(env_id, ZOO_FILES[algo])
    if algo == "td3":
        entry.update(TD3_NORMAL if strategy == "normal" else TD3_PAPER_GSDE)
    entry.update(mode_overrides(env_id, mode) if algo == "sac" else {})
    if algo == "sac":
        entry["use_sde"] = strategy == "gsde"
    if strategy != "gsde":
        entry.pop("sde_sample_freq", None)
    entry["n_timesteps"] = budget
    if learning_starts is not None:
        entry["learning_starts"] = learning_starts
    return entry


# -- workers (run in their own process) -----------------------------------------------------------
def worker_sb3(args: argparse.Namespace) -> None:
    """Train the plain-SB3 baseline and save it; print a JSON line with wall time and update count."""
    import torch

    torch.set_num_threads(1)
    entry = json.loads(args.entry)
    env = make_env(args.env)
    started = time.perf_counter()
    model = sb3_class(args.algo)(
        "MlpPolicy", env, seed=args.seed, device="cpu", verbose=0, **sb3_kwargs(entry, env)
    )
    no_sb3_log_folder(model)
    model.learn(total_timesteps=int(entry["n_timesteps"]))
    wall = time.perf_counter() - started
    model.save(args.model)
    print(
        json.dumps(
            {
                "wall_s": wall,
                "n_updates": int(model._n_updates),
                "num_timesteps": model.num_timesteps,
                "c_train": buffer_continuity_cost(model),
            }
        )
    )


def sb3_class(algo: str) -> Any:
    """stable_baselines3.SAC or TD3 (plain SB3: its TD3 has no gSDE, so only TD3 normal has an SB3 job)."""
    from stable_baselines3 import SAC, TD3

    return {"sac": SAC, "td3": TD3}[algo]


def buffer_continuity_cost(model: Any) -> float:
    """The mean continuity cost of the training episodes in an SB3 off-policy model's replay buffer
    (its actions are scaled to [-1, 1]; an episode ends at a done, the last one possibly open)."""
    import numpy as np
    from steady_shared.continuity import continuity_cost

    buffer = model.replay_buffer
    n = buffer.buffer_size if buffer.full else buffer.pos
    actions = buffer.actions[:n, 0].reshape(n, -1)
    ends = np.flatnonzero(buffer.dones[:n, 0]) + 1
    low, high = -np.ones(actions.shape[1]), np.ones(actions.shape[1])
    costs = [continuity_cost(chunk, low, high) for chunk in np.split(actions, ends) if len(chunk) > 1]
    return float(np.mean(costs)) if costs else 0.0


def worker_eval(args: argparse.Namespace) -> None:
    """Evaluate a saved SAC or TD3 zip deterministically on a fresh env (Steady's TD3 zips load with
    SB3's TD3: the policy class is found by its import path); print a JSON line of returns."""
    import torch
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    model = sb3_class(args.algo).load(args.model, device="cpu")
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

    torch.set_num_threads(1)
    entry = json.loads(args.entry)
    env = make_env(args.env)
    kwargs = sb3_kwargs({k: v for k, v in entry.items() if k not in ("use_sde", "lr_sde")}, env)
    kwargs["learning_starts"] = 1000
    model = sb3_class(args.algo)("MlpPolicy", env, seed=0, device="cpu", verbose=0, **kwargs)
    no_sb3_log_folder(model)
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
    strategy: str = "gsde"
    actors: int = 1

    @property
    def label(self) -> str:
        """sb3, steady-1, steady-4, ..."""
        return "sb3" if self.system == "sb3" else f"steady-{self.actors}"

    @property
    def name(self) -> str:
        return f"{self.label}-{self.mode}-{self.strategy}-s{self.seed}"


class Parity:
    """Runs the jobs of one environment and collects their results."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.out: Path = args.out
        self.out.mkdir(parents=True, exist_ok=True)
        self.lock = threading.Lock()
        self.control_hz: float = 0.0

    def entry(self, mode: str, strategy: str = "gsde") -> dict[str, Any]:
        args = self.args
        return run_entry(args.env, mode, args.budget, args.learning_starts, strategy, args.algo)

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
            "--algo",
            args.algo,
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
        if (earlier := earlier_result(result_path, job.name)) is not None:
            return earlier
        job_dir.mkdir(parents=True, exist_ok=True)
        print(f"[{time.strftime('%H:%M:%S')}] start {job.name}", flush=True)
        result = self._sb3(job, job_dir) if job.system == "sb3" else self._steady(job, job_dir)
        eval_result = _worker(
            [
                "--worker",
                "eval",
                "--algo",
                self.args.algo,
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
                        "algo",
                        "system",
                        "actors",
                        "mode",
                        "strategy",
                        "seed",
                        "budget",
                        "learning_starts",
                        "eval_mean",
                        "eval_std",
                        "c_train",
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
        entry = self.entry(job.mode, job.strategy)
        return {
            "env": self.args.env,
            "algo": self.args.algo,
            "system": job.system,
            "label": job.label,
            "actors": job.actors,
            "strategy": job.strategy,
            "mode": job.mode,
            "seed": job.seed,
            "budget": self.args.budget,
            "learning_starts": entry.get("learning_starts", 100),
            "hyperparams": entry,
        }

    def _sb3(self, job: Job, job_dir: Path) -> dict[str, Any]:
        model = job_dir / "model.zip"
        argv = ["--worker", "sb3", "--algo", self.args.algo, "--env", self.args.env, "--seed", str(job.seed)]
        argv += ["--model", str(model)]
        argv += ["--entry", json.dumps(self.entry(job.mode, job.strategy))]
        trained = _worker(argv, self.args.nice, self.args.job_timeout_s)
        return {**self._base(job), **trained, "model": str(model)}

    def _steady(self, job: Job, job_dir: Path) -> dict[str, Any]:
        args = self.args
        entry = self.entry(job.mode, job.strategy)
        run_id = f"parity-{job.name}-{int(time.time())}"
        run_dir = job_dir / "run"
        port = free_port()
        zoo = load_entry(args.env, ZOO_FILES[args.algo])
        overrides = {k: v for k, v in entry.items() if k not in zoo or zoo[k] != v}
        learner = spawn(
            "learner",
            learner_argv(
                run_id,
                run_dir,
                port,
                train_mode="episodic" if job.mode == "episodic" else "ratio",
                hyperparams=ZOO_FILES[args.algo],
                env_id=args.env,
                params=overrides,
                seed=job.seed,
                extra=[
                    "--algo",
                    args.algo,
                    "--checkpoint-every-steps",
                    str(10**9),
                    "--final-eval-episodes",
                    "0",
                ],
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
        elif job.mode == "ratio":
            control_hz = self.control_hz
        actors = [
            spawn(
                f"actor-{i}",
                actor_argv(
                    run_id,
                    f"actor-{i}",
                    args.env,
                    port,
                    seed=job.seed * 100 + i,
                    control_hz=control_hz,
                    summary_file=job_dir / f"actor-{i}.json",
                    extra=actor_extra,
                ),
                job_dir / "logs",
                nice=args.nice,
            )
            for i in range(job.actors)
        ]
        try:
            rc = learner.wait(args.job_timeout_s)
            learner_done = time.perf_counter()
            actor_rcs = [actor.wait(120) for actor in actors]
        finally:
            for actor in actors:
                actor.stop(30)
            learner.stop(60)
            watcher.close()
        if rc != 0 or not (run_dir / "summary.json").exists():
            raise RuntimeError(f"{job.name}: learner exited {rc}:\n{learner.tail()}")
        summary = read_json(run_dir / "summary.json")
        actor_files = [job_dir / f"actor-{i}.json" for i in range(job.actors)]
        actor_info = [read_json(path) for path in actor_files if path.exists()]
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
            "c_train": summary["smoothness"]["train"].get("continuity_cost"),
            "updates_per_step": summary["metrics"].get("train/updates_per_step"),
            "scheduled_updates_per_step": summary["metrics"].get("train/scheduled_updates_per_step"),
            "actor_wait_s": summary["metrics"].get("lead/actor_wait_s"),
            "actor_rcs": actor_rcs,
            "actors_info": actor_info,
        }


def _stats(values: list[float]) -> tuple[float, float]:
    """Mean and standard error of the mean (0 for one value)."""
    if len(values) < 2:
        return statistics.fmean(values), 0.0
    return statistics.fmean(values), statistics.stdev(values) / len(values) ** 0.5


def _cell(values: list[float], digits: int) -> str:
    mean, se = _stats(values)
    return f"{mean:.{digits}f} +- {se:.{digits}f}"


def report(results: list[dict[str, Any]], env_id: str, algo: str = "sac") -> dict[str, Any]:
    """Print one table per mode and strategy (each system's deterministic return and C_train, mean
    +- s.e. over seeds, wall time, and where Steady's mean lies against SB3's per-seed range); return
    it as a mapping."""
    table: dict[str, Any] = {}
    for mode, strategy in sorted({(r["mode"], r.get("strategy", "gsde")) for r in results}):
        group = [r for r in results if r["mode"] == mode and r.get("strategy", "gsde") == strategy]
        labels = sorted({r.get("label", r["system"]) for r in group}, key=lambda x: (x != "sb3", x))
        rows = {
            label: sorted((r for r in group if r.get("label", r["system"]) == label), key=lambda r: r["seed"])
            for label in labels
        }
        sb3 = [r["eval_mean"] for r in rows.get("sb3", [])]
        entry: dict[str, Any] = {}
        print(
            f"\n{env_id} {algo} {mode} {strategy}: deterministic eval return and C_train, "
            "mean +- s.e. over seeds"
        )
        for label, items in rows.items():
            returns = [r["eval_mean"] for r in items]
            costs = [r["c_train"] for r in items if r.get("c_train") is not None]
            walls = [r["wall_s"] for r in items]
            lo, hi = (min(sb3), max(sb3)) if sb3 else (None, None)
            mean = statistics.fmean(returns)
            inside = None if lo is None or label == "sb3" else lo <= mean <= hi
            entry[label] = {
                "per_seed": dict(zip([r["seed"] for r in items], returns, strict=True)),
                "return": _stats(returns),
                "c_train": _stats(costs) if costs else None,
                "wall_s": walls,
                "inside_sb3_seed_range": inside,
                "updates_per_step": [r.get("updates_per_step") for r in items],
                "actor_wait_s": [r.get("actor_wait_s") for r in items],
                "owed_at_budget": [r.get("owed_at_budget") for r in items],
            }
            print(
                f"  {label:<10} return {_cell(returns, 1):>18}   C_train "
                f"{_cell(costs, 2) if costs else 'n/a':>14}   wall {statistics.fmean(walls):6.0f} s   "
                f"per seed {', '.join(f'{v:.1f}' for v in returns)}"
                + ("" if inside is None else f"   {'inside' if inside else 'OUTSIDE'} SB3's seed range")
            )
        td3 = PAPER_TD3.get((env_id, strategy)) if algo == "td3" else None
        if td3 is not None:
            entry["paper"] = {"return": list(td3), "c_train": None, "budget": 10**6, "runs": 10}
            print(f"  {'paper':<10} return {td3[0]:>9} +- {td3[1]:<6}   (TD3, 1e6 steps, 10 runs)")
        paper = PAPER_SAC.get((env_id, strategy)) if algo == "sac" else None
        if paper is not None:
            (ret, ret_se), (cost, cost_se) = paper
            entry["paper"] = {
                "return": [ret, ret_se],
                "c_train": [cost, cost_se],
                "budget": 10**6,
                "runs": 10,
            }
            print(
                f"  {'paper':<10} return {ret:>9} +- {ret_se:<6}   C_train {cost:>6} +- {cost_se:<5} "
                "(1e6 steps, 10 runs)"
            )
        table[f"{mode}/{strategy}"] = entry
    return table


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algo", choices=tuple(STRATEGIES), default="sac", help="sac or td3")
    parser.add_argument(
        "--env", default="Pendulum-v1", help="an entry of bench/configs/zoo_sac.yml (td3: td3_zoo.yml)"
    )
    parser.add_argument("--modes", default="ratio,episodic", help="comma-separated: ratio, episodic, free")
    parser.add_argument(
        "--strategies", default="gsde", help="comma-separated: gsde, gaussian (td3: gsde, normal)"
    )
    parser.add_argument("--actors", default="1", help="free mode: comma-separated Steady actor counts")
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
            "free",
            "0",
            400,
            100,
        )
        args.actors, args.eval_episodes, args.job_timeout_s = "2", 1, 300.0
        out = args.out or smoke.out("parity")
        results, expected = [], 0
        # every code path once: SB3's SAC and TD3 references, Steady's SAC with gSDE, TD3 with Gaussian
        # noise and with the paper's gSDE (which has no SB3 reference); SAC's Gaussian baseline is one flag
        for algo, strategies in (("sac", "gsde"), ("td3", "normal,gsde")):
            run_args = argparse.Namespace(**{**vars(args), "algo": algo, "strategies": strategies})
            run_args.out = out / algo
            done, jobs = run(run_args, parser)
            results, expected = results + done, expected + jobs
        smoke.require(len(results) == expected, f"{expected - len(results)} of {expected} jobs failed")
        smoke.figures(
            "learning_parity",
            {
                f"{r.get('algo', 'sac')}-{r['label']}-{r['mode']}-{r['strategy']}": {
                    k: r.get(k) for k in ("eval_mean", "c_train", "n_updates", "wall_s", "num_timesteps")
                }
                for r in results
            },
        )
        return
    run(args, parser)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> tuple[list[dict[str, Any]], int]:
    """Run every job of `args` and print the report; the results and how many jobs there were."""
    zoo = load_entry(args.env, ZOO_FILES[args.algo])
    zoo_budget = int(zoo["n_timesteps"])
    if args.budget is None:
        args.budget = zoo_budget
    if args.learning_starts is None and args.budget < zoo_budget and "learning_starts" in zoo:
        args.learning_starts = max(1, round(int(zoo["learning_starts"]) * args.budget / zoo_budget))
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not set(modes) <= set(MODES):
        parser.error(f"--modes must be from {', '.join(MODES)}")
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    strategies = [x.strip() for x in args.strategies.split(",") if x.strip()]
    if not set(strategies) <= set(STRATEGIES[args.algo]):
        parser.error(f"--strategies must be from {', '.join(STRATEGIES[args.algo])} for {args.algo}")
    if args.algo == "td3" and set(modes) != {"free"}:
        parser.error("--algo td3 runs the free mode (the Zoo's schedule with the ratio held)")
    counts = sorted({int(n) for n in args.actors.split(",") if n.strip()})
    if not counts or min(counts) < 1:
        parser.error("--actors must list counts >= 1")
    args.out = args.out or RESULTS / (
        f"parity-{args.env}" if args.algo == "sac" else f"parity-td3-{args.env}"
    )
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
    jobs = [
        job
        for seed in seeds
        for mode in modes
        for strategy in strategies
        for job in [
            *([Job("sb3", mode, seed, strategy)] if (args.algo, strategy) != ("td3", "gsde") else []),
            *(Job("steady", mode, seed, strategy, n) for n in (counts if mode == "free" else [1])),
        ]
    ]
    started = time.perf_counter()
    results: list[dict[str, Any]] = []
    with ThreadPoolExecutor(args.jobs) as pool:
        futures = [pool.submit(parity.run_job, job) for job in jobs]
        for future in futures:
            try:
                results.append(future.result())
            except Exception as error:  # keep the other jobs' results
                print(f"job failed: {error}", file=sys.stderr, flush=True)
    table = report(results, args.env, args.algo)
    write_json(
        args.out / "summary.json",
        {"env": args.env, "machine": machine_line(), "wall_s": time.perf_counter() - started, "modes": table},
    )
    return results, len(jobs)


if __name__ == "__main__":
    main()
