"""Helpers shared by the benchmark scripts: starting Steady's real CLIs, watching a run, saving results.

Steady is always driven through its command lines (`python -m steady_learner.main`,
`python -m steady_actor.main`), each a fresh interpreter in its own process group, talking over
Zenoh on a free loopback port with multicast scouting off, exactly as `steady-local` starts them.
The benchmarks only observe a run from the outside: the learner's `summary.json` and
`logs/progress.csv`, the actor's `--summary-file`, and the `LearnerStatus` / `EpisodeReport`
messages a monitor may subscribe to (what the launcher's progress view does).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from steady_shared.ports import free_port as free_port  # the scripts take it from here

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "bench"
RESULTS = BENCH / "results"
PYTHON = sys.executable


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


@dataclass
class Proc:
    """One child process started by a benchmark, with its output in `log_path`."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    started: float
    _log: IO[bytes] | None = field(default=None, repr=False)

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def interrupt(self) -> None:
        """SIGINT, as Ctrl-C would: the learner checkpoints, the actor flushes and writes its summary."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)

    def wait(self, timeout_s: float) -> int:
        """Wait for exit; kill the process if it outlives `timeout_s`. Returns the exit code."""
        try:
            rc = self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            rc = self.popen.wait()
        if self._log is not None:
            self._log.close()
            self._log = None
        return rc

    def stop(self, timeout_s: float = 30.0) -> int:
        self.interrupt()
        return self.wait(timeout_s)

    def tail(self, lines: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def spawn(
    name: str,
    argv: list[str],
    log_dir: Path,
    *,
    nice: int = 0,
    env_extra: dict[str, str] | None = None,
) -> Proc:
    """Start `python argv...` (argv[0] is `-m` plus a module, or a script path) at the given niceness."""
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    log_file = open(log_path, "wb")  # noqa: SIM115 - closed by Proc.wait
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env_extra or {})}
    prefix = ["nice", "-n", str(nice)] if nice else []
    popen = subprocess.Popen(
        [*prefix, PYTHON, *argv],
        stdout=log_file,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
        env=env,
        cwd=str(REPO),
    )
    return Proc(name=name, popen=popen, log_path=log_path, started=time.perf_counter(), _log=log_file)


def learner_argv(
    run_id: str,
    run_dir: Path,
    port: int,
    *,
    train_mode: str = "ratio",
    hyperparams: Path | None = None,
    env_id: str | None = None,
    params: dict[str, Any] | None = None,
    seed: int = 0,
    torch_threads: int = 1,
    extra: list[str] | None = None,
) -> list[str]:
    """Command line of `steady-learner` listening on 127.0.0.1:port; `params` become `-p key=value`."""
    argv = [
        "-m",
        "steady_learner.main",
        "--run-id",
        run_id,
        "--run-dir",
        str(run_dir),
        "--zenoh-listen",
        endpoint(port),
        "--train-mode",
        train_mode,
        "--seed",
        str(seed),
        "--torch-threads",
        str(torch_threads),
        "--no-resume",
    ]
    if hyperparams is not None:
        argv += ["--hyperparams", str(hyperparams)]
        if env_id:
            argv += ["--env-id", env_id]
    for key, value in (params or {}).items():
        argv += ["-p", f"{key}={json.dumps(value)}"]
    return argv + list(extra or [])


def actor_argv(
    run_id: str,
    actor_id: str,
    env: str,
    port: int,
    *,
    seed: int,
    control_hz: float = 0.0,
    summary_file: Path | None = None,
    extra: list[str] | None = None,
) -> list[str]:
    """Command line of `steady-actor` connecting to the learner on 127.0.0.1:port."""
    argv = [
        "-m",
        "steady_actor.main",
        "--run-id",
        run_id,
        "--actor-id",
        actor_id,
        "--env",
        env,
        "--zenoh-connect",
        endpoint(port),
        "--zenoh-listen",
        "tcp/127.0.0.1:0",
        "--seed",
        str(seed),
        "--control-hz",
        str(control_hz),
    ]
    if summary_file is not None:
        argv += ["--summary-file", str(summary_file)]
    return argv + list(extra or [])


def json_line(output: str) -> dict[str, Any]:
    """The last line of `output` that is a JSON object (what a benchmark worker process prints)."""
    for line in reversed(output.strip().splitlines()):
        if line.startswith("{"):
            return dict(json.loads(line))
    raise RuntimeError(f"no JSON line in worker output:\n{output[-2000:]}")


def run_json_script(script: Path, argv: list[str], *, nice: int, timeout_s: float) -> dict[str, Any]:
    """Run `python script argv...` in a fresh process at the given niceness; return its JSON line."""
    prefix = ["nice", "-n", str(nice)] if nice else []
    proc = subprocess.run(
        [*prefix, PYTHON, str(script), *argv],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=str(REPO),
    )
    if proc.returncode != 0:
        raise RuntimeError(f"worker {argv[:2]} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return json_line(proc.stdout)


class RunWatcher:
    """Subscribes to a run's LearnerStatus and EpisodeReport messages and timestamps them on receipt.

    `status` holds (perf_counter seconds, LearnerStatus) in arrival order, `episodes` the same for
    EpisodeReport. The session connects to the learner's loopback endpoint like the launcher's
    progress view does.
    """

    def __init__(self, run_id: str, port: int, *, zenoh_settings: Any = None) -> None:
        """`zenoh_settings`: how else to reach the run (a router's client), instead of the port."""
        from steady_shared.protocol.keys import Keys
        from steady_shared.zenoh.session import ZenohSettings, open_session

        self.keys = Keys(run_id)
        self.status: list[tuple[float, Any]] = []
        self.episodes: list[tuple[float, Any]] = []
        self._lock = threading.Lock()
        settings = zenoh_settings or ZenohSettings(connect=(endpoint(port),), listen=("tcp/127.0.0.1:0",))
        self.session = open_session(settings)
        self._subs = [
            self.session.declare_subscriber(self.keys.learner_status(), self._on_status),
            self.session.declare_subscriber(self.keys.episodes_any(), self._on_episode),
        ]

    def _on_status(self, sample: Any) -> None:
        from steady_shared.protocol.codec import decode
        from steady_shared.protocol.messages import LearnerStatus

        now = time.perf_counter()
        try:
            status = decode(sample.payload.to_bytes(), expect=LearnerStatus)
        except Exception:  # a monitor must not die on one bad sample
            return
        with self._lock:
            self.status.append((now, status))

    def _on_episode(self, sample: Any) -> None:
        from steady_shared.protocol.codec import decode
        from steady_shared.protocol.messages import EpisodeReport

        now = time.perf_counter()
        try:
            report = decode(sample.payload.to_bytes(), expect=EpisodeReport)
        except Exception:
            return
        with self._lock:
            self.episodes.append((now, report))

    def latest(self) -> Any | None:
        with self._lock:
            return self.status[-1][1] if self.status else None

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.session.close()


def read_json(path: Path) -> dict[str, Any]:
    return dict(json.loads(path.read_text()))


def write_json(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2, default=str))


