"""Run the grid {strategy} x {env} x {seed} through `steady-local`, then write the report.

Each run is one `python -m steady_launcher.main` (a learner, one training actor and the dedicated
evaluation actor, torch on one thread each, under `nice -n 5`) on the RL Zoo entry of the env in
`bench/smoothness/sac_pybullet.yml` (`--hyperparams`), with:

* ``--exploration`` / ``-e`` of the strategy (see `strategies.py`);
* ``--train-mode episodic --sync-at-reset`` and ``-p train_freq=[1, episode] -p gradient_steps=-1``
  (the default ``--train-mode episodic``, the paper's protocol: updates at the end of each episode,
  while the robot waits), or the Zoo's own train_freq / gradient_steps with ``--train-mode ratio``;
* ``-p n_timesteps=BUDGET`` and, below the entry's n_timesteps, ``learning_starts`` scaled with the
  budget; ``--eval-every-steps`` / ``--eval-episodes`` scaled likewise (see `settings.py`: at
  ``--budget 1000000`` everything is the paper's setting);
* the grid's own ``-p KEY=VALUE`` last (they win).

Outputs under ``--out`` (default ``bench/results/smoothness``): ``runs/NAME/`` (the launcher's run
directory), ``logs/NAME.log`` (its output), ``results/NAME.json`` (the run's row and settings, written
when it succeeded), ``runs.csv`` (every result in ``results/``), ``table.md`` and ``pareto.png``. A
rerun with the same ``--out`` skips runs that have a result, and refuses to mix in a result made with
other settings. NAME is ``ENV__STRATEGY__bBUDGET__sSEED``.

    .venv/bin/python -m bench.smoothness --strategies gsde-8,ou --envs Pendulum-v1 --seeds 0 --budget 1600
    .venv/bin/python -m bench.smoothness --envs HalfCheetahBulletEnv-v0,HopperBulletEnv-v0 --seeds 0,1,2 \\
        --budget 50000
    .venv/bin/python -m bench.smoothness --budget 1000000 --seeds 0,1,2,3,4,5,6,7,8,9   # the paper's setting
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import _smoke as smoke
from . import collect, report, settings
from .strategies import Strategy, StrategyError, parse_strategies, sort_key

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "bench" / "results" / "smoothness"
PYTHON = sys.executable
DEFAULT_STRATEGIES = "none,gaussian,ou,param_noise,gsde-8,gsde-64,gsde-episodic"
DEFAULT_ENVS = "HalfCheetahBulletEnv-v0,HopperBulletEnv-v0"
REQUIRED_FLAGS = ("--exploration", "--exploration-param", "--eval-every-steps", "--eval-episodes")


@dataclass(frozen=True)
class Run:
    env: str
    strategy: Strategy
    seed: int


class Grid:
    """The runs of one invocation, their commands and their results."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.out: Path = args.out
        self.user_params = settings.parse_params(args.param)
        self.lock = threading.Lock()
        self.children: dict[str, subprocess.Popen[bytes]] = {}
        self.stopping = threading.Event()
        self.entries = {env: settings.load_entry(args.hyperparams, env) for env in args.envs}

    def name(self, run: Run) -> str:
        return f"{run.env}__{run.strategy.name}__b{self.args.budget}__s{run.seed}"

    def config(self, run: Run) -> dict[str, Any]:
        """Everything that makes a run what it is; a stored result must match it to be reused."""
        args = self.args
        return {
            "env": run.env,
            "strategy": run.strategy.name,
            "exploration": run.strategy.launcher_flags(),
            "seed": run.seed,
            "budget": args.budget,
            "train_mode": args.train_mode,
            "eval_every": args.eval_every,
            "eval_episodes": args.eval_episodes,
            "control_hz": args.control_hz,
            "hyperparams_entry": self.entries[run.env],
            "overrides": settings.run_overrides(
                self.entries[run.env], args.budget, args.train_mode, self.user_params
            ),
        }

    def command(self, run: Run) -> list[str]:
        args = self.args
        cfg = self.config(run)
        argv = [
            PYTHON,
            "-m",
            args.launcher_module,
            "--env",
            run.env,
            "--actors",
            "1",
            "--total-timesteps",
            str(args.budget),
            "--hyperparams",
            str(args.hyperparams),
            "--hyperparams-entry",
            run.env,
            "--seed",
            str(run.seed),
            "--run-id",
            self.name(run),
            "--runs-dir",
            str(self.out / "runs"),
            "--torch-threads",
            "1",
            "--control-hz",
            str(args.control_hz),
            "--train-mode",
            args.train_mode,
            "--eval-every-steps",
            str(args.eval_every),
            "--eval-episodes",
            str(args.eval_episodes),
            "--quiet",
            *run.strategy.launcher_flags(),
        ]
        if args.train_mode == "episodic":
            argv.append("--sync-at-reset")
        for key, value in cfg["overrides"].items():
            if key == "n_timesteps":
                continue  # steady-local passes --total-timesteps to the learner as n_timesteps
            argv += ["-p", f"{key}={settings.format_value(value)}"]
        if args.nice:
            argv = ["nice", "-n", str(args.nice), *argv]
        return argv

    def result_path(self, run: Run) -> Path:
        return self.out / "results" / f"{self.name(run)}.json"

    def existing(self, run: Run) -> dict[str, Any] | None:
        """The stored result of this run, None if there is none; SystemExit if it has other settings."""
        path = self.result_path(run)
        if not path.exists():
            return None
        stored = json.loads(path.read_text())
        mine = json.loads(json.dumps(self.config(run)))
        if stored.get("config") != mine:
            keys = sorted(k for k in mine if stored.get("config", {}).get(k) != mine[k])
            raise SystemExit(
                f"{path} was made with other settings ({', '.join(keys)} differ): use another --out, "
                "or delete that file to rerun it"
            )
        return stored

    def run_one(self, run: Run) -> dict[str, Any] | None:
        if self.stopping.is_set():
            return None
        stored = self.existing(run)
        if stored is not None:
            return dict(stored["row"])
        name = self.name(run)
        run_dir = self.out / "runs" / name
        if run_dir.exists():
            shutil.rmtree(run_dir)  # an unfinished earlier attempt: start afresh, never resume
        log_path = self.out / "logs" / f"{name}.log"
        log_path.parent.mkdir(parents=True, exist_ok=True)
        argv = self.command(run)
        print(f"[{time.strftime('%H:%M:%S')}] start {name}", flush=True)
        started = time.perf_counter()
        with log_path.open("wb") as log:
            log.write((" ".join(argv) + "\n").encode())
            log.flush()
            popen = subprocess.Popen(
                argv,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                cwd=str(REPO),
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
            with self.lock:
                self.children[name] = popen
            try:
                rc = popen.wait(timeout=self.args.run_timeout_s)
            except subprocess.TimeoutExpired:
                rc = _stop(popen)
                print(
                    f"[{time.strftime('%H:%M:%S')}] {name}: timed out after {self.args.run_timeout_s:.0f} s"
                )
            finally:
                with self.lock:
                    self.children.pop(name, None)
        wall = time.perf_counter() - started
        if rc != 0 or self.stopping.is_set():
            print(f"[{time.strftime('%H:%M:%S')}] FAILED {name} (exit {rc}); see {log_path}", flush=True)
            return None
        try:
            row = collect.collect_run(
                run_dir,
                env=run.env,
                strategy=run.strategy.name,
                seed=run.seed,
                budget=self.args.budget,
                wall_s=wall,
            )
        except collect.RunIncomplete as error:
            print(f"[{time.strftime('%H:%M:%S')}] FAILED {name}: {error}", flush=True)
            return None
        path = self.result_path(run)
        path.parent.mkdir(parents=True, exist_ok=True)
        # written under another name and renamed: a parallel job listing results/ never reads half a file
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps({"row": row, "config": self.config(run), "command": argv}, indent=2))
        tmp.replace(path)
        print(
            f"[{time.strftime('%H:%M:%S')}] done {name}: final eval return {row['final_eval_return']:.1f}, "
            f"C_train {row['train_continuity_cost']:.3f}, {wall:.0f} s ({row['steps_per_s']:.1f} steps/s), "
            f"lost {row['lost_transitions']}"
            + (
                f"; WARNING: last evaluation at {row['final_eval_timesteps']} steps, not at the budget"
                if row["final_eval_timesteps"] < self.args.budget
                else ""
            ),
            flush=True,
        )
        with self.lock:
            self.write_runs_csv()
        return row

    def write_runs_csv(self) -> list[dict[str, Any]]:
        """runs.csv from every result in results/ (this grid's and earlier ones')."""
        rows = [json.loads(p.read_text())["row"] for p in sorted((self.out / "results").glob("*.json"))]
        rows.sort(key=lambda r: (r["budget"], r["env"], sort_key(r["strategy"]), r["seed"]))
        collect.write_runs_csv(self.out / "runs.csv", rows)
        return rows

    def interrupt_all(self) -> None:
        self.stopping.set()
        with self.lock:
            children = list(self.children.values())
        for popen in children:
            if popen.poll() is None:
                popen.send_signal(signal.SIGINT)  # steady-local stops its actors and learner


