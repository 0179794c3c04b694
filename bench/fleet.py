"""Fleet: what each robot costs as a run grows to 1, 4, 16 and 64 of them, through one router and two.

A real `steady-learner` (SAC, Pendulum's spaces announced by the robots, `learning_starts` above the
budget: it only takes in, journals, acknowledges and answers) and N robots, each with its own Zenoh
session and the actor's real `ActorLink` (hello on its own key, the spooler and sender threads,
acknowledgements, resends, the weights subscription and policy build, the command subscription),
hosted `--robots-per-host` to a process (a robot is its session and threads, not a process: 64
interpreters do not fit 2 cores next to a learner). A robot sends what the actor's control loop
would: at `--hz` (50) one transition per tick, cut into batches as the actor cuts them (its first
transition `--flush-s` old, the actor's 50 ms by default: 3 per batch at 50 Hz); free-running
(`--hz 0`), batches of 64 as fast as the link takes them.

Topologies (`--topologies`): `one`: a `steady-router` on loopback, learner and robots its clients;
`two`: two routers meshed as across machines (the robots' `steady-router --connect`s to the
learner's), the learner on one, every robot on the other.

Figures per (topology, N), over `--seconds` of steady state after every robot joined:
  - intake: the slope of the learner's `transport/transitions` (its 1 Hz status), against N x hz;
  - learner CPU per robot: the learner process's user + system CPU seconds over the window / N / s;
  - learner memory: its resident set once every robot joined, and the growth per robot across N;
  - weights fan-out: `--publishes` PolicyWeights of a [256, 256] SAC actor (270 KB) put by the bench
    on the run's weights key, `--interval-s` apart; latency = the last robot's policy built (the
    link's receiver thread, `ActorLink._store_weights`) - the put, p50 / p99 over the publishes;
  - e-stop path: `--commands` stamped pause commands (then resume) on the run's command key, put as
    the api puts them (`steady_shared.zenoh.qos`), the path an e-stop takes (one subscriber, one
    decode, one freshness check); latency = the last robot's
    `paused` set - the put, p50 / p99; then one real estop, and how long until every robot had it.
All robots run on this machine and stamp `time.perf_counter()` (CLOCK_MONOTONIC, shared by
processes on Linux), so latencies are one clock's differences.

    .venv/bin/python bench/fleet.py --robots 1,4,16,64 --topologies one,two
    .venv/bin/python bench/fleet.py --smoke   # 2 robots, one router, a few seconds: SMOKE figures
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path
from typing import Any

import _smoke as smoke
import numpy as np
from _common import (
    RESULTS,
    RunWatcher,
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
OBS_DIM, ACT_DIM = 3, 1
NET = (256, 256)
FLUSH_S = 0.05
"""The actor's default flush interval (`--flush-interval-s`): a batch is cut once its first transition
is this old."""


def _settings(args: argparse.Namespace) -> Any:
    from steady_shared.zenoh.session import ZenohSettings

    return ZenohSettings(mode="client", connect=(endpoint(args.port),))


def _pendulum_hello(run_id: str, actor_id: str, hz: float) -> Any:
    from steady_shared.protocol.messages import SCHEMA_VERSION, ActorHello, BoxSpace

    return ActorHello(
        run_id=run_id,
        actor_id=actor_id,
        observation_space=BoxSpace.of([-1.0, -1.0, -8.0], [1.0, 1.0, 8.0]),
        action_space=BoxSpace.of([-2.0], [2.0]),
        control_hz=hz,
        exploration="auto",
        sde_sample_freq=0,
        seed=0,
        protocol=SCHEMA_VERSION,
    )


# -- a host of robots ------------------------------------------------------------------------------
def worker_robots(args: argparse.Namespace) -> None:
    """`--robots` robots, each with its own session and ActorLink; writes what each saw to --result-file."""
    import numpy as np
    from steady_actor.transport.link import ActorLink
    from steady_shared.protocol.messages import TransitionBatch
    from steady_shared.zenoh.session import open_session

    class TimedLink(ActorLink):
        """ActorLink that stamps when each weights version is built and each command is obeyed."""

        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            self.built: dict[int, float] = {}
            self.commands: list[tuple[str, float, float]] = []  # (command, sent_at unix, perf_counter)

        def _store_weights(self, payload: bytes) -> None:
            before = self._newest_version
            super()._store_weights(payload)
            if self._newest_version > before:
                self.built[self._newest_version] = time.perf_counter()

        def _on_command(self, sample: Any) -> None:
            super()._on_command(sample)
            now = time.perf_counter()
            from steady_shared.protocol.codec import decode
            from steady_shared.protocol.messages import Command

            command = decode(sample.payload.to_bytes(), expect=Command)
            self.commands.append((command.command, command.issuer_seq, now))

    stop = threading.Event()
    robots = []
    for i in range(args.robots):
        actor_id = f"{args.actor_id}-{i}"
        session = open_session(_settings(args))
        link = TimedLink(
            session,
            _pendulum_hello(args.run_id, actor_id, args.hz),
            queue_capacity=1024,
            action_low=np.full(ACT_DIM, -2.0, np.float32),
            action_high=np.full(ACT_DIM, 2.0, np.float32),
        )
        link.handshake(120.0, stop)
        link.start()
        robots.append((actor_id, session, link))
    Path(args.ready_file).write_text(str(len(robots)))

    def drive(index: int, link: Any, actor_id: str) -> None:
        rng = np.random.default_rng(index)
        per_batch = 64 if args.hz <= 0 else min(64, max(1, int(np.ceil(args.flush_s * args.hz)) + 1))
        obs = rng.uniform(-1, 1, (per_batch, OBS_DIM)).astype(np.float32)
        act = rng.uniform(-2, 2, (per_batch, ACT_DIM)).astype(np.float32)
        rew = rng.uniform(-16, 0, per_batch).astype(np.float32)
        flags = np.zeros(per_batch, bool)
        period = per_batch / args.hz if args.hz > 0 else 0.0
        next_at = time.perf_counter() + rng.uniform(0, period or 0.01)  # robots not in lockstep
        while not stop.is_set():
            if period:
                wait = next_at - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                next_at += period
            elif len(link.handoff) + len(link.spool) >= 256:  # free-running: no faster than it delivers
                time.sleep(0.001)
                continue
            link.send(
                TransitionBatch(
                    run_id=args.run_id,
                    actor_id=actor_id,
                    seq=0,  # the spooler numbers what it holds
                    policy_version=-1,
                    observations=obs,
                    actions=act,
                    rewards=rew,
                    next_observations=obs,
                    terminated=flags,
                    truncated=flags,
                )
            )

    threads = [
        threading.Thread(target=drive, args=(i, link, actor_id), daemon=True)
        for i, (actor_id, _, link) in enumerate(robots)
    ]
    for thread in threads:
        thread.start()
    deadline = time.monotonic() + args.timeout_s
    while not Path(args.release_file).exists() and time.monotonic() < deadline:
        if all(link.estop.is_set() for _, _, link in robots):
            break
        time.sleep(0.01)
    stop.set()
    for thread in threads:
        thread.join(5)
    result = {
        actor_id: {
            "built": {str(v): t for v, t in link.built.items()},
            "commands": link.commands,
            "estop_at": link.estop_at,
            "stats": {k: v for k, v in link.stats().items() if isinstance(v, int | float)},
        }
        for actor_id, _, link in robots
    }
    Path(args.result_file).write_text(json.dumps(result))
    for _, session, link in robots:
        link.close(flush_timeout_s=1.0)
        session.close()


# -- the parent ------------------------------------------------------------------------------------
def _weights(run_id: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    from steady_shared.policies.sac_actor import PolicyConfig

    rng = np.random.default_rng(0)
    arrays: dict[str, np.ndarray] = {}
    fan_in = OBS_DIM
    for i, width in enumerate(NET):
        arrays[f"latent.{i}.weight"] = (rng.standard_normal((width, fan_in)) / np.sqrt(fan_in)).astype(
            np.float32
        )
        arrays[f"latent.{i}.bias"] = np.zeros(width, np.float32)
        fan_in = width
    arrays["mu.weight"] = (rng.standard_normal((ACT_DIM, fan_in)) / np.sqrt(fan_in)).astype(np.float32)
    arrays["mu.bias"] = np.zeros(ACT_DIM, np.float32)
    arrays["log_std"] = np.full((fan_in, ACT_DIM), -2.0, np.float32)
    config = PolicyConfig(activation="relu", clip_mean=2.0, use_expln=False, full_std=True, net_arch=NET)
    return arrays, config.to_dict()


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / 100.0  # utime + stime, in clock ticks of 1/100 s


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def run_one(args: argparse.Namespace, topology: str, robots: int, out: Path) -> dict[str, Any]:
    import zenoh
    from steady_learner.publish import WeightsPublisher
    from steady_shared.protocol.codec import encode
    from steady_shared.protocol.freshness import CommandIssuer
    from steady_shared.protocol.keys import Keys
    from steady_shared.protocol.messages import Command
    from steady_shared.zenoh.qos import command_qos
    from steady_shared.zenoh.session import ZenohSettings

    run_id = f"fleet-{topology}-{robots}-{int(time.time())}"
    work = out / run_id
    logs = work / "processes"
    learner_port, robot_port = free_port(), free_port()
    router = ["-m", "steady_shared.zenoh.router", "--listen"]
    procs = [spawn("router-learner", [*router, endpoint(learner_port)], logs)]
    if topology == "two":  # the robots' router connects to the learner's, as across machines
        procs.append(
            spawn("router-robots", [*router, endpoint(robot_port), "--connect", endpoint(learner_port)], logs)
        )
    else:
        robot_port = learner_port
    learner_listen = free_port()
    argv = learner_argv(
        run_id,
        work / "run",
        learner_listen,
        params={"buffer_size": 100_000, "n_timesteps": 10**10, "learning_starts": 10**10},
        extra=["--zenoh-mode", "client", "--zenoh-connect", endpoint(learner_port), "--log-every-s", "5"],
    )
    argv = [a for a in argv if a not in ("--zenoh-listen", endpoint(learner_listen))]
    time.sleep(0.5)
    learner = spawn("learner", argv, logs)
    procs.append(learner)
    hosts = []
    per_host = max(1, min(args.robots_per_host, robots))
    for h, first in enumerate(range(0, robots, per_host)):
        count = min(per_host, robots - first)
        files = {k: work / f"host-{h}.{k}" for k in ("ready", "release", "result")}
        hosts.append(
            (
                spawn(
                    f"robots-{h}",
                    [
                        str(SCRIPT),
                        "--worker",
                        "robots",
                        "--run-id",
                        run_id,
                        "--actor-id",
                        f"r{h}",
                        "--robots",
                        str(count),
                        "--port",
                        str(robot_port),
                        "--hz",
                        str(args.hz),
                        "--flush-s",
                        str(args.flush_s),
                        "--ready-file",
                        str(files["ready"]),
                        "--release-file",
                        str(files["release"]),
                        "--result-file",
                        str(files["result"]),
                    ],
                    logs,
                ),
                files,
            )
        )
    procs += [p for p, _ in hosts]
    watcher = RunWatcher(
        run_id, 0, zenoh_settings=ZenohSettings(mode="client", connect=(endpoint(learner_port),))
    )
    session = watcher.session  # the bench's weights and commands go out on it too, from the learner's side
    keys = Keys(run_id)
    try:
        deadline = time.monotonic() + args.join_timeout_s
        while not all(f["ready"].exists() for _, f in hosts):
            failed = [p for p in procs if p.returncode not in (None, 0)]
            if failed:
                raise RuntimeError(f"{failed[0].name} failed:\n{failed[0].tail()}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"robots not all joined after {args.join_timeout_s} s")
            time.sleep(0.2)
        time.sleep(2.0)  # the first batches and acknowledgements
        pid = learner.popen.pid
        rss = _rss_mb(pid)
        cpu0, t0 = _cpu_s(pid), time.perf_counter()
        time.sleep(args.seconds)
        cpu1, t1 = _cpu_s(pid), time.perf_counter()
        window = [(t, s.counters.get("transport/transitions", 0)) for t, s in watcher.status if t0 <= t <= t1]
        intake = (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0]) if len(window) >= 2 else None
        # weights fan-out, then commands: the learner keeps taking in meanwhile
        arrays, config = _weights(run_id)
        put = session.declare_publisher(keys.weights(), congestion_control=zenoh.CongestionControl.BLOCK)
        latest = watcher.latest()
        publisher = WeightsPublisher(run_id, put, last_version=latest.weights_version if latest else 0)
        published: dict[int, float] = {}
        for _ in range(args.publishes):
            started = time.perf_counter()
            version = publisher.publish(arrays, config, num_timesteps=0, n_updates=0)
            published[version] = started
            time.sleep(args.interval_s)
        issuer = CommandIssuer("bench")
        sent: dict[int, float] = {}
        for _ in range(args.commands):
            for name in ("pause", "resume"):
                command = issuer.stamp(Command(run_id=run_id, command=name, reason="bench: the e-stop path"))
                if name == "pause":
                    sent[command.issuer_seq] = time.perf_counter()
                session.put(keys.commands(), encode(command), **command_qos(name))  # as the api does
                time.sleep(args.interval_s / 2)
        estop = issuer.stamp(Command(run_id=run_id, command="estop", reason="bench: end"))
        estop_sent = time.perf_counter()
        session.put(keys.commands(), encode(estop), **command_qos("estop"))
        time.sleep(1.0)
    finally:
        for _, files in hosts:
            files["release"].touch()
        for proc, _ in hosts:
            proc.wait(60)
        learner.stop(60)
        for proc in procs:
            proc.stop(10)
        watcher.close()
    seen: dict[str, Any] = {}
    for _, files in hosts:
        seen.update(json.loads(files["result"].read_text()))
    fanout = [
        max(r["built"][str(v)] for r in seen.values()) - t
        for v, t in published.items()
        if all(str(v) in r["built"] for r in seen.values())
    ]
    pauses = []
    for seq, t in sent.items():
        got = [
            next((at for name, s, at in r["commands"] if name == "pause" and s == seq), None)
            for r in seen.values()
        ]
        if all(g is not None for g in got):
            pauses.append(max(g for g in got if g is not None) - t)
    estops = [r["estop_at"] for r in seen.values() if r["estop_at"] > 0]
    summary = read_json(work / "run" / "summary.json")
    counters = summary["counters"]
    result = {
        "topology": topology,
        "robots": robots,
        "hz": args.hz,
        "flush_s": args.flush_s,
        "intake_transitions_per_s": intake,
        "offered_transitions_per_s": robots * args.hz if args.hz > 0 else None,
        "learner_cpu_per_robot_pct": 100.0 * (cpu1 - cpu0) / (t1 - t0) / robots,
        "learner_cpu_pct": 100.0 * (cpu1 - cpu0) / (t1 - t0),
        "learner_rss_mb": rss,
        "weights_fanout_ms": {"p50": 1e3 * _pct(fanout, 50), "p99": 1e3 * _pct(fanout, 99), "n": len(fanout)},
        "weights_missed": args.publishes - len(fanout),
        "pause_to_last_robot_ms": {
            "p50": 1e3 * _pct(pauses, 50),
            "p99": 1e3 * _pct(pauses, 99),
            "n": len(pauses),
        },
        "estop_to_last_robot_ms": 1e3 * (max(estops) - estop_sent) if len(estops) == len(seen) else None,
        "estops_obeyed": len(estops),
        "lost": counters.get("transport/lost", 0),
        "duplicates": counters.get("transport/duplicates", 0),
        "rejected": counters.get("transport/rejected", 0),
    }
    print(_line(result, len(seen)), flush=True)
    return result


def _line(f: dict[str, Any], robots_seen: int) -> str:
    fan, pause = f["weights_fanout_ms"], f["pause_to_last_robot_ms"]
    estop = f["estop_to_last_robot_ms"]
    return (
        f"{f['topology']} router(s), {f['robots']:3d} robots at {f['hz']:g} Hz: intake "
        f"{f['intake_transitions_per_s'] or 0:,.0f}/s (offered {f['offered_transitions_per_s'] or 'max'}); "
        f"learner CPU {f['learner_cpu_pct']:.1f} % ({f['learner_cpu_per_robot_pct']:.2f} %/robot), RSS "
        f"{f['learner_rss_mb']:.0f} MB; weights to the last robot p50 {fan['p50']:.1f} / p99 "
        f"{fan['p99']:.1f} ms "
        f"(missed {f['weights_missed']}); pause to the last robot p50 {pause['p50']:.1f} / p99 "
        f"{pause['p99']:.1f} ms; estop to the last {estop if estop is not None else float('nan'):.1f} ms "
        f"({f['estops_obeyed']}/{robots_seen}); lost {f['lost']}, duplicates {f['duplicates']}"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robots", default="1,4,16,64", help="comma-separated fleet sizes")
    parser.add_argument("--topologies", default="one,two", help="one: one router; two: two meshed routers")
    parser.add_argument("--hz", type=float, default=50.0, help="each robot's control rate (0: free-running)")
    parser.add_argument(
        "--flush-s", type=float, default=FLUSH_S, help="the robots' flush interval (the actor's default)"
    )
    parser.add_argument("--robots-per-host", type=int, default=8, help="robots per bench process")
    parser.add_argument("--seconds", type=float, default=10.0, help="the intake and CPU window")
    parser.add_argument("--publishes", type=int, default=20)
    parser.add_argument("--commands", type=int, default=20)
    parser.add_argument("--interval-s", type=float, default=0.25)
    parser.add_argument("--join-timeout-s", type=float, default=300.0)
    parser.add_argument("--out", type=Path, default=None, help="default bench/results/fleet-STAMP")
    smoke.add_flag(parser)
    parser.add_argument("--worker", choices=("robots",), help=argparse.SUPPRESS)
    parser.add_argument("--run-id", help=argparse.SUPPRESS)
    parser.add_argument("--actor-id", help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--ready-file", help=argparse.SUPPRESS)
    parser.add_argument("--release-file", help=argparse.SUPPRESS)
    parser.add_argument("--result-file", help=argparse.SUPPRESS)
    parser.add_argument("--timeout-s", type=float, default=900.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker == "robots":
        args.robots = int(args.robots)
        worker_robots(args)
        return
    if args.smoke:
        smoke.banner("fleet")
        args.robots, args.topologies, args.seconds, args.publishes, args.commands = "2", "one", 3.0, 3, 3
    out = args.out or (smoke.out("fleet") if args.smoke else RESULTS / f"fleet-{stamp()}")
    print(f"machine: {machine_line()}", flush=True)
    rows = [
        run_one(args, topology, int(n), out)
        for topology in args.topologies.split(",")
        for n in args.robots.split(",")
    ]
    write_json(out / "summary.json", {"machine": machine_line(), "rows": rows})
    print(f"results in {out}")
    if args.smoke:
        row = rows[0]
        smoke.figures(
            "fleet",
            {
                "intake_transitions_per_s": row["intake_transitions_per_s"],
                "weights_fanout_p50_ms": row["weights_fanout_ms"]["p50"],
                "pause_p50_ms": row["pause_to_last_robot_ms"]["p50"],
                "lost": row["lost"],
            },
        )


if __name__ == "__main__":
    main()