def earlier_result(path: Path, name: str) -> dict[str, Any] | None:
    """The result a job left in `path` in an earlier run into the same output folder, said aloud (a
    rerun must not print old figures as new ones), or None when there is none."""
    if not path.exists():
        return None
    print(f"[{time.strftime('%H:%M:%S')}] {name}: an earlier run's result, {path}", flush=True)
    return read_json(path)


def append_csv(path: Path, row: dict[str, Any]) -> None:
    """Append one row (writing the header when the file is new); columns follow the first row's keys."""
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists()
    with path.open("a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(row), extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow(row)


def read_progress(run_dir: Path) -> list[dict[str, str]]:
    """Rows of the learner's SB3 CSV log (logs/progress.csv), or [] if there is none."""
    path = run_dir / "logs" / "progress.csv"
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def no_sb3_log_folder(model: Any) -> None:
    """Give an SB3 model a logger that records and writes nothing, as its default does at verbose=0,
    but without the empty /tmp/SB3-<time> folder that default (``configure(None)``) makes at every
    ``learn()``."""
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))


def machine_line() -> str:
    """CPU count, model name and load average, for the record."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()
    return f"{os.cpu_count()} CPUs ({model}), load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"


def stamp() -> str:
    return time.strftime("%Y%m%d-%H%M%S")
