"""`steady-local --api`: the same local run, driven through the control plane.

One command still starts everything on this machine, but the way a user of the api would: it starts
`steady-api` (SQLite in the runs folder, an admin token made for this session), creates the run over
REST from the launcher's flags, starts it (the api launches and supervises the learner), makes a robot
token for the run and starts each actor with nothing but the api URL, that token and the run id. With
`--eval-every-steps N` the spec carries the evaluation protocol (the api's learner evaluates every N
steps) and one more actor, `eval-0`, registers with `--role eval`: an evaluation actor that takes no
training slot and no noise stream; the api records its deterministic episodes
(`GET /api/v1/runs/{id}/evaluations`, the dashboard's eval curve). Its
progress comes from `GET /api/v1/runs/{id}`. The api keeps running after the run finishes when
`--keep-api` is given, so the dashboard (`/dashboard`) and the REST routes stay available.

The robot token reaches the actors in their environment (`STEADY_TOKEN`), never on a command line.
The api is not in the data path: if it dies mid-run, the learner and the actors train on over Zenoh
to the budget, and the launcher waits for them (by the actors' exits and the learner pid the api
recorded in its run folder), then exits 1 to say the api died. If the run does not end on its own
(Ctrl-C, or an api that did not finish a run it was asked to stop), the launcher stops the learner
itself by that pid, so nothing is left idling.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import secrets
import signal
import sys
import time
from pathlib import Path
from typing import Any

import httpx
from steady_api.executor import LEARNER_MODULE, PID_FILE
from steady_learner.settings import parse_key_values
from steady_shared.params.by_algorithm import from_zoo, parse_for
from steady_shared.params.run import options_for, run_values
from steady_shared.params.sac import HyperparamError
from steady_shared.params.zoo_file import load_raw

from steady_launcher.processes import Child, start, stop_all, tail
from steady_launcher.workers import worker_count

FINAL_STATES = ("finished", "failed")
LEARNER_STOP_S = 30.0
"""How long the learner gets to checkpoint and exit once it is asked to, before it is killed."""


class ApiError(RuntimeError):
    """The api refused a request; the message has its answer."""


def run_spec(args: argparse.Namespace, run_id: str) -> dict[str, Any]:
    """The REST RunSpec for the launcher's flags: each run option steady-local and the api both take
    (`steady_shared.params.run`) at its RunSpec field, and the hyperparameters (the YAML entry, then -p,
    typed by `--algo`'s rules). The workers are --actors, else (ppo/a2c) the hyperparameters' n_envs;
    the budget --total-timesteps, else the hyperparameters' n_timesteps; the exploration is
    --exploration, else gsde with use_sde and gaussian without."""
    # read and typed as the learner reads them (n_timesteps: !!float 1e6 is the int 1000000)
    try:
        raw = load_raw(args.hyperparams, args.param, args.hyperparams_entry or args.env)
        hyperparams = parse_for(args.algo, raw)
        params = from_zoo(args.algo, raw)
    except HyperparamError as error:
        raise ApiError(f"hyperparameters: {error}") from None
    total = args.total_timesteps or params.n_timesteps
    hyperparams.pop("n_timesteps", None)
    hyperparams.pop("n_envs", None)  # ppo/a2c: the run's workers
    workers, _ = worker_count(args, params)
    exploration = {
        "name": args.exploration or ("gsde" if params.use_sde else "gaussian"),
        "params": parse_key_values(args.exploration_param, "exploration parameter"),
    }
    spec: dict[str, Any] = {
        "name": run_id,
        "run_id": run_id,
        "env": args.env,
        "wrappers": list(args.wrapper),
        "hyperparams": hyperparams,
        "exploration": exploration,
    }
    values = {**run_values(args, "launcher"), "workers": workers, "total_timesteps": int(float(total))}
    for declared in options_for("launcher"):
        if declared.api is not None:  # algorithm, workers, seed, ..., eval.every_steps, eval.episodes
            *parents, key = declared.api.split(".")
            place = spec
            for parent in parents:
                place = place.setdefault(parent, {})
            place[key] = values[declared.name]
    return spec


def actor_commands(
    args: argparse.Namespace, url: str, run_id: str, run_dir: Path
) -> list[tuple[str, list[str]]]:
    """(name, steady-actor arguments) of each actor the launcher starts: `args.actors` training actors
    (actor-N; the api picks each one's slot and id, worker-N; each spools unless --no-spool) and, with
    --eval-every-steps, the evaluation actor eval-0 (`--role eval`: no slot, no spool)."""
    commands = []
    for index in range(args.actors):
        name = f"actor-{index}"
        spool = [] if args.no_spool else ["--spool-dir", str(run_dir / "spool" / name)]
        person = ["--intervene", args.intervene] if index == 0 and args.intervene else []
        record = ["--record", str(args.record / name)] if args.record else []
        commands.append((name, spool + person + record))
    if args.eval_every_steps:
        videos = ["--video-dir", str(run_dir / "videos")] if args.eval_videos else []
        commands.append(("eval-0", ["--role", "eval", "--actor-id", "eval-0", *videos]))
    base = ["--api-url", url, "--run-id", run_id]
    return [
        (name, [*base, "--summary-file", str(run_dir / f"{name}.json"), *extra]) for name, extra in commands
    ]


class Api:
    """A small REST client for the few calls the launcher makes."""

    def __init__(self, url: str, token: str) -> None:
        logging.getLogger("httpx").setLevel(logging.WARNING)  # no line per request in the progress view
        self.client = httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=30.0)

    def call(self, method: str, path: str, body: Any = None) -> Any:
        response = self.client.request(method, path, json=body)
        if response.status_code >= 400:
            raise ApiError(f"{method} {path}: {response.status_code} {response.text}")
        return response.json() if response.content else None

    def ready(self, timeout_s: float, api: Child) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if api.returncode is not None:
                raise ApiError(f"the api exited with code {api.returncode}:\n{tail(api.log_path)}")
            try:
                if self.client.get("/readyz").status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        raise ApiError(f"the api was not ready within {timeout_s:.0f} s:\n{tail(api.log_path)}")


def _ended_by_api(api: Api, api_process: Child, run_id: str, timeout_s: float) -> bool:
    """Wait (at most `timeout_s`) for the api to end a run it was asked to stop; False when the api
    is gone or the run is still not over."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and api_process.returncode is None:
        try:
            if api.call("GET", f"/api/v1/runs/{run_id}")["state"] in FINAL_STATES:
                return True
        except (ApiError, httpx.HTTPError):
            return False
        time.sleep(0.5)
    return False


def _learner_pid(run_dir: Path, run_id: str) -> int | None:
    """The pid the api recorded for the run's learner, if that process is still that learner."""
    try:
        pid = int((run_dir / "processes" / PID_FILE).read_text().strip())
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except (OSError, ValueError):
        return None
    return pid if LEARNER_MODULE in cmdline and run_id in cmdline else None


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def stop_learner(run_dir: Path, run_id: str, timeout_s: float) -> None:
    """Stop the run's learner when the api could not (it died, or never finished the run): SIGINT
    (it checkpoints and writes its summary), SIGKILL after `timeout_s`. The api started it in a
    session of its own, so nothing else would: it would idle forever."""
    pid = _learner_pid(run_dir, run_id)
    if pid is None:
        return
    print(f"stopping the learner (pid {pid}): the api did not end the run", file=sys.stderr, flush=True)
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    while _running(pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    if _running(pid):
        print(f"the learner did not stop within {timeout_s:.0f} s: killing it", file=sys.stderr, flush=True)
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def _api_gone(api_process: Child, wait_s: float = 2.0) -> bool:
    """True when the api process has exited (waiting up to `wait_s` for a dying one to be reaped)."""
    deadline = time.monotonic() + wait_s
    while api_process.returncode is None and time.monotonic() < deadline:
        time.sleep(0.1)
    return api_process.returncode is not None


def train_on_without_api(actors: list[Child], run_dir: Path, run_id: str, interrupt: Any) -> bool:
    """Wait for the data plane to finish the run by itself once the api is gone: every actor has
    exited (the learner stops them at its budget) and so has the learner. Returns False when Ctrl-C
    came first (the caller then stops what is left)."""
    pid = _learner_pid(run_dir, run_id)
    while not interrupt.is_set():
        if all(a.returncode is not None for a in actors) and (pid is None or not _running(pid)):
            return True
        time.sleep(0.5)
    return False


def run_with_api(args: argparse.Namespace, run_id: str, interrupt: Any, free_port: Any) -> tuple[int, Path]:
    """Run through the api; returns (exit code, the learner's run folder)."""
    runs_dir = args.runs_dir.resolve()
    runs_dir.mkdir(parents=True, exist_ok=True)
    port = args.api_port or free_port()
    url = f"http://127.0.0.1:{port}"
    admin_token = secrets.token_urlsafe(32)
    logs = runs_dir / run_id / "processes"
    api_env = {
        "STEADY_DATABASE_URL": f"sqlite:///{runs_dir / 'steady-api.db'}",
        "STEADY_ADMIN_TOKEN": admin_token,
        "STEADY_RUNS_DIR": str(runs_dir),
        "STEADY_HOST": "127.0.0.1",
        "STEADY_PORT": str(port),
        "STEADY_ZENOH_LISTEN": json.dumps([f"tcp/127.0.0.1:{free_port()}"]),
        "STEADY_LEARNER_TORCH_THREADS": str(args.torch_threads),
    }
    api_process = start("api", "steady_api", ["serve"], logs, extra_env=api_env)
    api = Api(url, admin_token)
    actors: list[Child] = []
    code = 0
    ended = False
    try:
        api.ready(60.0, api_process)
        run = api.call("POST", "/api/v1/runs", run_spec(args, run_id))
        run_id = run["id"]
        robot = api.call(
            "POST", "/api/v1/users", {"name": f"{run_id}-robots", "role": "robot", "run_id": run_id}
        )
        api.call("POST", f"/api/v1/runs/{run_id}/start")
        print(f"api {url} (admin token {admin_token}); dashboard {url}/dashboard", flush=True)
        for name, argv in actor_commands(args, url, run_id, runs_dir / run_id):
            actors.append(
                start(
                    name,
                    "steady_actor.main",
                    argv,
                    logs,
                    extra_env={"STEADY_TOKEN": robot["token"]},  # never on a command line (ps)
                )
            )
        last_line = 0.0
        while True:
            if interrupt.is_set():
                api.call("POST", f"/api/v1/runs/{run_id}/stop")
                code = 130
                interrupt.clear()
            failed = next((c for c in actors if c.returncode not in (None, 0)), None)
            if failed is not None:
                print(
                    f"{failed.name} exited with code {failed.returncode}:\n{tail(failed.log_path)}",
                    file=sys.stderr,
                )
                api.call("POST", f"/api/v1/runs/{run_id}/stop")
                code = 1
                break
            try:
                run = api.call("GET", f"/api/v1/runs/{run_id}") if api_process.returncode is None else None
            except (ApiError, httpx.HTTPError):
                if not _api_gone(api_process):
                    raise
                run = None
            if run is None:  # the api is gone: the data plane finishes the run by itself
                print(
                    f"the api exited with code {api_process.returncode}:\n{tail(api_process.log_path)}\n"
                    "training goes on without it (no dashboard, no REST control): waiting for the "
                    "learner to finish the run",
                    file=sys.stderr,
                    flush=True,
                )
                ended = train_on_without_api(actors, runs_dir / run_id, run_id, interrupt)
                code = 1 if ended else 130
                break
            if run["state"] in FINAL_STATES:
                ended = True
                break
            if not args.quiet and time.monotonic() - last_line >= 2.0:
                print(
                    f"{run['state']}: {run.get('num_timesteps', 0)}/{run['spec']['total_timesteps']} steps, "
                    f"{run.get('n_updates', 0)} gradient steps, {run.get('episodes', 0)} episodes, "
                    f"weights v{run.get('weights_version', -1)}",
                    flush=True,
                )
                last_line = time.monotonic()
            time.sleep(0.5)
        if ended and api_process.returncode is None and run["state"] == "failed":
            print(f"the run failed: {run.get('error') or run}", file=sys.stderr)
            code = code or 1
    except (ApiError, ValueError, httpx.HTTPError) as error:
        print(f"steady-local --api: {error}", file=sys.stderr)
        code = 1
    finally:
        stop_all([actors], timeout_s=30.0)
        if not ended and not _ended_by_api(api, api_process, run_id, LEARNER_STOP_S):
            stop_learner(runs_dir / run_id, run_id, LEARNER_STOP_S)
        if args.keep_api and code == 0:
            print(
                f"the api keeps running at {url} (admin token {admin_token}); Ctrl-C to stop it", flush=True
            )
            while not interrupt.is_set() and api_process.returncode is None:
                time.sleep(0.2)
        stop_all([[api_process]], timeout_s=30.0)
    return code, runs_dir / run_id
