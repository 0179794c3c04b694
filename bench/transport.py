"""Transport: transitions/s from actor processes into a real learner; weights publish-to-installed latency.

Part 1, throughput. A real `steady-learner` (HalfCheetah-sized spaces announced by the senders:
observation 26, action 6; buffer `--buffer-size`, a budget it never reaches, `learning_starts` above
the budget so it only ingests) receives from `--senders` bench-only sender processes. Each sender is
what an actor's network side does, minus the control loop: the same hello (a Zenoh get on
`Keys.hello()` with an `ActorHello`, waiting for the learner's liveliness token first), the same
publisher (`Keys.transitions(actor)`, `CongestionControl.BLOCK`), and for every batch a fresh
`TransitionBatch` of `--batch-size` (64, the actor's default) encoded with
`steady_shared.protocol.codec.encode` and put, as fast as the put returns. It speaks the delivery
protocol an actor does (incarnation 1, a resend window of 1,024 batches, `oldest_held` in every batch),
so the learner journals, sequences and acknowledges every batch, and it subscribes to its
acknowledgements (it resends nothing: on loopback nothing is lost). Figures:
  - sent: transitions put / time from the first to the last put, per sender and summed;
  - received: slope of the learner's `transport/transitions` counter, read from its 1 Hz
    LearnerStatus messages between 10 % and 90 % of the total; and end to end, total / (time the
    status first shows everything arrived - first put), which overstates the time by up to 1 s;
  - the learner's final summary.json counters: transitions, lost, duplicates, rejected; the
    acknowledgements the senders received and how many were acknowledged to their last batch;
  - the slowest single put and how many took over 1 s, and how many times Zenoh logged "Closing
    transport!" in a sender: a BLOCK put that finds no room for `wait_before_close` (5 s by default)
    tears the link down and whatever was in flight on it is lost (docs/benchmarks.md, transport).

Part 2, weights latency. One process publishes `--publishes` PolicyWeights of a [400, 300] SAC
actor through the learner's own `WeightsPublisher` (export_actor + encode + put on `Keys.weights()`,
BLOCK), `--interval-s` apart; another runs the actor's real `ActorLink` (its subscriber, receiver
thread, decode and `SACActorPolicy.from_arrays`) and polls `take_weights()` every 100 us. Both stamp
`time.perf_counter()` (CLOCK_MONOTONIC, shared by processes on Linux): latency = installed - start
of `publish()` (learner-side export and encode included) and installed - return of `publish()`.

    .venv/bin/python bench/transport.py --senders 1,2 --batches 100000 --publishes 300
    .venv/bin/python bench/transport.py --smoke   # 1 sender x 200 batches, 5 publishes: SMOKE figures
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
import zlib
from pathlib import Path
from typing import Any

import _smoke as smoke
import numpy as np
from _common import (
    RESULTS,
    RunWatcher,
    append_csv,
    endpoint,
    free_port,
    learner_argv,
    machine_line,
    read_json,
    spawn,
    stamp,
    write_json,
)

SCRIPT = Path(__file__).resolve()
CLOSED = "Closing transport!"
"""What Zenoh logs (at error level) when a BLOCK put found no room for `wait_before_close` (5 s by
default) and it tears the link down; everything in flight on that link is then lost."""
OBS_DIM, ACT_DIM = 26, 6
INCARNATION, RESEND_WINDOW = 1, 1024
"""Each sender speaks the actor's delivery protocol (version 3 on): an incarnation, the oldest batch it
holds for resending, and acknowledgements back from the learner, which it counts."""


def _hello(run_id: str, actor_id: str) -> Any:
    from steady_shared.protocol.messages import ActorHello, BoxSpace

    return ActorHello(
        run_id=run_id,
        actor_id=actor_id,
        observation_space=BoxSpace.of(np.full(OBS_DIM, -np.inf), np.full(OBS_DIM, np.inf)),
        action_space=BoxSpace.of(-np.ones(ACT_DIM), np.ones(ACT_DIM)),
        control_hz=0.0,
        exploration="auto",  # whatever the run explores with
        sde_sample_freq=0,
        seed=0,
        incarnation=INCARNATION,
        resend_window=RESEND_WINDOW,
    )


# -- workers ---------------------------------------------------------------------------------------
def worker_sender(args: argparse.Namespace) -> None:
    """Say hello like ActorLink, then put `--batches` encoded TransitionBatch messages back to back."""
    import threading

    import zenoh
    from steady_shared.protocol.codec import decode, encode
    from steady_shared.protocol.keys import Keys
    from steady_shared.protocol.messages import BatchAck, HelloReply, TransitionBatch
    from steady_shared.zenoh.session import ZenohSettings, open_session

    zenoh.init_log_from_env_or("error")  # Zenoh's own "Closing transport!" lands in this log
    keys = Keys(args.run_id)
    session = open_session(ZenohSettings(connect=(endpoint(args.port),), listen=("tcp/127.0.0.1:0",)))
    alive = threading.Event()
    alive_sub = session.liveliness().declare_subscriber(
        keys.learner_alive(),
        lambda s: alive.set() if s.kind == zenoh.SampleKind.PUT else alive.clear(),
        history=True,
    )
    publisher = session.declare_publisher(
        keys.transitions(args.actor_id), congestion_control=zenoh.CongestionControl.BLOCK
    )
    acks = {"count": 0, "next_seq": 0}

    def on_ack(sample: Any) -> None:
        ack = decode(sample.payload.to_bytes(), expect=BatchAck)
        acks["count"] += 1
        acks["next_seq"] = max(acks["next_seq"], ack.next_seq)

    ack_sub = session.declare_subscriber(keys.ack(args.actor_id), on_ack)
    hello = _hello(args.run_id, args.actor_id)
    if not alive.wait(60):
        raise SystemExit("learner not alive after 60 s")
    accepted = False
    deadline = time.monotonic() + 60
    while not accepted and time.monotonic() < deadline:
        for reply in session.get(keys.hello(), payload=encode(hello), timeout=2.0):
            if reply.ok is not None:
                answer = decode(reply.ok.payload.to_bytes(), expect=HelloReply)
                accepted = answer.accepted and answer.actor_id == args.actor_id
    if not accepted:
        raise SystemExit("hello not accepted")
    if args.start_at > 0:
        while time.perf_counter() < args.start_at:
            time.sleep(0.001)
    rng = np.random.default_rng(zlib.crc32(args.actor_id.encode()))
    n = args.batch_size
    obs = rng.standard_normal((n, OBS_DIM)).astype(np.float32)
    nxt = rng.standard_normal((n, OBS_DIM)).astype(np.float32)
    act = rng.uniform(-1, 1, (n, ACT_DIM)).astype(np.float32)
    rew = rng.standard_normal(n).astype(np.float32)
    term = np.zeros(n, dtype=bool)
    trunc = np.zeros(n, dtype=bool)
    first = time.perf_counter()
    slowest, slowest_seq, slow_puts = 0.0, -1, 0
    for seq in range(args.batches):
        batch = TransitionBatch(
            run_id=args.run_id,
            actor_id=args.actor_id,
            seq=seq,
            policy_version=-1,
            observations=obs,
            actions=act,
            rewards=rew,
            next_observations=nxt,
            terminated=term,
            truncated=trunc,
            incarnation=INCARNATION,
            oldest_held=max(0, seq - RESEND_WINDOW + 1),
        )
        payload = encode(batch)
        put_at = time.perf_counter()
        publisher.put(payload)
        took = time.perf_counter() - put_at
        slow_puts += took > 1.0
        if took > slowest:
            slowest, slowest_seq = took, seq
    last = time.perf_counter()
    result = {
        "first_put": first,
        "last_put": last,
        "batches": args.batches,
        "transitions": args.batches * n,
        "slowest_put_s": slowest,
        "slowest_put_seq": slowest_seq,
        "puts_over_1s": slow_puts,
    }
    print(json.dumps(result), flush=True)
    # A put that returned is only queued: closing the session now would throw away what is still in
    # Zenoh's queue and the socket buffers (287 batches once, under load, counted nowhere). The parent
    # says when the learner has everything (or it gave up waiting).
    deadline = time.monotonic() + 120
    while args.release_file and not Path(args.release_file).exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    # the last line, read by the parent: the acknowledgements are all in once the learner has all
    print(json.dumps(result | {"acks": acks["count"], "acked_next_seq": acks["next_seq"]}), flush=True)
    ack_sub.undeclare()
    publisher.undeclare()
    alive_sub.undeclare()
    session.close()


def worker_receiver(args: argparse.Namespace) -> None:
    """Run the actor's ActorLink and record when each weights version is decoded and built."""
    from steady_actor.transport.link import ActorLink
    from steady_shared.zenoh.session import ZenohSettings, open_session

    session = open_session(ZenohSettings(listen=(endpoint(args.port),)))
    link = ActorLink(
        session,
        _hello(args.run_id, "receiver"),
        queue_capacity=16,
        action_low=-np.ones(ACT_DIM, dtype=np.float32),
        action_high=np.ones(ACT_DIM, dtype=np.float32),
    )
    link.start()
    installed: dict[int, float] = {}
    deadline = time.monotonic() + args.timeout_s
    Path(args.ready_file).write_text("ready")
    while time.monotonic() < deadline:
        ready = link.take_weights()
        if ready is not None:
            installed[ready[1].version] = time.perf_counter()
            if ready[1].version >= args.last_version:
                break
        time.sleep(0.0001)
    link.close(flush_timeout_s=0.1)
    session.close()
    Path(args.result_file).write_text(json.dumps({"installed": installed, "rejected": link.rejected_weights}))


