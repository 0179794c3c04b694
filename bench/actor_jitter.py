"""Actor control-loop jitter at fixed rates, with the learner idle and with it training flat out.

Each case starts a real `steady-learner` and one real `steady-actor` (the CLIs, loopback Zenoh) on
`--env` (HalfCheetahBulletEnv-v0 by default) with the Zoo entry's [400, 300] networks, runs the actor
at `--control-hz` for `--duration-s` (`--max-steps = rate x duration`), then stops the learner.
Conditions:

* ``idle``: `learning_starts` above anything the run reaches, so the learner only ingests and never
  takes a gradient step: the baseline with no training on the machine;
* ``busy``: `learning_starts=256` and `--updates-per-step 8`, so the learner owes more gradient steps
  than it can pay at either rate and trains without pause, publishing [400, 300] weights every 64
  updates, which the actor's receiver thread decodes and builds while the loop runs.

Both use `use_sde_at_warmup=true`, so the actor runs the numpy policy and gSDE noise from its first
step in both conditions (otherwise the idle actor would take uniform random actions).
Figures come from the actor itself: `jitter_p50_ms` / `jitter_p99_ms` (|tick start - schedule| over
every tick of the run, from its --summary-file), `rate_overruns` (ticks more than one period late, after
which the schedule restarts) and the achieved rate, the length-weighted mean of the `achieved_hz` of
its EpisodeReports (received by a monitor subscription; the summary file has no achieved rate).
The learner runs at `--nice` (5), the measured actor at `--actor-nice` (0, as a robot's loop would).
Cases run in the order rate x (idle, busy), so idle and busy alternate.

    .venv/bin/python bench/actor_jitter.py --rates 30,200 --duration-s 60
    .venv/bin/python bench/actor_jitter.py --smoke   # Pendulum-v1, 100 Hz, busy, 3 s: SMOKE figures
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import time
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
    spawn,
    stamp,
    write_json,
)
from _zoo import ZOO_FILE

CONDITIONS = ("idle", "busy")


def run_case(
    args: argparse.Namespace, hz: float, condition: str, out: Path, actor_args: str = ""
) -> dict[str, Any]:
    run_id = f"jitter-{condition}-{int(hz)}hz-{int(time.time())}"
    run_dir = out / run_id
    port = free_port()
    steps = int(hz * args.duration_s)
    params: dict[str, Any] = {"n_timesteps": 10**9, "use_sde_at_warmup": True}
    extra = ["--checkpoint-every-steps", str(10**12)]
    if condition == "idle":
        params["learning_starts"] = 10**9
    else:
        params["learning_starts"] = 256
        extra += ["--updates-per-step", "8"]
    learner = spawn(
        "learner",
        learner_argv(
            run_id,
            run_dir,
            port,
            hyperparams=ZOO_FILE,
            env_id=args.env,
            params=params,
            extra=extra,
        ),
        run_dir / "processes",
        nice=args.nice,
    )
    watcher = RunWatcher(run_id, port)
    summary_file = run_dir / "actor.json"
    actor = spawn(
        "actor",
        actor_argv(
            run_id,
            "actor-0",
            args.env,
            port,
            seed=1,
            control_hz=hz,
            summary_file=summary_file,
            extra=["--max-steps", str(steps), *shlex.split(actor_args)],
        ),
        run_dir / "processes",
        nice=args.actor_nice,
    )
    hogs = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL)
        for _ in range(args.hogs)
    ]
    try:
        rc = actor.wait(args.duration_s * 3 + 120)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
        learner.stop(120)
        watcher.close()
    if rc != 0 or not summary_file.exists():
        raise RuntimeError(f"actor exited {rc}:\n{actor.tail()}")
    summary = read_json(summary_file)
    reports = [r for _, r in watcher.episodes if not r.deterministic]
    length = sum(r.length for r in reports)
    achieved = sum(r.achieved_hz * r.length for r in reports) / length if length else float("nan")
    last = watcher.status[-1][1] if watcher.status else None
    result = {
        "env": args.env,
        "condition": condition,
        "hogs": args.hogs,
        "actor_args": actor_args,
        "control_hz": hz,
        "steps": summary["steps_total"],
        "jitter_p50_ms": summary["jitter_p50_ms"],
        "jitter_p99_ms": summary["jitter_p99_ms"],
        "episode_jitter_p99_ms_max": max((r.jitter_p99_ms for r in reports), default=float("nan")),
        "rate_overruns": summary["rate_overruns"],
        "achieved_hz": achieved,
        "learner_n_updates": last.n_updates if last else None,
        "learner_weights_version": last.weights_version if last else None,
        "dropped_batches": summary.get("dropped_batches"),
    }
    print(
        f"{hz:5.0f} Hz, learner {condition}, {args.hogs} CPU hogs, actor [{actor_args}]: "
        f"jitter p50 {result['jitter_p50_ms']:.3f} ms, "
        f"p99 {result['jitter_p99_ms']:.3f} ms, overruns {result['rate_overruns']}, achieved "
        f"{achieved:.2f} Hz over {result['steps']} steps; learner {result['learner_n_updates']} "
        f"gradient steps, weights v{result['learner_weights_version']}",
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
    parser.add_argument("--rates", default="30,200", help="comma-separated control rates in Hz")
    parser.add_argument("--conditions", default="idle,busy", help="comma-separated: idle, busy")
    parser.add_argument("--duration-s", type=float, default=60.0, help="seconds of control loop per case")
    parser.add_argument("--nice", type=int, default=5, help="niceness of the learner")
    parser.add_argument("--actor-nice", type=int, default=0, help="niceness of the measured actor")
    parser.add_argument("--out", type=Path, default=None, help="default bench/results/jitter-STAMP")
    parser.add_argument(
        "--hogs", type=int, default=0, help="CPU-burning processes (nice 0) running during each case"
    )
    parser.add_argument(
        "--actor-variants",
        default="",
        help="';'-separated extra actor flag sets to compare, e.g. ';--rt-priority 50' (default: none)",
    )
    smoke.add_flag(parser)
    args = parser.parse_args(argv)
    if args.smoke:
        smoke.banner("actor_jitter")
        args.env, args.rates, args.conditions, args.duration_s = "Pendulum-v1", "100", "busy", 3.0
        args.hogs, args.actor_variants = 0, ""
    conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    if not set(conditions) <= set(CONDITIONS):
        parser.error(f"--conditions must be from {', '.join(CONDITIONS)}")
    out = args.out or (smoke.out("jitter") if args.smoke else RESULTS / f"jitter-{stamp()}")
    out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine_line()}", flush=True)
    results = []
    for hz in [float(r) for r in args.rates.split(",") if r.strip()]:
        for condition in conditions:
            for actor_args in args.actor_variants.split(";"):
                row = run_case(args, hz, condition, out, actor_args.strip())
                results.append(row)
                append_csv(out / "jitter.csv", row)
                write_json(out / "jitter.json", {"machine": machine_line(), "cases": results})
    worst = max(r["jitter_p99_ms"] for r in results)
    print(f"worst p99 deviation {worst:.3f} ms (aim < 1 ms); results in {out}")
    if args.smoke:
        row = results[0]
        smoke.require(row["steps"] == 300, f"the actor ran {row['steps']} of 300 steps")
        smoke.figures(
            "actor_jitter",
            {
                k: row[k]
                for k in (
                    "control_hz",
                    "steps",
                    "jitter_p50_ms",
                    "jitter_p99_ms",
                    "rate_overruns",
                    "achieved_hz",
                    "learner_n_updates",
                )
            },
        )


if __name__ == "__main__":
    main()
