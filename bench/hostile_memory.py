"""The learner's memory under hostile input (issue 8, item 4): what a peer can make it hold.

A real learner (keep-running, tiny net) and a raw Zenoh peer in this process, on loopback:
  1. baseline: one actor admitted, 20 good batches;
  2. gaps: 50 more hellos (distinct actor ids) and one batch each with seq 99999 (the old learner
     remembered up to 100k missing numbers per actor: 383 -> 737 MiB);
  3. big payloads: 200 payloads of 8 MiB on an actor's transition key (the old learner, reading up to
     8 MiB per message through 1024-slot channels, peaked at 1.1 GiB).
The learner's VmRSS is read from /proc after each phase, VmHWM (peak) at the end.

    .venv/bin/python bench/hostile_memory.py [--max-message-bytes N] [--out FILE]
    .venv/bin/python bench/hostile_memory.py --smoke   # 5 gaps, 10 big payloads, 1 s pauses: SMOKE

Prints one JSON object (MiB); --max-message-bytes 8388608 shows the old limit for comparison.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import _smoke as smoke
import numpy as np
import zenoh
from _common import (
    endpoint,
    free_port,
    learner_argv,
    spawn,
)
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import ActorHello, BoxSpace, HelloReply, LearnerStatus, TransitionBatch
from steady_shared.zenoh.session import ZenohSettings, open_session

RUN = "hostile"
KEYS = Keys(RUN)
OBS = BoxSpace.of(np.array([-1, -1, -8], np.float32), np.array([1, 1, 8], np.float32))
ACT = BoxSpace.of(np.array([-2], np.float32), np.array([2], np.float32))


def mib(pid: int, field: str) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise KeyError(field)


def hello(actor: str) -> bytes:
    return encode(
        ActorHello(
            run_id=RUN,
            actor_id=actor,
            observation_space=OBS,
            action_space=ACT,
            control_hz=0.0,
            exploration="auto",  # whatever the run explores with
            sde_sample_freq=0,
            seed=0,
        )
    )


def batch(actor: str, seq: int, n: int = 64) -> bytes:
    return encode(
        TransitionBatch(
            run_id=RUN,
            actor_id=actor,
            seq=seq,
            policy_version=-1,
            observations=np.zeros((n, 3), np.float32),
            actions=np.zeros((n, 1), np.float32),
            rewards=np.zeros(n, np.float32),
            next_observations=np.zeros((n, 3), np.float32),
            terminated=np.zeros(n, bool),
            truncated=np.zeros(n, bool),
        )
    )


def ask(session: zenoh.Session, payload: bytes, deadline_s: float = 60.0) -> HelloReply:
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        for reply in session.get(KEYS.hello(), payload=payload, timeout=2.0):
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes(), expect=HelloReply)
        time.sleep(0.1)
    raise SystemExit("the learner never answered")


COUNT_WAIT_S = 30.0
"""The longest wait, after the payloads, for the learner's status to count them."""
COUNT_SETTLED_S = 2.5
"""The count is taken once it is above 0 and unchanged for this long (statuses come every second)."""


def oversized(statuses: list[LearnerStatus]) -> int:
    """The rejected-oversized count in the latest status received (0 before any)."""
    return int(statuses[-1].counters.get("transport/rejected/oversized", 0)) if statuses else 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-message-bytes", type=int, default=None)
    parser.add_argument("--out", type=Path, default=None)
    smoke.add_flag(parser)
    args = parser.parse_args()
    gaps, big_payloads, pause_s = 50, 200, 3.0
    if args.smoke:
        smoke.banner("hostile_memory")
        gaps, big_payloads, pause_s = 5, 10, 1.0
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        extra = ["--keep-running"]
        if args.max_message_bytes:
            extra += ["--max-message-bytes", str(args.max_message_bytes), "--max-actors", "1000"]
        argv = learner_argv(
            RUN,
            Path(tmp) / "run",
            port,
            params={
                "n_timesteps": 10_000_000,
                "policy_kwargs": {"net_arch": [16, 16]},
                "learning_starts": 10**6,
            },
            extra=extra,
        )
        learner = spawn("learner", argv, Path(tmp) / "logs")
        session = open_session(ZenohSettings(connect=(endpoint(port),), listen=("tcp/127.0.0.1:0",)))
        statuses: list[LearnerStatus] = []
        session.declare_subscriber(
            KEYS.learner_status(),
            lambda s: statuses.append(decode(s.payload.to_bytes(), expect=LearnerStatus)),
        )
        try:
            pid = learner.popen.pid
            assert ask(session, hello("a0")).accepted
            pub = session.declare_publisher(
                KEYS.transitions("a0"), congestion_control=zenoh.CongestionControl.BLOCK
            )
            for seq in range(20):
                pub.put(batch("a0", seq))
            time.sleep(pause_s)
            result: dict[str, float | int | str] = {"baseline_mib": round(mib(pid, "VmRSS"), 1)}

            for index in range(gaps):
                actor = f"g{index}"
                ask(session, hello(actor))
                session.put(KEYS.transitions(actor), batch(actor, 99_999))
            time.sleep(pause_s)
            result["after_gaps_mib"] = round(mib(pid, "VmRSS"), 1)

            big = bytes(8 * 1024 * 1024)
            started = time.monotonic()
            for _ in range(big_payloads):
                pub.put(big)
            result["big_payloads_s"] = round(time.monotonic() - started, 1)
            time.sleep(pause_s + 2.0)
            result["after_big_payloads_mib"] = round(mib(pid, "VmRSS"), 1)
            result["peak_mib"] = round(mib(pid, "VmHWM"), 1)
            result["growth_mib"] = round(
                float(result["after_big_payloads_mib"]) - float(result["baseline_mib"]), 1
            )
            assert ask(session, hello("after")).accepted, "the learner stopped answering"
            # the learner's status (every second) says what it counted (Zenoh's receive limit drops
            # some payloads before the learner sees them); a loaded machine may take seconds more to
            # get through the rest, so wait until the count is there and has settled
            deadline, seen, settled_at = time.monotonic() + COUNT_WAIT_S, -1, time.monotonic()
            while time.monotonic() < deadline:
                count, now = oversized(statuses), time.monotonic()
                if count != seen:
                    seen, settled_at = count, now
                elif count >= big_payloads or (count > 0 and now - settled_at >= COUNT_SETTLED_S):
                    break
                time.sleep(0.25)
            counters = statuses[-1].counters if statuses else {}
            result["rejected_oversized"] = oversized(statuses)
            result["lost_counted"] = counters.get("transport/lost", 0)
            result["max_message_bytes"] = args.max_message_bytes or 1024 * 1024
        finally:
            session.close()
            learner.interrupt()
            learner.wait(60)
    line = json.dumps(result)
    print(line)
    if args.smoke:
        smoke.require(int(result["rejected_oversized"]) > 0, "no oversized payload was counted as rejected")
        smoke.figures("hostile_memory", result)
    if args.out:
        args.out.write_text(line + "\n")


if __name__ == "__main__":
    main()