def worker_publisher(args: argparse.Namespace) -> None:
    """Publish PolicyWeights of a [400, 300] SAC actor with the learner's WeightsPublisher."""
    import torch
    import zenoh
    from _zoo import spaces_env
    from stable_baselines3 import SAC
    from steady_learner.publish import WeightsPublisher
    from steady_learner.sac.export import export_actor
    from steady_shared.protocol.keys import Keys
    from steady_shared.zenoh.session import ZenohSettings, open_session

    torch.set_num_threads(1)
    model = SAC(
        "MlpPolicy",
        spaces_env(OBS_DIM, ACT_DIM),
        use_sde=True,
        buffer_size=1,
        device="cpu",
        policy_kwargs={"log_std_init": -3, "net_arch": [400, 300]},
    )
    session = open_session(ZenohSettings(connect=(endpoint(args.port),), listen=("tcp/127.0.0.1:0",)))
    keys = Keys(args.run_id)
    pub = session.declare_publisher(keys.weights(), congestion_control=zenoh.CongestionControl.BLOCK)
    publisher = WeightsPublisher(args.run_id, pub)
    time.sleep(2.0)  # let the subscription reach this session
    times: dict[int, tuple[float, float]] = {}
    sizes = []
    for _ in range(args.warmup + args.publishes):
        started = time.perf_counter()
        arrays, config = export_actor(model)  # what the learner's SAC export() does before publish()
        version = publisher.publish(arrays, config.to_dict(), num_timesteps=0, n_updates=0)
        times[version] = (started, time.perf_counter())
        assert publisher.latest is not None
        sizes.append(len(publisher.latest))
        time.sleep(args.interval_s)
    time.sleep(1.0)
    pub.undeclare()
    session.close()
    parts = _publish_parts(model, args.run_id)
    print(json.dumps({"times": times, "bytes": sizes[-1], "warmup": args.warmup, "parts_ms": parts}))


