"""Security overhead: the same work through a steady-router with Zenoh security off and on, interleaved.

"On" is one setting, `STEADY_ZENOH_SECURITY` (TLS links verified against the deployment's CA,
user/password login, the router's access control with one robot user); "off" is plain TCP through the
same router. Both arms run in the same invocation, interleaved (off, on, then on, off, ...), so machine
load hits both alike; each figure is the median of `--repeats` (`--training-repeats`).

Part 1, transport: three sessions in this process (a router, a robot client `worker-0`, a learner
client). Once a warm-up put has arrived, `--messages` puts of a `--payload-kb` payload (a 64-transition
HalfCheetah batch encodes to about 15 KB) on the robot's own transitions key, BLOCK congestion
control; the time from the first timed put until the learner's subscriber has every message. Then
`--weights` puts of a `--weights-kb` payload (a [400, 300] SAC actor's weights are about 1.5 MB)
the other way, on the weights key.

Part 2, training: a real steady-learner and one steady-actor (Pendulum-v1, unthrottled, tiny net) as
clients of a real steady-router subprocess, `--timesteps` steps; wall time from starting the learner
until it exits, and the learner's transport/transitions counter.

    nice -n 10 .venv/bin/python bench/security_overhead.py
    .venv/bin/python bench/security_overhead.py --smoke   # 1 repeat per arm, 200 puts, 300 steps: SMOKE
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import _smoke as smoke
from _common import (
    RESULTS,
    free_port,
    machine_line,
    read_json,
    spawn,
    stamp,
    write_json,
)


def _secure(folder: Path | None, role: str) -> str | None:
    return None if folder is None else str(folder / role)


def transport_once(secrets: Path | None, args: argparse.Namespace) -> dict[str, float]:
    """msgs/s and MB/s robot -> learner for small batches, and weights learner -> robot, one arm."""
    import zenoh
    from steady_shared.protocol.keys import Keys
    from steady_shared.zenoh.security import parse_user_lines
    from steady_shared.zenoh.session import ZenohSettings, open_session

    keys = Keys("bench")
    ep = (f"tcp/127.0.0.1:{free_port()}",)
    robot_password = None if secrets is None else parse_user_lines(secrets / "api" / "robots.txt")["worker-0"]
    router = open_session(ZenohSettings(mode="router", listen=ep, security=_secure(secrets, "router")))
    learner = open_session(ZenohSettings(mode="client", connect=ep, security=_secure(secrets, "learner")))
    robot = open_session(
        ZenohSettings(
            mode="client",
            connect=ep,
            security=_secure(secrets, "robot"),
            user=None if secrets is None else "worker-0",
            password=robot_password,
        )
    )
    try:
        result: dict[str, float] = {}
        for name, sender, receiver, key, warm_key, count, size in (
            (
                "batches",
                robot,
                learner,
                keys.transitions("worker-0"),
                keys.episodes("worker-0"),
                args.messages,
                args.payload_kb,
            ),
            ("weights", learner, robot, keys.weights(), keys.commands(), args.weights, args.weights_kb),
        ):
            done, warm = threading.Event(), threading.Event()
            received = [0]

            def on_sample(
                _: zenoh.Sample,
                received: list[int] = received,
                done: threading.Event = done,
                count: int = count,
            ) -> None:
                received[0] += 1
                if received[0] == count:
                    done.set()

            subscriber = receiver.declare_subscriber(key, on_sample)
            warm_subscriber = receiver.declare_subscriber(warm_key, lambda _, warm=warm: warm.set())
            publisher = sender.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            payload = bytes(size * 1024)
            # untimed: a put on a key declared after the timed one, until one arrives, proves the
            # router and the sender know the timed subscriber (declarations keep their order)
            for _ in range(3000):
                sender.put(warm_key, b"warm")
                if warm.wait(timeout=0.01):
                    break
            else:
                raise RuntimeError(f"{name}: the receiver's subscriber never became known in 30 s")
            start = time.perf_counter()
            for _ in range(count):
                publisher.put(payload)
            if not done.wait(timeout=120):
                raise RuntimeError(f"{name}: {received[0]} of {count} messages arrived within 120 s")
            elapsed = time.perf_counter() - start
            result[f"{name}_per_s"] = count / elapsed
            result[f"{name}_mb_per_s"] = count * size / 1024 / elapsed
            publisher.undeclare()
            subscriber.undeclare()
            warm_subscriber.undeclare()
        return result
    finally:
        for session in (robot, learner, router):
            session.close()


def training_once(secrets: Path | None, args: argparse.Namespace, work: Path, index: int) -> dict[str, float]:
    """Seconds for a learner + one actor through a router to train `--timesteps` steps, one arm."""
    port = free_port()
    connect = ["--zenoh-mode", "client", "--zenoh-connect", f"tcp/127.0.0.1:{port}"]
    logs, run_dir = work / f"logs-{index}", work / f"run-{index}"
    arm = "off" if secrets is None else "on"
    router = spawn(
        f"router-{arm}",
        ["-m", "steady_shared.zenoh.router", "--listen", f"tcp/127.0.0.1:{port}"],
        logs,
        nice=args.nice,
        env_extra={} if secrets is None else {"STEADY_ZENOH_SECURITY": str(secrets / "router")},
    )
    learner_env: dict[str, str] = {}
    actor_env: dict[str, str] = {}
    if secrets is not None:
        from steady_shared.zenoh.security import parse_user_lines

        learner_env = {"STEADY_ZENOH_SECURITY": str(secrets / "learner")}
        actor_env = {
            "STEADY_ZENOH_SECURITY": str(secrets / "robot"),
            "STEADY_ZENOH_USER": "worker-0",
            "STEADY_ZENOH_PASSWORD": parse_user_lines(secrets / "api" / "robots.txt")["worker-0"],
        }
    params = ["-p", "policy_kwargs=dict(net_arch=[64, 64])", "-p", "learning_starts=100"]
    params += ["-p", f"n_timesteps={args.timesteps}", "-p", "batch_size=64"]
    try:
        time.sleep(1.0)  # the router listens before the clients connect
        start = time.perf_counter()
        learner_cmd = ["-m", "steady_learner.main", "--run-id", "bench", "--run-dir", str(run_dir)]
        learner_cmd += ["--torch-threads", "1", "--no-resume", *params, *connect]
        learner = spawn(f"learner-{arm}", learner_cmd, logs, nice=args.nice, env_extra=learner_env)
        actor_cmd = ["-m", "steady_actor.main", "--run-id", "bench", "--actor-id", "worker-0"]
        actor_cmd += ["--env", "Pendulum-v1", "--seed", str(index), *connect]
        actor = spawn(f"actor-{arm}", actor_cmd, logs, nice=args.nice, env_extra=actor_env)
        if learner.wait(timeout_s=600) != 0:
            raise RuntimeError(f"learner ({arm}) failed:\n{learner.tail()}")
        elapsed = time.perf_counter() - start
        actor.wait(timeout_s=60)
        summary = read_json(run_dir / "summary.json")
        return {
            "train_s": elapsed,
            "steps_per_s": summary["num_timesteps"] / elapsed,
            "transitions": float(summary["counters"]["transport/transitions"]),
            "lost": float(summary["counters"].get("transport/lost", 0)),
        }
    finally:
        router.stop()


def order(arms: dict[str, Path | None], repeat: int) -> list[tuple[str, Path | None]]:
    """off, on for even repeats and on, off for odd ones: neither arm always goes first."""
    pairs = list(arms.items())
    return pairs if repeat % 2 == 0 else pairs[::-1]


def medians(rows: list[dict[str, float]]) -> dict[str, float]:
    return {key: statistics.median(row[key] for row in rows) for key in rows[0]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="Transport repeats per arm.")
    parser.add_argument("--training-repeats", type=int, default=2, help="Training runs per arm.")
    parser.add_argument("--messages", type=int, default=50_000)
    parser.add_argument("--payload-kb", type=int, default=15)
    parser.add_argument("--weights", type=int, default=500)
    parser.add_argument("--weights-kb", type=int, default=1536)
    parser.add_argument("--timesteps", type=int, default=3000)
    parser.add_argument("--skip-training", action="store_true")
    parser.add_argument("--nice", type=int, default=10)
    smoke.add_flag(parser)
    args = parser.parse_args()
    if args.smoke:
        smoke.banner("security_overhead")
        args.repeats, args.training_repeats, args.messages, args.weights, args.timesteps = 1, 1, 200, 10, 300
    from steady_shared.zenoh.certs import generate

    with tempfile.TemporaryDirectory(prefix="steady-security-") as scratch:
        work = Path(scratch)
        secrets = work / "secrets"
        generate(secrets, robots=1, router_names=("127.0.0.1",))
        arms: dict[str, Path | None] = {"off": None, "on": secrets}
        transport: dict[str, list[dict[str, float]]] = {"off": [], "on": []}
        training: dict[str, list[dict[str, float]]] = {"off": [], "on": []}
        for repeat in range(args.repeats):
            for arm, folder in order(arms, repeat):
                transport[arm].append(transport_once(folder, args))
                print(f"transport {arm} #{repeat}: {transport[arm][-1]}", flush=True)
        if not args.skip_training:
            for repeat in range(args.training_repeats):
                for arm, folder in order(arms, repeat):
                    training[arm].append(training_once(folder, args, work, 2 * repeat + (arm == "on")))
                    print(f"training {arm} #{repeat}: {training[arm][-1]}", flush=True)
    report: dict[str, Any] = {"machine": machine_line(), "args": vars(args)}
    for part, rows in (("transport", transport), ("training", training)):
        if not rows["off"]:
            continue
        off, on = medians(rows["off"]), medians(rows["on"])
        report[part] = {"off": off, "on": on, "on/off": {k: on[k] / off[k] for k in off if off[k]}}
        for key in off:
            ratio = on[key] / off[key] if off[key] else float("nan")
            print(f"{part:9s} {key:18s} off {off[key]:12.1f}  on {on[key]:12.1f}  on/off {ratio:.3f}")
    if args.smoke:
        write_json(smoke.out("security_overhead") / "security_overhead.json", report)
        smoke.figures(
            "security_overhead", {part: report[part] for part in ("transport", "training") if part in report}
        )
        return 0
    write_json(RESULTS / f"security_overhead-{stamp()}.json", report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
