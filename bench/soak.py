"""Soak: a long run in the router topology, the memory of every process, and where every transition went.

A `steady-router`, a learner and `--actors` actors (Pendulum-v1 at `--hz`, a [16, 16] net, a replay
buffer of `--buffer-size` that fills early, a budget the run never reaches) as Zenoh clients of it,
for `--duration-s`. Every `--sample-s` the resident set size (VmRSS in /proc/PID/status) of each
process is recorded (samples.csv). At the end the actors and then the learner are stopped with SIGINT
(they flush, checkpoint and write their summaries) and the figures are:
  - per process: RSS at the end of the warm-up (`--warmup-s`, the buffer is full by then), at the end,
    the largest, and the growth from the first to the second in percent;
  - the transition accounting of bench/chaos.py (_accounting.account): produced, on the wire, written
    into the buffer (the learner's num_timesteps; the buffer itself wraps), lost raw and unaccounted,
    and the counters.

    .venv/bin/python bench/soak.py                               # 1 h, 4 actors
    .venv/bin/python bench/soak.py --duration-s 600 --warmup-s 120
    .venv/bin/python bench/soak.py --smoke   # 1 actor, 6 s once data flows: SMOKE figures
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path
from typing import Any

import _smoke as smoke
from _accounting import account
from _common import (
    RESULTS,
    Proc,
    machine_line,
    stamp,
    write_json,
)
from _faults import RunShape, Topology, add_run_arguments, prepare_run

NEVER = 10**9
"""A budget the soak never reaches."""


def rss_kib(pid: int) -> int | None:
    """VmRSS of a process in KiB, or None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


def _processes(topo: Topology) -> dict[str, Proc]:
    procs = {a.proc.name: a.proc for a in topo.actors}
    if topo.learner is not None:
        procs["learner"] = topo.learner
    if topo.router is not None:
        procs["router"] = topo.router
    return procs


def memory_report(samples: list[dict[str, Any]], names: list[str], warmup_s: float) -> list[dict[str, Any]]:
    """Per process: RSS at the first sample after the warm-up, at the last sample, the maximum, growth %."""
    rows = []
    for name in names:
        series = [(s["t_s"], s[name]) for s in samples if s.get(name) is not None]
        after = [(t, v) for t, v in series if t >= warmup_s] or series
        if not after:
            continue
        start, end = after[0][1], after[-1][1]
        rows.append(
            {
                "process": name,
                "start_mib": start / 1024,
                "end_mib": end / 1024,
                "max_mib": max(v for _, v in after) / 1024,
                "growth_pct": 100.0 * (end - start) / start if start else 0.0,
                "from_s": after[0][0],
                "to_s": after[-1][0],
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--duration-s", type=float, default=3600.0)
    parser.add_argument("--warmup-s", type=float, default=300.0, help="RSS growth is measured after this")
    parser.add_argument("--sample-s", type=float, default=5.0)
    parser.add_argument("--actors", type=int, default=4)
    parser.add_argument("--hz", type=float, default=50.0)
    parser.add_argument("--buffer-size", type=int, default=20000)
    add_run_arguments(parser, out_default="soak-STAMP")
    smoke.add_flag(parser)
    args = parser.parse_args(argv)
    prepare_run(args)
    if args.smoke:
        smoke.banner("soak")
        args.duration_s, args.warmup_s, args.sample_s = 6.0, 2.0, 1.0
        args.actors, args.hz, args.buffer_size = 1, 100.0, 1000
        args.out = args.out or smoke.out("soak")
    if args.warmup_s >= args.duration_s:
        parser.error(f"--warmup-s ({args.warmup_s}) must be shorter than --duration-s ({args.duration_s})")
    out = args.out or RESULTS / f"soak-{stamp()}"
    shape = RunShape(
        budget=NEVER,
        actors=args.actors,
        control_hz=args.hz,
        checkpoint_every_steps=max(args.buffer_size, 10_000),
        buffer_size=args.buffer_size,
        nice=args.nice,
    )
    topo = Topology(out, shape, run_id="soak")
    samples: list[dict[str, Any]] = []
    result: dict[str, Any] = {"machine": machine_line(), "args": vars(args)}
    started = time.monotonic()
    try:
        topo.start()
        if args.smoke:  # the clock starts once data flows, so that process starts do not eat the run
            assert topo.wire is not None
            smoke.require(topo.wire.wait_for(100, timeout_s=120, alive=topo.gone), "no data on the wire")
            started = time.monotonic()
        names = list(_processes(topo))
        next_sample = started
        while time.monotonic() - started < args.duration_s:
            gone = topo.gone()
            if gone:
                raise RuntimeError(f"exited during the soak: {gone}; logs in {topo.logs}")
            sample: dict[str, Any] = {"t_s": round(time.monotonic() - started, 1)}
            for name, proc in _processes(topo).items():
                sample[name] = rss_kib(proc.popen.pid)
            samples.append(sample)
            next_sample += args.sample_s
            time.sleep(max(0.0, next_sample - time.monotonic()))
        for actor in topo.actors:
            actor.proc.interrupt()
        codes = {a.proc.name: a.proc.wait(60) for a in topo.actors}
        assert topo.learner is not None
        codes["learner"] = topo.learner.stop(120)
        assert topo.wire is not None
        time.sleep(1.0)
        result["exit_codes"] = codes
        result["memory"] = memory_report(samples, names, args.warmup_s)
        result["accounting"] = account(
            topo.incarnations(), topo.learner_summary(), topo.wire.by_actor()
        ).as_dict()
    finally:
        topo.stop_everything()
        result["wall_s"] = time.monotonic() - started
        if samples:
            with (out / "samples.csv").open("w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=list(samples[0]))
                writer.writeheader()
                writer.writerows(samples)
        write_json(out / "soak.json", result)
    print(machine_line())
    print(f"| process | RSS at {args.warmup_s:.0f} s (MiB) | end (MiB) | max (MiB) | growth |")
    print("|---|---:|---:|---:|---:|")
    for row in result["memory"]:
        print(
            f"| {row['process']} | {row['start_mib']:.1f} | {row['end_mib']:.1f} | {row['max_mib']:.1f} | "
            f"{row['growth_pct']:+.2f} % |"
        )
    acc = result["accounting"]
    print(
        f"produced {acc['produced']:,}, on the wire {acc['on_wire']:,}, in the buffer {acc['in_buffer']:,}, "
        f"past the budget {acc['after_budget']:,}; lost raw {acc['lost_raw']:,}, unaccounted "
        f"{acc['unexplained']:,}; counters: lost {acc['counter_lost_batches']} batches, duplicates "
        f"{acc['counter_duplicates_batches']} batches, actor dropped {acc['actor_dropped']}, pending "
        f"{acc['actor_pending']}; exit codes {result['exit_codes']}"
    )
    print(f"results in {out}")
    if args.smoke:
        smoke.require(acc["in_buffer"] > 0, "nothing reached the learner's buffer")
        smoke.figures(
            "soak",
            {
                "memory": {
                    r["process"]: {k: r[k] for k in ("start_mib", "end_mib", "growth_pct")}
                    for r in result["memory"]
                },
                "accounting": {
                    k: acc[k] for k in ("produced", "on_wire", "in_buffer", "lost_raw", "unexplained")
                },
            },
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