def _publish_parts(model: Any, run_id: str, rounds: int = 100) -> dict[str, float]:
    """Median ms of the two steps of `publish()` before its put, timed apart in the same process."""
    from steady_learner.sac.export import export_actor
    from steady_shared.protocol.codec import encode
    from steady_shared.protocol.messages import PolicyWeights

    export, pack = [], []
    for version in range(rounds):
        t0 = time.perf_counter()
        arrays, config = export_actor(model)
        t1 = time.perf_counter()
        encode(
            PolicyWeights(
                run_id=run_id,
                version=version,
                num_timesteps=0,
                n_updates=0,
                arrays=arrays,
                config=config.to_dict(),
            )
        )
        t2 = time.perf_counter()
        export.append(t1 - t0)
        pack.append(t2 - t1)
    return {"export_actor": float(np.median(export) * 1000), "encode": float(np.median(pack) * 1000)}


def _has_result(proc: Any) -> bool:
    try:
        return any(line.startswith("{") for line in proc.log_path.read_text().splitlines())
    except OSError:
        return False


def _worker_json(proc_log: Path) -> dict[str, Any]:
    for line in reversed(proc_log.read_text().splitlines()):
        if line.startswith("{"):
            return dict(json.loads(line))
    raise RuntimeError(f"no result in {proc_log}:\n{proc_log.read_text()[-2000:]}")