def _stop(popen: subprocess.Popen[bytes]) -> int:
    """SIGINT (the launcher stops its children), then SIGKILL to its process group after 60 s."""
    popen.send_signal(signal.SIGINT)
    try:
        return popen.wait(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(popen.pid, signal.SIGKILL)
        return popen.wait()


def check_launcher(module: str) -> None:
    """Exit with a message when `steady-local` lacks a flag the grid needs."""
    help_text = subprocess.run(
        [PYTHON, "-m", module, "--help"], capture_output=True, text=True, cwd=str(REPO)
    ).stdout
    missing = [f for f in REQUIRED_FLAGS if f not in help_text]
    if missing:
        raise SystemExit(f"steady-local has no {', '.join(missing)} yet: the grid cannot run")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m bench.smoothness",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--strategies", default=DEFAULT_STRATEGIES, help="comma-separated, see strategies.py")
    parser.add_argument("--envs", default=DEFAULT_ENVS, help="comma-separated entries of --hyperparams")
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds")
    parser.add_argument(
        "--budget", type=int, default=None, help="env steps per run (default: paper, 1000000)"
    )
    parser.add_argument(
        "--eval-every",
        type=int,
        default=None,
        help="steps between evaluations (default: min(10000, budget // 10))",
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=None,
        help="episodes per evaluation (default: 20 from budget 100000, else max(3, ceil(20 budget / 1e5)))",
    )
    parser.add_argument("--train-mode", choices=("episodic", "ratio"), default="episodic")
    parser.add_argument("--control-hz", type=float, default=0.0, help="actors' rate, 0: free (episodic)")
    parser.add_argument("--jobs", type=int, default=None, help="runs at once (default: cores // 2 episodic)")
    parser.add_argument("--hyperparams", type=Path, default=settings.HYPERPARAMS, help="Zoo-style YAML")
    parser.add_argument(
        "-p", "--param", action="append", default=[], metavar="KEY=VALUE", help="for every run"
    )
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--nice", type=int, default=5)
    parser.add_argument(
        "--run-timeout-s", type=float, default=None, help="per run (default: 600 s + 1 s per 5 budget steps)"
    )
    parser.add_argument("--normalize", choices=("best", "minmax"), default="best", help="see report.py")
    parser.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    smoke.add_flag(parser)
    parser.add_argument("--launcher-module", default="steady_launcher.main", help=argparse.SUPPRESS)  # tests
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.smoke:  # one 400-step gSDE-8 run on Pendulum-v1 with small nets, through steady-local
        smoke.banner("smoothness")
        args.strategies, args.envs, args.seeds, args.budget = "gsde-8", "Pendulum-v1", "0", 400
        args.eval_every, args.eval_episodes, args.jobs = 200, 1, 1
        args.param = [*args.param, "policy_kwargs=dict(net_arch=[64, 64])"]
        if args.out == RESULTS:
            args.out = smoke.out("smoothness")
    try:
        strategies = parse_strategies(args.strategies)
    except StrategyError as error:
        parser.error(str(error))
    args.envs = [e.strip() for e in args.envs.split(",") if e.strip()]
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    if args.budget is None:
        args.budget = settings.PAPER_BUDGET
    if args.eval_every is None:
        args.eval_every = settings.default_eval_every(args.budget)
    if args.eval_episodes is None:
        args.eval_episodes = settings.default_eval_episodes(args.budget)
    if args.jobs is None:
        args.jobs = settings.default_jobs(args.train_mode)
    if args.run_timeout_s is None:
        args.run_timeout_s = 600.0 + args.budget / 5.0
    try:
        grid = Grid(args)
    except (KeyError, ValueError) as error:
        parser.error(str(error.args[0]) if error.args else repr(error))
    # seed-major order: a grid stopped early still has every strategy for its first seeds
    runs = [Run(env, s, seed) for seed in seeds for env in args.envs for s in strategies]
    print(
        f"{len(runs)} runs ({len(strategies)} strategies x {len(args.envs)} envs x {len(seeds)} seeds), "
        f"budget {args.budget}, eval every {args.eval_every} steps x {args.eval_episodes} episodes, "
        f"{args.train_mode} training, {args.jobs} at once; out {args.out}",
        flush=True,
    )
    if args.dry_run:
        for run in runs:
            print(" ".join(grid.command(run)))
        return 0
    check_launcher(args.launcher_module)
    for run in runs:
        grid.existing(run)  # refuse mismatched results before starting anything
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    pool = ThreadPoolExecutor(args.jobs)
    try:
        results = list(pool.map(grid.run_one, runs))
    except KeyboardInterrupt:
        print("interrupted: stopping the running runs", flush=True)
        grid.interrupt_all()
        pool.shutdown(wait=True, cancel_futures=True)
        grid.write_runs_csv()
        return 130
    pool.shutdown()
    rows = grid.write_runs_csv()
    failed = sum(r is None for r in results)
    print(
        f"grid done in {time.perf_counter() - started:.0f} s: {len(runs) - failed} ok, {failed} failed",
        flush=True,
    )
    if rows:
        table, png = report.write_report(args.out, budget=args.budget, method=args.normalize)
        print(table.read_text())
        print(f"wrote {args.out / 'runs.csv'}, {table}" + (f", {png}" if png else ""), flush=True)
    if args.smoke:
        smoke.require(not failed and len(rows) == len(runs), f"{failed} of {len(runs)} runs failed")
        smoke.require((args.out / "table.md").exists(), "no table.md written")
        smoke.figures("smoothness", {f"{r['env']} {r['strategy']} s{r['seed']}": r for r in rows})
    return 1 if failed else 0
