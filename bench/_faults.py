"""The router topology of the fault benchmarks, as real processes, and a subscriber that counts the wire.

`Topology` starts a `steady-router` on a free loopback port and a learner and actors as Zenoh clients
of it (compose's layout), each a fresh interpreter under `nice`, and can kill, freeze, thaw and
restart any of them. `WireCount` is a bench-side Zenoh client of the same router that subscribes to
every actor's transitions and remembers each distinct batch (by actor id and a digest of its arrays, so
a resent batch counts once) with the time it was first seen.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from _accounting import Incarnation
from _common import PYTHON, REPO, Proc, endpoint, free_port, read_json, spawn


def interrupt_on_sigterm() -> None:
    """SIGTERM raises KeyboardInterrupt, so `kill PID` stops a run through its cleanup (a job started
    with `&` from a script ignores SIGINT)."""

    def handle(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handle)


def add_run_arguments(parser: argparse.ArgumentParser, *, out_default: str) -> None:
    """The flags chaos and soak share: niceness, results folder, and another source tree to run."""
    parser.add_argument("--nice", type=int, default=10)
    parser.add_argument("--out", type=Path, default=None, help=f"default bench/results/{out_default}")
    parser.add_argument(
        "--steady-src",
        type=Path,
        default=None,
        help="run the Steady packages of this source tree (e.g. an older commit's `git archive`)",
    )


def prepare_run(args: argparse.Namespace) -> None:
    """What chaos and soak do first: SIGTERM stops through cleanup; --steady-src takes effect."""
    interrupt_on_sigterm()
    if args.steady_src:
        use_source_tree(args.steady_src.resolve())


def use_source_tree(src: Path) -> None:
    """Import (here and in every child) the Steady packages of `src` before the installed ones."""
    paths = [src / "shared", *(src / "services" / name for name in ("actor", "learner", "launcher"))]
    missing = [str(p) for p in paths if not p.is_dir()]
    if missing:
        raise SystemExit(f"--steady-src {src}: no {', '.join(missing)}")
    joined = [str(p) for p in paths]
    os.environ["PYTHONPATH"] = os.pathsep.join([*joined, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    sys.path[:0] = joined


def actor_flag(pattern: str) -> str | None:
    """The first `steady-actor` option whose name matches `pattern` (e.g. a spool folder), or None."""
    out = subprocess.run(
        [PYTHON, "-m", "steady_actor.main", "--help"],
        capture_output=True,
        text=True,
        cwd=str(REPO),
        timeout=60,
        check=False,
    ).stdout
    found = re.findall(r"(--[a-z0-9-]+)", out)
    return next((flag for flag in found if re.fullmatch(pattern, flag)), None)


def write_lease_config(path: Path, lease_ms: int) -> Path:
    """A Zenoh json5 config with a shorter link lease (a frozen peer is declared gone sooner)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"transport": {"link": {"tx": {"lease": lease_ms}}}}))
    return path