# -- part 1 ----------------------------------------------------------------------------------------
def _crossing(trace: list[tuple[float, int]], level: float) -> float | None:
    """Time the counter trace first reaches `level`, linearly interpolated between status messages."""
    for (t0, n0), (t1, n1) in itertools.pairwise(trace):
        if n0 < level <= n1:
            return t0 + (t1 - t0) * (level - n0) / (n1 - n0)
    return None


def throughput(args: argparse.Namespace, senders: int, out: Path) -> dict[str, Any]:
    run_id = f"transport-{senders}-{int(time.time())}"
    run_dir = out / run_id
    port = free_port()
    learner = spawn(
        "learner",
        learner_argv(
            run_id,
            run_dir,
            port,
            params={
                "buffer_size": args.buffer_size,
                "n_timesteps": 10**10,
                "learning_starts": 10**10,
            },
            extra=["--checkpoint-every-steps", str(10**12), "--log-every-s", "1"],
        ),
        run_dir / "processes",
        nice=args.nice,
    )
    watcher = RunWatcher(run_id, port)
    start_at = time.perf_counter() + args.start_delay_s  # all senders start together, after their hello
    release = run_dir / "senders.release"
    procs = [
        spawn(
            f"sender-{i}",
            [
                str(SCRIPT),
                "--worker",
                "sender",
                "--run-id",
                run_id,
                "--actor-id",
                f"sender-{i}",
                "--port",
                str(port),
                "--batches",
                str(args.batches),
                "--batch-size",
                str(args.batch_size),
                "--start-at",
                str(start_at),
                "--release-file",
                str(release),
            ],
            run_dir / "processes",
            nice=args.nice,
        )
        for i in range(senders)
    ]
    expected = senders * args.batches * args.batch_size
    try:
        deadline = time.monotonic() + 600
        while not all(_has_result(p) for p in procs) and time.monotonic() < deadline:
            failed = [p for p in procs if p.returncode not in (None, 0)]
            if failed:
                raise RuntimeError(f"{failed[0].name} failed:\n{failed[0].tail()}")
            time.sleep(0.2)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            status = watcher.latest()
            if status is not None and status.counters.get("transport/transitions", 0) >= expected:
                break
            time.sleep(0.2)
        time.sleep(1.5)
    finally:
        release.touch()
        for proc in procs:
            proc.wait(60)
        learner.stop(180)
        watcher.close()
    sent = [_worker_json(p.log_path) for p in procs]
    summary = read_json(run_dir / "summary.json")
    counters = summary["counters"]
    trace = [(t, s.counters.get("transport/transitions", 0)) for t, s in watcher.status]
    first_put = min(s["first_put"] for s in sent)
    last_put = max(s["last_put"] for s in sent)
    total_sent = sum(s["transitions"] for s in sent)
    t10, t90 = _crossing(trace, 0.1 * expected), _crossing(trace, 0.9 * expected)
    all_in = next((t for t, n in trace if n >= expected), None)
    result = {
        "senders": senders,
        "batch_size": args.batch_size,
        "sent_transitions": total_sent,
        "send_rate": total_sent / (last_put - first_put),
        "per_sender_send_rate": [s["transitions"] / (s["last_put"] - s["first_put"]) for s in sent],
        "received_rate_10_90": 0.8 * expected / (t90 - t10) if t10 and t90 and t90 > t10 else None,
        "received_rate_end_to_end": expected / (all_in - first_put) if all_in else None,
        "learner_transitions": counters.get("transport/transitions", 0),
        "lost": counters.get("transport/lost", 0),
        "duplicates": counters.get("transport/duplicates", 0),
        "rejected": counters.get("transport/rejected", 0),
        "learner_num_timesteps": summary["num_timesteps"],
        "slowest_put_s": max(s["slowest_put_s"] for s in sent),
        "puts_over_1s": sum(s["puts_over_1s"] for s in sent),
        "transport_closed": sum(p.log_path.read_text(errors="replace").count(CLOSED) for p in procs),
        "acks": sum(s["acks"] for s in sent),
        "fully_acked_senders": sum(s["acked_next_seq"] == args.batches for s in sent),
    }
    print(
        f"{senders} sender(s) x {args.batches} batches of {args.batch_size}: sent {total_sent} at "
        f"{result['send_rate']:,.0f}/s; learner counted {result['learner_transitions']} "
        f"(lost {result['lost']}, duplicates {result['duplicates']}, rejected {result['rejected']}); "
        f"received {result['received_rate_10_90'] or float('nan'):,.0f}/s (10-90 % slope), "
        f"{result['received_rate_end_to_end'] or float('nan'):,.0f}/s end to end; slowest put "
        f"{result['slowest_put_s']:.2f} s, puts over 1 s {result['puts_over_1s']}, transports closed by "
        f"Zenoh {result['transport_closed']}; {result['acks']} acknowledgements, "
        f"{result['fully_acked_senders']} of {senders} sender(s) acknowledged to the last batch",
        flush=True,
    )
    return result


