"""Who runs a run's learner. A small interface, so a compose deployment (a learner service started by
someone else) and local use (the api starts the learner itself) share the rest of the api.

`LocalExecutor` starts `python -m steady_learner.main` as a fresh interpreter in its own process
session (as the launcher does), so the learner neither gets the api's Ctrl-C nor dies with the api:
training continues if the api stops, and a restarted api adopts the learner again by its recorded pid.
The learner listens on a free loopback port (recorded with the run; actors get it in their Assignment)
and connects to the api's own Zenoh endpoint so that the api sees its status and its actors.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import signal
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Protocol

from steady_shared.params.run import ON_POLICY, options_for
from steady_shared.ports import free_port
from steady_shared.protocol.spaces import RunSpaces

from steady_api.settings import ApiSettings
from steady_api.spec import ON_POLICY_STRATEGIES, RunSpec

log = logging.getLogger(__name__)

LEARNER_MODULE = "steady_learner.main"
PID_FILE = "learner.pid"
"""Written to RUN_DIR/processes by the local executor: whoever started the api (steady-local --api)
can stop the learner when the api cannot."""


@dataclass(frozen=True)
class LearnerHandle:
    """What starting a learner gave: the endpoint actors connect to, and its pid when local."""

    endpoints: list[str]
    pid: int | None = None


@dataclass(frozen=True)
class LearnerExit:
    """A learner that is gone: `ok` if it finished normally (budget done, or stopped on request)."""

    ok: bool
    detail: str


class LearnerExecutor(Protocol):
    """Starts, stops and watches run learners."""

    name: str

    def start(self, run_id: str, spec: RunSpec, run_dir: Path) -> LearnerHandle:
        """Start the run's learner; raise RuntimeError with a reason if it cannot be started."""
        ...

    def stop(self, run_id: str, pid: int | None, *, kill: bool = False) -> None:
        """Ask the learner to finish (it checkpoints); `kill` ends it at once."""
        ...

    def poll(self, run_id: str, pid: int | None, run_dir: Path) -> LearnerExit | None:
        """None while the learner runs (or when this executor cannot tell), else how it ended."""
        ...

    def actor_endpoints(self, learner_endpoint: str | None) -> list[str]:
        """The endpoints an actor of this run connects to."""
        ...


def yaml_value(value: Any) -> str:
    """A JSON value written so that YAML 1.1 (PyYAML, which reads `-p key=value`) reads it back
    unchanged: floats always carry a dot and a signed exponent (`1.0e-05`, never `1e-05`)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError("non-finite numbers cannot be passed to the learner")
        text = repr(value)
        if "e" in text:
            mantissa, exponent = text.split("e")
            if "." not in mantissa:
                mantissa += ".0"
            if exponent[0] not in "+-":
                exponent = "+" + exponent
            text = f"{mantissa}e{exponent}"
        return text
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(yaml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))}: {yaml_value(v)}" for k, v in value.items()) + "}"
    if value is None:
        return "null"
    raise ValueError(f"cannot pass {type(value).__name__} to the learner")


def connectable(endpoint: str) -> str:
    """An endpoint another local process can connect to (a wildcard listen address becomes loopback)."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if host in ("0.0.0.0", "[::]", "::"):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def learner_argv(
    run_id: str, spec: RunSpec, run_dir: Path, listen: str, connect: list[str], settings: ApiSettings
) -> list[str]:
    """The steady-learner command line for a run: each run option the learner takes
    (`steady_shared.params.run`) whose value is not the learner's default (`--algo` for PPO/A2C, their
    rollout options when set, ...), the hyperparameters as `-p`, and for PPO/A2C `n_envs` = the run's
    workers and `use_sde` (and `sde_sample_freq`) as the exploration strategy implies when not given."""
    argv = ["--run-id", run_id, "--run-dir", str(run_dir), "--zenoh-listen", listen]
    argv += ["--torch-threads", str(settings.learner_torch_threads)]
    values = spec.option_values()
    for declared in options_for("learner"):
        value = values.get(declared.name)
        if value is not None and value != declared.default:
            argv += [declared.flag("learner"), repr(float(value)) if declared.kind is float else str(value)]
    for endpoint in connect:
        argv += ["--zenoh-connect", endpoint]
    for key, value in spec.hyperparams.given().items():
        argv += [
            "-p",
            f"{key}={value if key == 'policy_kwargs' and isinstance(value, str) else yaml_value(value)}",
        ]
    argv += ["-p", f"n_timesteps={spec.total_timesteps}"]
    if spec.algorithm in ON_POLICY:
        given = spec.hyperparams.given()
        if "n_envs" not in given:
            argv += ["-p", f"n_envs={spec.workers}"]
        if "use_sde" not in given:
            argv += ["-p", f"use_sde={yaml_value(ON_POLICY_STRATEGIES[spec.exploration_name])}"]
        if "sde_sample_freq" not in given and spec.exploration.params.get("sample_freq") not in (None, 0):
            # PPO/A2C resample as sde_sample_freq says: the strategy's sample_freq is that key
            argv += ["-p", f"sde_sample_freq={spec.exploration_strategy().sample_freq}"]
    if spec.spaces is not None:
        argv += ["--spaces", RunSpaces.parse(spec.spaces).dumps()]
    if spec.demos is not None:  # checked at create; gone since, the learner says so and the run fails
        argv += ["--demos", str(settings.demos_dir.resolve() / spec.demos)]
    argv += ["--exploration", spec.exploration_name]
    for key, param in spec.exploration.params.items():
        argv += ["-e", f"{key}={yaml_value(param)}"]
    return [*argv, *settings.learner_extra_args]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie (exited, not yet reaped) is not alive
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return fields[0] != "Z"
    except (OSError, IndexError):
        return True


