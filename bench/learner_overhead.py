"""Learner overhead: gradient steps/s of steady-learner while it ingests from two actors, relative to SB3's
`train()` alone on the same networks, batch size and buffer fill.

* **Steady**: a real `steady-learner` (ratio mode, `--updates-per-step 8`, so it always owes more
  gradient steps than it can pay and trains without pause) with two real `steady-actor` processes
  at `--actor-hz` each, on `--env` with its Zoo entry ([400, 300], batch 256 for HalfCheetah). A
  monitor subscription timestamps the learner's 1 Hz LearnerStatus messages on receipt; the rate is
  the change of `n_updates` over the change of receipt time across the measurement window, from
  `--settle-s` after the first gradient step to `--duration-s` later. Everything the learner does
  besides `train()` is inside that window: decoding and validating batches (inbox thread), writing
  them into the replay buffer, publishing weights every 64 gradient steps (export + encode + put),
  status messages, logging.
* **SB3 alone**: a fresh process builds `SAC` from the same Zoo entry, fills its replay buffer with
  as many random transitions as the Steady learner held at the middle of its window, and calls
  `model.train(gradient_steps=16, batch_size=...)` (the learner's `--train-chunk` default) in a loop
  for `--baseline-s`; rate = gradient steps / wall time of those calls.

Order: baseline, then for each actor rate a Steady run followed by a baseline, so every Steady run
sits between two baselines; its ratio is against their mean. torch uses one thread everywhere and
the learner and baseline run at the same niceness.

    .venv/bin/python bench/learner_overhead.py --actor-hz 30,200 --duration-s 45
    .venv/bin/python bench/learner_overhead.py --smoke   # Pendulum-v1, 100 Hz, 3 s windows: SMOKE figures
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import time
from pathlib import Path
from typing import Any

import _smoke as smoke
from _common import (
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
    spawn,
    stamp,
    write_json,
)
from _zoo import ZOO_FILE, load_entry, make_env, sb3_kwargs

SCRIPT = Path(__file__).resolve()


def worker_baseline(args: argparse.Namespace) -> None:
    """Time SB3 train() chunks on a buffer of `--fill` random transitions; print a JSON line."""
    import numpy as np
    import torch
    from stable_baselines3 import SAC

    torch.set_num_threads(1)
    kwargs = sb3_kwargs(load_entry(args.env))
    env = make_env(args.env)
    model = SAC("MlpPolicy", env, seed=0, device="cpu", verbose=0, **kwargs)
    no_sb3_log_folder(model)
    buffer = model.replay_buffer
    assert buffer is not None
    rng = np.random.default_rng(0)
    n = min(args.fill, buffer.buffer_size)
    obs_shape = buffer.observations.shape[2:]
    buffer.observations[:n, 0] = rng.standard_normal((n, *obs_shape)).astype(np.float32)
    buffer.next_observations[:n, 0] = rng.standard_normal((n, *obs_shape)).astype(np.float32)
    buffer.actions[:n, 0] = rng.uniform(-1, 1, (n, buffer.action_dim)).astype(np.float32)
    buffer.rewards[:n, 0] = rng.standard_normal(n).astype(np.float32)
    buffer.pos, buffer.full = n % buffer.buffer_size, n == buffer.buffer_size
    batch = int(kwargs.get("batch_size", 256))
    for _ in range(2):
        model.train(gradient_steps=16, batch_size=batch)
    done, busy = 0, 0.0
    started = time.perf_counter()
    while time.perf_counter() - started < args.baseline_s:
        t0 = time.perf_counter()
        model.train(gradient_steps=16, batch_size=batch)
        busy += time.perf_counter() - t0
        done += 16
    print(json.dumps({"updates_per_s": done / busy, "updates": done, "fill": n}))


def baseline(args: argparse.Namespace, fill: int) -> dict[str, Any]:
    prefix = ["nice", "-n", str(args.nice)] if args.nice else []
    argv = [str(SCRIPT), "--worker", "baseline", "--env", args.env, "--fill", str(fill)]
    argv += ["--baseline-s", str(args.baseline_s)]
    proc = subprocess.run(
        [*prefix, PYTHON, *argv], capture_output=True, text=True, cwd=str(REPO), timeout=600
    )
    if proc.returncode != 0:
        raise RuntimeError(f"baseline failed:\n{proc.stderr[-3000:]}")
    line = next(x for x in reversed(proc.stdout.splitlines()) if x.startswith("{"))
    result = dict(json.loads(line))
    print(f"SB3 train() alone, buffer {fill}: {result['updates_per_s']:.1f} gradient steps/s", flush=True)
    return result


def steady(args: argparse.Namespace, hz: float, out: Path) -> dict[str, Any]:
    run_id = f"overhead-{int(hz)}hz-{int(time.time())}"
    run_dir = out / run_id
    port = free_port()
    learner = spawn(
        "learner",
        learner_argv(
            run_id,
            run_dir,
            port,
            hyperparams=ZOO_FILE,
            env_id=args.env,
            params={"n_timesteps": 10**9, "learning_starts": args.learning_starts},
            extra=["--updates-per-step", "8", "--checkpoint-every-steps", str(10**12)],
        ),
        run_dir / "processes",
        nice=args.nice,
    )
    watcher = RunWatcher(run_id, port)
    actors = [
        spawn(
            f"actor-{i}",
            actor_argv(run_id, f"actor-{i}", args.env, port, seed=i + 1, control_hz=hz),
            run_dir / "processes",
            nice=args.nice,
        )
        for i in range(2)
    ]
    try:
        deadline = time.monotonic() + 300
        first: float | None = None
        while time.monotonic() < deadline:
            status = watcher.latest()
            if status is not None and status.n_updates > 0 and first is None:
                first = time.perf_counter()
            if first is not None and time.perf_counter() - first >= args.settle_s + args.duration_s + 1.5:
                break
            if learner.returncode is not None:
                raise RuntimeError(f"learner exited:\n{learner.tail()}")
            time.sleep(0.2)
        if first is None:
            raise RuntimeError(f"the learner never trained:\n{learner.tail()}")
    finally:
        for actor in actors:
            actor.stop(60)
        learner.stop(120)
        watcher.close()
    begin, end = first + args.settle_s, first + args.settle_s + args.duration_s
    # the status messages nearest the window's ends: on a loaded machine the learner may send only one
    # inside a short window (the smoke run's is 3 s), and one status alone measures no rate
    statuses = list(watcher.status)
    before = [p for p in statuses if p[0] <= begin] or statuses[:1]
    after = [p for p in statuses if p[0] >= end] or statuses[-1:]
    (t0, s0), (t1, s1) = before[-1], after[0]
    if t1 <= t0:
        raise RuntimeError(f"fewer than two learner status messages around the window ({len(statuses)})")
    window = [(t, s) for t, s in statuses if t0 <= t <= t1]
    owed = [s.metrics.get("learner/owed_updates", 0.0) for _, s in window]
    rate = (s1.n_updates - s0.n_updates) / (t1 - t0)
    result = {
        "actor_hz": hz,
        "actors": 2,
        "updates_per_s": rate,
        "window_s": t1 - t0,
        "updates_in_window": s1.n_updates - s0.n_updates,
        "transitions_in_window": s1.num_timesteps - s0.num_timesteps,
        "buffer_mid_window": (s0.num_timesteps + s1.num_timesteps) // 2,
        "owed_min_in_window": min(owed),
        "weights_published_in_window": s1.weights_version - s0.weights_version,
        "lost": s1.counters.get("transport/lost", 0),
    }
    print(
        f"Steady learner with 2 actors at {hz:.0f} Hz: {rate:.1f} gradient steps/s over {t1 - t0:.1f} s "
        f"({result['transitions_in_window']} transitions ingested, owed >= {min(owed):.0f} throughout, "
        f"{result['weights_published_in_window']} weights published)",
        flush=True,
    )
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--env", default="HalfCheetahBulletEnv-v0", help="an entry of bench/configs/zoo_sac.yml"
    )
    parser.add_argument(
        "--actor-hz", default="30,200", help="comma-separated control rates of the two actors"
    )
    parser.add_argument("--duration-s", type=float, default=45.0, help="measurement window per Steady run")
    parser.add_argument("--settle-s", type=float, default=5.0, help="skipped after the first gradient step")
    parser.add_argument("--baseline-s", type=float, default=30.0, help="seconds of SB3 train() per baseline")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--nice", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None, help="default bench/results/overhead-STAMP")
    smoke.add_flag(parser)
    parser.add_argument("--worker", choices=("baseline",), help=argparse.SUPPRESS)
    parser.add_argument("--fill", type=int, default=10_000, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.smoke and not args.worker:
        smoke.banner("learner_overhead")
        args.env, args.actor_hz, args.duration_s, args.settle_s = "Pendulum-v1", "100", 3.0, 1.0
        args.baseline_s, args.learning_starts = 2.0, 200
    if args.worker:
        worker_baseline(args)
        return
    out = args.out or (smoke.out("overhead") if args.smoke else RESULTS / f"overhead-{stamp()}")
    out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine_line()}", flush=True)
    rates = [float(r) for r in args.actor_hz.split(",") if r.strip()]
    guess = args.learning_starts + int(2 * rates[0] * (args.settle_s + args.duration_s / 2 + 10))
    baselines = [baseline(args, guess)]
    rows = []
    for hz in rates:
        run = steady(args, hz, out)
        baselines.append(baseline(args, run["buffer_mid_window"]))
        reference = statistics.fmean(b["updates_per_s"] for b in baselines[-2:])
        run["baseline_updates_per_s"] = reference
        run["ratio"] = run["updates_per_s"] / reference
        rows.append(run)
        append_csv(out / "overhead.csv", run)
        write_json(out / "overhead.json", {"machine": machine_line(), "runs": rows, "baselines": baselines})
        print(
            f"  ratio to SB3 train() alone (mean of the baselines around it): {run['ratio']:.3f}", flush=True
        )
    if args.smoke:
        smoke.figures(
            "learner_overhead",
            {k: rows[0][k] for k in ("actor_hz", "updates_per_s", "baseline_updates_per_s", "ratio", "lost")},
        )
    print(f"results in {out}")


if __name__ == "__main__":
    main()