class WireCount:
    """Distinct transition batches seen through the router, per actor id."""

    def __init__(self, run_id: str, router: str, config_file: Path | None) -> None:
        from steady_shared.protocol.keys import Keys
        from steady_shared.zenoh.session import ZenohSettings, open_session

        self.keys = Keys(run_id)
        self._lock = threading.Lock()
        self._seen: dict[str, dict[bytes, tuple[float, int]]] = {}
        self._incarnations: dict[str, dict[int, int]] = {}
        self._numbers: dict[tuple[str, int, int], bytes] = {}
        self.renumbered = 0
        """Batches that reuse an (actor, incarnation, seq) already seen with other content."""
        self.log: list[tuple[float, str, int, int, int, bool]] = []
        """(time, actor, incarnation, seq, size, new content) per sample, for diagnosis."""
        self.undecodable = 0
        self.samples = 0
        self.session = open_session(
            ZenohSettings(
                mode="client",
                connect=(router,),
                config_file=str(config_file) if config_file else None,
            )
        )
        self._sub = self.session.declare_subscriber(self.keys.transitions_any(), self._on_batch)

    def _on_batch(self, sample: Any) -> None:
        from steady_shared.protocol.codec import decode
        from steady_shared.protocol.messages import TransitionBatch

        now = time.monotonic()
        try:
            batch = decode(sample.payload.to_bytes(), expect=TransitionBatch)
        except Exception:  # a monitor counts, it never dies
            with self._lock:
                self.undecodable += 1
            return
        digest = hashlib.blake2b(
            batch.observations.tobytes() + batch.actions.tobytes() + batch.rewards.tobytes(), digest_size=16
        ).digest()
        incarnation = int(getattr(batch, "incarnation", 0))
        number = (batch.actor_id, incarnation, batch.seq)
        with self._lock:
            self.samples += 1
            seen = self._seen.setdefault(batch.actor_id, {})
            new = digest not in seen
            self.log.append((now, batch.actor_id, incarnation, batch.seq, batch.size, new))
            if self._numbers.setdefault(number, digest) != digest:
                self.renumbered += 1
            if new:
                seen[digest] = (now, batch.size)
                per = self._incarnations.setdefault(batch.actor_id, {})
                per[incarnation] = per.get(incarnation, 0) + batch.size

    def total(self) -> int:
        with self._lock:
            return sum(size for seen in self._seen.values() for _, size in seen.values())

    def by_actor(self) -> dict[str, int]:
        with self._lock:
            return {a: sum(size for _, size in seen.values()) for a, seen in self._seen.items()}

    def by_incarnation(self) -> dict[str, dict[str, int]]:
        """Distinct transitions per actor id and the incarnation their batch carried (0: none)."""
        with self._lock:
            return {a: {str(i): n for i, n in per.items()} for a, per in self._incarnations.items()}

    def between(self, actor_id: str, start: float, end: float) -> int:
        """Distinct transitions of `actor_id` first seen in [start, end] (time.monotonic())."""
        with self._lock:
            seen = self._seen.get(actor_id, {})
            return sum(size for t, size in seen.values() if start <= t <= end)

    def wait_for(self, transitions: int, timeout_s: float, alive: Callable[[], str] | None = None) -> bool:
        """Wait until `transitions` distinct ones were seen; False after `timeout_s`, or at once when
        `alive` names a process that is gone."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.total() >= transitions:
                return True
            if alive is not None and alive():
                return False
            time.sleep(0.1)
        return False

    def close(self) -> None:
        self._sub.undeclare()
        self.session.close()


@dataclass
class ActorProc:
    """One process of an actor id."""

    actor_id: str
    proc: Proc
    summary_file: Path
    started: float
    killed_at: float | None = None


@dataclass
class RunShape:
    """What the run trains and how fast the actors go."""

    budget: int
    actors: int = 2
    control_hz: float = 50.0
    env: str = "Pendulum-v1"
    checkpoint_every_steps: int = 1000
    buffer_size: int | None = None
    """Replay buffer size (default: the budget plus 1,000)."""
    lease_ms: int | None = None
    nice: int = 10
    final_eval_episodes: int = 1
    """Episodes of the learner's final evaluation (its default is 10, at the actors' control rate). The
    figures here are about the training; one episode still ends the run the way every run ends."""
    learner_extra: list[str] = field(default_factory=list)
    actor_extra: list[str] = field(default_factory=list)


class Topology:
    """steady-router + learner + actors as clients of it, for one run in `work`."""

    def __init__(self, work: Path, shape: RunShape, run_id: str = "chaos") -> None:
        self.work, self.shape, self.run_id = work, shape, run_id
        self.logs = work / "logs"
        self.run_dir = work / "run"
        self.port = free_port()
        self.router_endpoint = endpoint(self.port)
        self.config = write_lease_config(work / "zenoh.json5", shape.lease_ms) if shape.lease_ms else None
        self.spool_flag = actor_flag(r"--spool[a-z-]*(dir|path|folder)")
        self.router: Proc | None = None
        self.learner: Proc | None = None
        self.learners: list[Proc] = []
        self.actors: list[ActorProc] = []
        self.wire: WireCount | None = None
        self._starts: dict[str, int] = {}

    # -- processes -------------------------------------------------------------------------------
    def _client_flags(self) -> list[str]:
        flags = ["--zenoh-mode", "client", "--zenoh-connect", self.router_endpoint]
        return flags + (["--zenoh-config", str(self.config)] if self.config else [])

    def _name(self, base: str) -> str:
        count = self._starts.get(base, 0)
        self._starts[base] = count + 1
        return base if count == 0 else f"{base}-{count}"

    def start_router(self) -> Proc:
        argv = ["-m", "steady_shared.zenoh.router", "--listen", self.router_endpoint]
        if self.config:
            argv += ["--config", str(self.config)]
        self.router = spawn(self._name("router"), argv, self.logs, nice=self.shape.nice)
        time.sleep(1.0)  # listening before the clients try
        return self.router

    def start_wire(self) -> None:
        self.wire = WireCount(self.run_id, self.router_endpoint, self.config)

    def start_learner(self, *, resume: bool) -> Proc:
        shape = self.shape
        argv = [
            "-m",
            "steady_learner.main",
            "--run-id",
            self.run_id,
            "--run-dir",
            str(self.run_dir),
            "--torch-threads",
            "1",
            "--seed",
            "0",
            "--checkpoint-every-steps",
            str(shape.checkpoint_every_steps),
            "-p",
            "policy_kwargs=dict(net_arch=[16, 16])",
            "-p",
            f"buffer_size={shape.buffer_size or shape.budget + 1000}",
            "-p",
            "batch_size=32",
            "-p",
            "learning_starts=100",
            "-p",
            f"n_timesteps={shape.budget}",
            "--final-eval-episodes",
            str(shape.final_eval_episodes),
            *self._client_flags(),
            *([] if resume else ["--no-resume"]),
            *shape.learner_extra,
        ]
        self.learner = spawn(self._name("learner"), argv, self.logs, nice=shape.nice)
        self.learners.append(self.learner)
        return self.learner

    def start_actor(self, index: int) -> ActorProc:
        shape = self.shape
        actor_id = f"a{index}"
        name = self._name(actor_id)
        summary = self.work / f"{name}.json"
        argv = [
            "-m",
            "steady_actor.main",
            "--run-id",
            self.run_id,
            "--actor-id",
            actor_id,
            "--env",
            shape.env,
            "--seed",
            str(index + 100 * (self._starts[actor_id] - 1)),
            "--control-hz",
            str(shape.control_hz),
            "--hello-timeout-s",
            "120",
            "--summary-file",
            str(summary),
            *self._client_flags(),
            *shape.actor_extra,
        ]
        if self.spool_flag:
            argv += [self.spool_flag, str(self.work / "spool" / actor_id)]
        proc = spawn(name, argv, self.logs, nice=shape.nice)
        actor = ActorProc(actor_id, proc, summary, started=time.monotonic())
        self.actors.append(actor)
        return actor

    def start(self) -> None:
        """Router, wire counter, learner, then the actors."""
        self.start_router()
        self.start_wire()
        self.start_learner(resume=False)
        for index in range(self.shape.actors):
            self.start_actor(index)

    def gone(self) -> str:
        """The names of started processes that have exited (and were not killed on purpose), or ""."""
        procs = [a.proc for a in self.actors if a.killed_at is None] + (
            [self.learner] if self.learner else []
        )
        return ", ".join(f"{p.name} (rc {p.returncode})" for p in procs if p.returncode is not None)

    def latest_actor(self, index: int) -> ActorProc:
        return [a for a in self.actors if a.actor_id == f"a{index}"][-1]

    # -- faults ----------------------------------------------------------------------------------
    @staticmethod
    def signal(proc: Proc, signum: int) -> None:
        if proc.popen.poll() is None:
            proc.popen.send_signal(signum)

    def kill(self, proc: Proc) -> None:
        self.signal(proc, signal.SIGKILL)
        proc.wait(10)

    def kill_actor(self, actor: ActorProc) -> None:
        actor.killed_at = time.monotonic()
        self.kill(actor.proc)

    # -- the end ---------------------------------------------------------------------------------
    def finish(self, timeout_s: float) -> dict[str, Any]:
        """Wait for the learner to reach its budget and exit, then for the actors; stop the rest.
        Returns the exit codes."""
        codes: dict[str, Any] = {}
        assert self.learner is not None
        codes["learner"] = self.learner.wait(timeout_s)
        for actor in self.actors:
            if actor.killed_at is None:
                codes[actor.proc.name] = actor.proc.wait(60)
        if self.router is not None:
            self.signal(self.router, signal.SIGCONT)
            codes["router"] = self.router.stop(15)
        return codes

    def stop_everything(self) -> None:
        """Whatever is still running (an error path): thaw, interrupt, then kill."""
        procs = [a.proc for a in self.actors] + self.learners + ([self.router] if self.router else [])
        for proc in procs:
            self.signal(proc, signal.SIGCONT)
            proc.interrupt()
        for proc in procs:
            proc.wait(20)
        if self.wire is not None:
            self.wire.close()
            self.wire = None

    def incarnations(self) -> list[Incarnation]:
        out = []
        for index, actor in enumerate(self.actors):
            summary = read_json(actor.summary_file) if actor.summary_file.exists() else None
            until_kill = 0
            if summary is None and self.wire is not None and actor.killed_at is not None:
                # what it had in flight lands up to a second after the kill, but never count what
                # its successor (which may be publishing 0.4 s after the kill) sent
                later = [a.started for a in self.actors[index + 1 :] if a.actor_id == actor.actor_id]
                end = min([actor.killed_at + 1.0, *later])
                until_kill = self.wire.between(actor.actor_id, actor.started, end)
            out.append(Incarnation(actor.actor_id, summary, until_kill))
        return out

    def learner_summary(self) -> dict[str, Any]:
        path = self.run_dir / "summary.json"
        return read_json(path) if path.exists() else {}