def tail(path: Path, lines: int = 20) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


class LocalExecutor:
    """Runs each learner as a child process of the api, in its own session."""

    name = "local"

    def __init__(self, settings: ApiSettings) -> None:
        self.settings = settings
        self._children: dict[str, tuple[subprocess.Popen[bytes], IO[bytes]]] = {}
        if not settings.zenoh_listen:
            raise ValueError("the local executor needs STEADY_ZENOH_LISTEN: learners connect to the api")
        self._api_endpoints = [connectable(e) for e in settings.zenoh_listen]
        for endpoint in self._api_endpoints:
            if endpoint.endswith(":0"):
                raise ValueError(f"STEADY_ZENOH_LISTEN {endpoint} needs a fixed port: learners connect to it")

    def start(self, run_id: str, spec: RunSpec, run_dir: Path) -> LearnerHandle:
        listen = f"tcp/{self.settings.learner_host}:{free_port(self.settings.learner_host)}"
        argv = learner_argv(run_id, spec, run_dir, listen, self._api_endpoints, self.settings)
        logs = run_dir / "processes"
        logs.mkdir(parents=True, exist_ok=True)
        log_file = open(logs / "learner.log", "ab")  # noqa: SIM115 - closed when the child is reaped
        try:
            process = subprocess.Popen(
                [self.settings.learner_python, "-m", LEARNER_MODULE, *argv],
                stdout=log_file,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        except OSError as error:
            log_file.close()
            raise RuntimeError(f"cannot start the learner: {error}") from error
        self._children[run_id] = (process, log_file)
        (logs / PID_FILE).write_text(f"{process.pid}\n")
        log.info("run %s: learner pid %d listening on %s", run_id, process.pid, listen)
        return LearnerHandle(endpoints=[listen], pid=process.pid)

    def stop(self, run_id: str, pid: int | None, *, kill: bool = False) -> None:
        child = self._children.get(run_id)
        target = child[0].pid if child is not None else pid
        if target is None:
            return
        if child is None and LEARNER_MODULE not in _cmdline(target):
            return  # that pid is not (or no longer) our learner
        with contextlib.suppress(ProcessLookupError):
            os.kill(target, signal.SIGKILL if kill else signal.SIGINT)

    def poll(self, run_id: str, pid: int | None, run_dir: Path) -> LearnerExit | None:
        child = self._children.get(run_id)
        log_path = run_dir / "processes" / "learner.log"
        if child is not None:
            process, log_file = child
            code = process.poll()
            if code is None:
                return None
            log_file.close()
            del self._children[run_id]
            if code in (0, -signal.SIGINT, -signal.SIGTERM):
                return LearnerExit(ok=True, detail=f"learner exited with code {code}")
            return LearnerExit(ok=False, detail=f"learner exited with code {code}:\n{tail(log_path)}")
        if pid is None:
            return LearnerExit(ok=False, detail="no learner process was recorded for this run")
        if _alive(pid) and LEARNER_MODULE in _cmdline(pid) and run_id in _cmdline(pid):
            return None
        # adopted after an api restart: the exit code is lost, the learner's summary tells
        if (run_dir / "summary.json").is_file():
            return LearnerExit(ok=True, detail="learner finished while the api was away")
        return LearnerExit(
            ok=False, detail=f"learner process {pid} is gone without a summary:\n{tail(log_path)}"
        )

    def actor_endpoints(self, learner_endpoint: str | None) -> list[str]:
        return [learner_endpoint] if learner_endpoint else []

    def close(self) -> None:
        """Forget the children (they keep running: training outlives the api)."""
        for _, log_file in self._children.values():
            log_file.close()
        self._children.clear()


class ExternalExecutor:
    """Learners run elsewhere (a compose service); the api only commands them over Zenoh."""

    name = "external"

    def __init__(self, settings: ApiSettings) -> None:
        self.settings = settings

    def start(self, run_id: str, spec: RunSpec, run_dir: Path) -> LearnerHandle:
        return LearnerHandle(endpoints=list(self.settings.external_learner_connect), pid=None)

    def stop(self, run_id: str, pid: int | None, *, kill: bool = False) -> None:
        return None  # the stop Command on Zenoh is all an external learner gets

    def poll(self, run_id: str, pid: int | None, run_dir: Path) -> LearnerExit | None:
        return None  # decided from the learner's liveliness by the supervisor

    def actor_endpoints(self, learner_endpoint: str | None) -> list[str]:
        return list(self.settings.external_learner_connect)

    def close(self) -> None:
        return None


def make_executor(settings: ApiSettings) -> LocalExecutor | ExternalExecutor:
    return LocalExecutor(settings) if settings.executor == "local" else ExternalExecutor(settings)
