"""Chaos: one fault per run in the router topology, and where every transition went.

Each scenario is a fresh run: a `steady-router` as its own process, a learner and `--actors` actors
(Pendulum-v1 at `--hz`, a [16, 16] net) as Zenoh clients of it, and a bench-side Zenoh client that
counts the distinct transition batches crossing the router (`_faults.WireCount`). Once the wire has
carried `--fault-at` of the budget, one fault is applied; then the run goes on to its budget, the
learner stops the actors and exits, and the figures are read from the actors' summary files and the
learner's summary.json (`_accounting.account`):

  a  router SIGKILL, restarted on the same port after --router-down-s (5 s)
  b  router SIGSTOP for --freeze-s (30 s), then SIGCONT
  c  learner SIGKILL, restarted at once on the same run folder (it resumes from its checkpoint)
  d  actor a1 SIGKILL, restarted at once with the same actor id (and the same spool folder when
     steady-actor has a --spool...-dir flag)
  e  actor a1 SIGINT while the router is stopped (SIGSTOP); the router is thawed once a1 has exited
     (or after --freeze-s), and a1 is started again with the same id
  f  no fault (baseline)
  g  flood: --flood-count payloads of --flood-mib MiB (200 of 8 by default) on a1's transition key,
     as fast as the bench's own Zenoh client can put them; figures: how many the learner counted
     (`oversized`), the rest dropped by Zenoh's receive limit before Steady sees them, and the
     learner's RSS before and after
  h  sequence jump: one of a1's real batches published again with seq + 2**30 and oldest_held = that
     seq (same content, so the wire count is not inflated); figures: the learner's implausible_seq
     and lost counters (0 lost: the jump moves nothing)

Figures per scenario: produced (actor steps), seen on the wire, in the learner's buffer, received past
the budget, lost raw (produced - buffer - past budget) and unaccounted (lost raw minus the counters
that count transitions: actor dropped + pending, learner rejected transitions), and the counters
themselves (the learner's lost and duplicates count batches, so they are shown beside, not
subtracted). A killed actor writes no summary: its production is estimated from the wire (see
`_accounting`).

    .venv/bin/python bench/chaos.py                      # all eight, budget 12,000 (about 25 min)
    .venv/bin/python bench/chaos.py --scenarios b,f --short
    .venv/bin/python bench/chaos.py --smoke   # d and h, budget 600, 2 actors at 100 Hz: SMOKE figures
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import _smoke as smoke
from _accounting import account, table
from _common import (
    RESULTS,
    machine_line,
    stamp,
    write_json,
)
from _faults import RunShape, Topology, add_run_arguments, prepare_run

SCENARIOS = {
    "a": "router SIGKILL + restart",
    "b": "router SIGSTOP + SIGCONT",
    "c": "learner SIGKILL + restart",
    "d": "actor SIGKILL + restart",
    "e": "actor SIGINT during a router cut",
    "f": "no fault",
    "g": "flood of oversized payloads on an actor's key",
    "h": "one sequence jump of 2**30 in an actor's stream",
}
JUMP = 2**30


def _router_kill(topo: Topology, args: argparse.Namespace, events: list[str]) -> None:
    assert topo.router is not None
    topo.kill(topo.router)
    events.append("router killed")
    time.sleep(args.router_down_s)
    topo.start_router()
    events.append(f"router restarted after {args.router_down_s:.0f} s")


def _router_freeze(topo: Topology, args: argparse.Namespace, events: list[str]) -> None:
    assert topo.router is not None
    topo.signal(topo.router, signal.SIGSTOP)
    events.append("router stopped")
    time.sleep(args.freeze_s)
    topo.signal(topo.router, signal.SIGCONT)
    events.append(f"router continued after {args.freeze_s:.0f} s")


def _learner_kill(topo: Topology, args: argparse.Namespace, events: list[str]) -> None:
    assert topo.learner is not None
    topo.kill(topo.learner)
    events.append("learner killed")
    topo.start_learner(resume=True)
    events.append("learner restarted (resume)")


def _actor_kill(topo: Topology, args: argparse.Namespace, events: list[str]) -> None:
    topo.kill_actor(topo.latest_actor(1))
    events.append("a1 killed")
    topo.start_actor(1)
    events.append(f"a1 restarted (spool flag: {topo.spool_flag})")


def _actor_interrupt_in_cut(topo: Topology, args: argparse.Namespace, events: list[str]) -> None:
    assert topo.router is not None
    topo.signal(topo.router, signal.SIGSTOP)
    events.append("router stopped")
    time.sleep(2.0)
    actor = topo.latest_actor(1)
    actor.proc.interrupt()
    started = time.monotonic()
    try:
        actor.proc.popen.wait(timeout=args.freeze_s)
        events.append(
            f"a1 exited {time.monotonic() - started:.1f} s after SIGINT, rc {actor.proc.returncode}"
        )
    except Exception:
        events.append(f"a1 still running {args.freeze_s:.0f} s after SIGINT")
    topo.signal(topo.router, signal.SIGCONT)
    events.append("router continued")
    if actor.proc.returncode is None:
        topo.kill_actor(actor)
        events.append("a1 killed (it did not exit on SIGINT)")
    topo.start_actor(1)
    events.append("a1 restarted")


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _flood(topo: Topology, args: argparse.Namespace, events: list[str]) -> dict[str, Any]:
    import zenoh

    assert topo.wire is not None and topo.learner is not None
    pid = topo.learner.popen.pid
    before = _rss_mib(pid)
    publisher = topo.wire.session.declare_publisher(
        topo.wire.keys.transitions("a1"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    payload = bytes(int(args.flood_mib * 1024 * 1024))
    started = time.monotonic()
    for _ in range(args.flood_count):
        publisher.put(payload)
    took = time.monotonic() - started
    publisher.undeclare()
    time.sleep(2.0)
    after = _rss_mib(pid)
    events.append(
        f"flooded {args.flood_count} x {args.flood_mib:g} MiB on a1's key in {took:.1f} s; "
        f"learner RSS {before:.0f} -> {after:.0f} MiB"
    )
    return {"flood_sent": args.flood_count, "flood_rss_mib": [round(before), round(after)], "flood_s": took}


def _sequence_jump(topo: Topology, args: argparse.Namespace, events: list[str]) -> dict[str, Any]:
    from dataclasses import replace

    from steady_shared.protocol.codec import decode, encode
    from steady_shared.protocol.messages import TransitionBatch

    assert topo.wire is not None
    captured: list[bytes] = []
    key = topo.wire.keys.transitions("a1")
    subscriber = topo.wire.session.declare_subscriber(key, lambda s: captured.append(s.payload.to_bytes()))
    deadline = time.monotonic() + 30
    while not captured and time.monotonic() < deadline:
        time.sleep(0.05)
    subscriber.undeclare()
    if not captured:
        raise RuntimeError("no batch of a1 crossed the router in 30 s")
    real = decode(captured[0], expect=TransitionBatch)
    forged = replace(real, seq=real.seq + JUMP, oldest_held=real.seq + JUMP)
    topo.wire.session.put(key, encode(forged))
    events.append(f"a1's batch {real.seq} (incarnation {real.incarnation}) sent again as {forged.seq}")
    return {"jump_from_seq": real.seq}


FAULTS: dict[str, Callable[[Topology, argparse.Namespace, list[str]], dict[str, Any] | None] | None] = {
    "a": _router_kill,
    "b": _router_freeze,
    "c": _learner_kill,
    "d": _actor_kill,
    "e": _actor_interrupt_in_cut,
    "f": None,
    "g": _flood,
    "h": _sequence_jump,
}


def run_scenario(key: str, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    shape = RunShape(
        budget=args.budget,
        actors=args.actors,
        control_hz=args.hz,
        checkpoint_every_steps=args.checkpoint_every,
        lease_ms=args.lease_ms,
        nice=args.nice,
    )
    work = out / f"{key}-{stamp()}"
    topo = Topology(work, shape)
    events: list[str] = []
    started = time.monotonic()
    row: dict[str, Any] = {"scenario": f"{key}: {SCENARIOS[key]}", "work": str(work)}
    try:
        topo.start()
        assert topo.wire is not None
        fault = FAULTS[key]
        if fault is not None:
            at = int(args.fault_at * args.budget)
            if not topo.wire.wait_for(at, timeout_s=300, alive=topo.gone):
                raise RuntimeError(
                    f"the wire carried only {topo.wire.total()} of {at} transitions "
                    f"(exited: {topo.gone() or 'none'}); logs in {topo.logs}"
                )
            events.append(
                f"fault at {topo.wire.total()} transitions on the wire, {time.monotonic() - started:.1f} s"
            )
            row.update(fault(topo, args, events) or {})
        row["exit_codes"] = topo.finish(timeout_s=args.budget / (args.actors * args.hz) * 3 + 300)
        row.update(account(topo.incarnations(), topo.learner_summary(), topo.wire.by_actor()).as_dict())
        row["wire_undecodable"] = topo.wire.undecodable
        row["wire_samples"] = topo.wire.samples
        row["wire_renumbered"] = topo.wire.renumbered
        write_json(work / "wire.json", {"started": started, "samples": topo.wire.log})
        row["wire_by_actor"] = topo.wire.by_actor()
        row["wire_by_incarnation"] = topo.wire.by_incarnation()
        row["learner_actors"] = topo.learner_summary().get("actors", {})
        counters = row["learner_counters"] = topo.learner_summary().get("counters", {})
        if key == "g":
            counted = counters.get("transport/rejected/oversized", 0)
            row["notes"] = [
                f"flood: {row['flood_sent']} sent, {counted} counted oversized by the learner, "
                f"{row['flood_sent'] - counted} dropped by Zenoh's receive limit (max message + 64 KiB) "
                f"before Steady saw them; learner RSS {row['flood_rss_mib'][0]} -> "
                f"{row['flood_rss_mib'][1]} MiB"
            ]
        if key == "h":
            row["notes"] = [
                "sequence jump: implausible_seq "
                f"{counters.get('transport/rejected/implausible_seq', 0)}, lost "
                f"{counters.get('transport/lost', 0)}, duplicates {counters.get('transport/duplicates', 0)}"
            ]
        row["actor_summaries"] = {
            inc.actor_id + f"#{i}": inc.summary for i, inc in enumerate(topo.incarnations())
        }
    except Exception as error:
        row["error"] = f"{error}\n{traceback.format_exc()}"
        print(f"scenario {key} failed: {error}", file=sys.stderr, flush=True)
    finally:
        topo.stop_everything()
    row["events"] = events
    row["wall_s"] = time.monotonic() - started
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--scenarios", default=",".join(SCENARIOS), help="comma-separated, of " + ",".join(SCENARIOS)
    )
    parser.add_argument("--short", action="store_true", help="budget 3,000, router down 3 s, freeze 10 s")
    parser.add_argument("--budget", type=int, default=None, help="learner budget (default 12,000)")
    parser.add_argument("--actors", type=int, default=2)
    parser.add_argument("--hz", type=float, default=50.0, help="actor control rate")
    parser.add_argument("--fault-at", type=float, default=0.35, help="fraction of the budget on the wire")
    parser.add_argument("--router-down-s", type=float, default=None, help="default 5 (short: 3)")
    parser.add_argument("--freeze-s", type=float, default=None, help="default 30 (short: 10)")
    parser.add_argument("--checkpoint-every", type=int, default=None, help="learner checkpoint interval")
    parser.add_argument("--lease-ms", type=int, default=None, help="Zenoh link lease (default Zenoh's)")
    parser.add_argument("--flood-count", type=int, default=200, help="scenario g: payloads to send")
    parser.add_argument("--flood-mib", type=float, default=8.0, help="scenario g: size of each payload")
    add_run_arguments(parser, out_default="chaos-STAMP")
    smoke.add_flag(parser)
    args = parser.parse_args(argv)
    if args.smoke:
        smoke.banner("chaos")
        args.scenarios, args.budget, args.actors, args.hz, args.checkpoint_every = "d,h", 600, 2, 100.0, 200
        args.out = args.out or smoke.out("chaos")
    prepare_run(args)
    keys = [k.strip() for k in args.scenarios.split(",") if k.strip()]
    unknown = [k for k in keys if k not in SCENARIOS]
    if unknown:
        parser.error(f"unknown scenario(s) {', '.join(unknown)}; choose from {', '.join(SCENARIOS)}")
    args.budget = args.budget or (3000 if args.short else 12000)
    args.router_down_s = (
        args.router_down_s if args.router_down_s is not None else (3.0 if args.short else 5.0)
    )
    args.freeze_s = args.freeze_s if args.freeze_s is not None else (10.0 if args.short else 30.0)
    args.checkpoint_every = args.checkpoint_every or max(100, args.budget // 6)
    out = args.out or RESULTS / f"chaos-{stamp()}"
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"machine": machine_line(), "args": vars(args), "rows": []}
    for key in keys:
        print(f"scenario {key}: {SCENARIOS[key]} ...", flush=True)
        row = run_scenario(key, args, out)
        results["rows"].append(row)
        write_json(out / "chaos.json", results)
        print(
            f"  {row.get('events')} lost raw {row.get('lost_raw')}, unaccounted {row.get('unexplained')}",
            flush=True,
        )
    print(machine_line())
    print(table([r for r in results["rows"] if "error" not in r]))
    for row in results["rows"]:
        for note in row.get("notes", []):
            print(f"note ({row['scenario']}): {note}")
        if "error" in row:
            print(f"error ({row['scenario']}): {row['error'].splitlines()[0]}")
    (out / "table.md").write_text(table([r for r in results["rows"] if "error" not in r]) + "\n")
    print(f"results in {out}")
    if args.smoke:
        smoke.require(not any("error" in r for r in results["rows"]), "a scenario failed")
        smoke.figures(
            "chaos",
            {
                r["scenario"]: {
                    k: r.get(k)
                    for k in ("produced", "on_wire", "in_buffer", "lost_raw", "unexplained", "wall_s")
                }
                for r in results["rows"]
            },
        )
    return 1 if any("error" in r for r in results["rows"]) else 0


if __name__ == "__main__":
    raise SystemExit(main())