# -- part 2 ----------------------------------------------------------------------------------------
def weights_latency(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    run_id = f"weights-{int(time.time())}"
    work = out / run_id
    work.mkdir(parents=True, exist_ok=True)
    port = free_port()
    last_version = args.warmup + args.publishes - 1
    ready_file, result_file = work / "receiver.ready", work / "receiver.json"
    receiver = spawn(
        "receiver",
        [
            str(SCRIPT),
            "--worker",
            "receiver",
            "--run-id",
            run_id,
            "--port",
            str(port),
            "--last-version",
            str(last_version),
            "--timeout-s",
            str(60 + args.publishes * (args.interval_s + 0.1)),
            "--ready-file",
            str(ready_file),
            "--result-file",
            str(result_file),
        ],
        work,
        nice=args.nice,
    )
    deadline = time.monotonic() + 60
    while not ready_file.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    publisher = spawn(
        "publisher",
        [
            str(SCRIPT),
            "--worker",
            "publisher",
            "--run-id",
            run_id,
            "--port",
            str(port),
            "--publishes",
            str(args.publishes),
            "--warmup",
            str(args.warmup),
            "--interval-s",
            str(args.interval_s),
        ],
        work,
        nice=args.nice,
    )
    if publisher.wait(600) != 0:
        raise RuntimeError(f"publisher failed:\n{publisher.tail()}")
    receiver.wait(120)
    pub = _worker_json(publisher.log_path)
    installed = {int(k): v for k, v in json.loads(result_file.read_text())["installed"].items()}
    timed = [v for v in range(args.warmup, last_version + 1)]
    from_start = [installed[v] - pub["times"][str(v)][0] for v in timed if v in installed]
    from_put = [installed[v] - pub["times"][str(v)][1] for v in timed if v in installed]
    publish_cost = [pub["times"][str(v)][1] - pub["times"][str(v)][0] for v in timed]

    def pct(xs: list[float], q: float) -> float:
        return float(np.percentile(xs, q) * 1000) if xs else float("nan")

    result = {
        "publishes": args.publishes,
        "message_bytes": pub["bytes"],
        "installed": len(from_start),
        "missed": len(timed) - len(from_start),
        "latency_from_publish_start_ms": {
            "p50": pct(from_start, 50),
            "p99": pct(from_start, 99),
            "max": pct(from_start, 100),
        },
        "latency_from_put_return_ms": {
            "p50": pct(from_put, 50),
            "p99": pct(from_put, 99),
            "max": pct(from_put, 100),
        },
        "publish_call_ms": {"p50": pct(publish_cost, 50), "p99": pct(publish_cost, 99)},
        "publish_parts_ms_p50": pub.get("parts_ms", {}),
    }
    print(
        f"weights [400, 300] ({pub['bytes']:,} bytes) x {args.publishes}: installed {len(from_start)}, "
        f"missed {result['missed']}; publish() start -> installed p50 "
        f"{result['latency_from_publish_start_ms']['p50']:.2f} ms, p99 "
        f"{result['latency_from_publish_start_ms']['p99']:.2f} ms; put returned -> installed p50 "
        f"{result['latency_from_put_return_ms']['p50']:.2f} ms, p99 "
        f"{result['latency_from_put_return_ms']['p99']:.2f} ms; publish() itself p50 "
        f"{result['publish_call_ms']['p50']:.2f} ms (of which export_actor "
        f"{result['publish_parts_ms_p50'].get('export_actor', float('nan')):.2f} ms, encode "
        f"{result['publish_parts_ms_p50'].get('encode', float('nan')):.2f} ms, timed apart)",
        flush=True,
    )
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--senders", default="1,2", help="comma-separated sender-process counts to run")
    parser.add_argument("--batches", type=int, default=20000, help="batches per sender")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--buffer-size", type=int, default=1_000_000)
    parser.add_argument("--publishes", type=int, default=300, help="timed weights publishes (0: skip)")
    parser.add_argument("--warmup", type=int, default=10, help="untimed publishes first")
    parser.add_argument("--interval-s", type=float, default=0.05, help="pause between publishes")
    parser.add_argument("--nice", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None, help="default bench/results/transport-STAMP")
    smoke.add_flag(parser)
    parser.add_argument("--worker", choices=("sender", "receiver", "publisher"), help=argparse.SUPPRESS)
    parser.add_argument("--run-id", help=argparse.SUPPRESS)
    parser.add_argument("--actor-id", help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--start-at", type=float, default=0.0, help=argparse.SUPPRESS)
    parser.add_argument("--last-version", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--timeout-s", type=float, default=120.0, help=argparse.SUPPRESS)
    parser.add_argument("--ready-file", help=argparse.SUPPRESS)
    parser.add_argument("--release-file", help=argparse.SUPPRESS)
    parser.add_argument("--result-file", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.start_delay_s = 8.0
    if args.smoke:
        smoke.banner("transport")
        args.senders, args.batches, args.buffer_size = "1", 200, 20_000
        args.publishes, args.warmup, args.interval_s, args.start_delay_s = 5, 2, 0.02, 1.0
    if args.worker:
        {"sender": worker_sender, "receiver": worker_receiver, "publisher": worker_publisher}[args.worker](
            args
        )
        return
    out = args.out or (smoke.out("transport") if args.smoke else RESULTS / f"transport-{stamp()}")
    out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine_line()}", flush=True)
    results: dict[str, Any] = {"machine": machine_line(), "throughput": [], "weights": None}
    for count in [int(s) for s in args.senders.split(",") if s.strip()]:
        row = throughput(args, count, out)
        results["throughput"].append(row)
        append_csv(out / "throughput.csv", {k: v for k, v in row.items() if not isinstance(v, list)})
        write_json(out / "transport.json", results)
    if args.publishes:
        results["weights"] = weights_latency(args, out)
        write_json(out / "transport.json", results)
    rates = [r["received_rate_10_90"] for r in results["throughput"] if r["received_rate_10_90"]]
    if rates:
        lost = sum(r["lost"] + r["duplicates"] for r in results["throughput"])
        print(f"best received rate {max(rates):,.0f} transitions/s (aim >= 50,000), lost+duplicates {lost}")
    if args.smoke:
        weights = results["weights"]
        for row in results["throughput"]:
            smoke.require(row["learner_transitions"] == row["sent_transitions"], f"learner counted {row}")
        smoke.require(weights["installed"] > 0, "no weights version installed on the receiving side")
        smoke.figures(
            "transport",
            {
                "throughput": [
                    {
                        k: row[k]
                        for k in ("senders", "sent_transitions", "send_rate", "learner_transitions", "lost")
                    }
                    for row in results["throughput"]
                ],
                "weights_installed": weights["installed"],
                "weights_missed": weights["missed"],
                "weights_latency_from_publish_start_ms": weights["latency_from_publish_start_ms"],
            },
        )
    print(f"results in {out}")


if __name__ == "__main__":
    main()
