"""`make compose-test`: build the images and run compose.yaml for real, then check it end to end.

    python3 scripts/compose_test.py [--robots N] [--secure] [--keep] [--json FILE]

1. Picks the base image: $STEADY_BASE_IMAGE, else python:3.11-slim when the engine has or can pull
   it, else steady-base:bookworm (built by scripts/docker-base.sh when missing).
2. `docker compose build` (timed; its output goes to runs/compose-test-build.log), then
   `up -d --scale robot=N` (default 3) with the short spec configs/compose-test-run.json, on free
   loopback ports and a project of its own.
3. Checks: the run appears in the api and is running; the dashboard answers; N robots registered
   through the api, each with its own slot and noise seed, and online; weights versions rise; pause
   holds the robots (steps stop) and resume lets them go again; the learner killed (SIGKILL) is
   restarted by Docker and resumes from its checkpoint (steps and weights versions go on from
   there); an e-stop over REST stops every robot, and none is restarted; robots started again are
   refused by the api (the run is over) and stay down; then `down -v` (unless --keep). With
   --secure (compose.secure.yaml) also: the router's port and the api speak TLS with certificates of
   the deployment's CA (the api no plain HTTP), and the robots are worker-0..N-1.
4. Prints the figures: image sizes, build time, up time, time to first weights.

Standard library only (runs with any python3); needs a Docker engine with the compose plugin.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import socket
import ssl
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PROJECT = "steady-compose-test"
SPEC = "/app/configs/compose-test-run.json"
RUN_ID = json.loads((ROOT / "configs" / "compose-test-run.json").read_text())["run_id"]
IMAGES = ("steady-router", "steady-api", "steady-learner", "steady-actor")
DEFAULT_BASE = "python:3.11-slim"
LOCAL_BASE = "steady-base:bookworm"
TORCH_WHEELS = Path(os.environ.get("STEADY_TORCH_WHEELS", "/opt/wheels"))
KILL_LEARNER = (
    "import os, signal\n"
    "for pid in os.listdir('/proc'):\n"
    "    if pid.isdigit() and int(pid) not in (1, os.getpid()):\n"
    "        try: cmd = open(f'/proc/{pid}/cmdline', 'rb').read()\n"
    "        except OSError: continue\n"
    "        if b'compose_learner.py' in cmd: os.kill(int(pid), signal.SIGKILL); print(pid)\n"
)


class CheckFailed(AssertionError):
    """A compose check did not hold; the message says which."""


def log(message: str) -> None:
    print(f"[compose-test {time.strftime('%H:%M:%S')}] {message}", flush=True)


def run(*argv: str, check: bool = True, capture: bool = False, timeout: float = 1800) -> str:
    result = subprocess.run(argv, check=False, capture_output=capture, text=True, timeout=timeout)
    if check and result.returncode != 0:
        raise CheckFailed(f"{' '.join(argv)} exited {result.returncode}: {result.stderr or ''}")
    return result.stdout if capture else ""


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def wait_for(what: str, condition: Callable[[], Any], timeout_s: float, every_s: float = 1.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise CheckFailed(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(every_s)


def image_exists(image: str) -> bool:
    return subprocess.run(["docker", "image", "inspect", image], capture_output=True).returncode == 0


def base_image() -> str:
    chosen = os.environ.get("STEADY_BASE_IMAGE")
    if chosen:
        if not image_exists(chosen):
            raise CheckFailed(f"STEADY_BASE_IMAGE={chosen} is not an image this engine has")
        return chosen
    if image_exists(DEFAULT_BASE):
        return DEFAULT_BASE
    if image_exists(LOCAL_BASE):
        return LOCAL_BASE
    pulled = subprocess.run(["docker", "pull", DEFAULT_BASE], capture_output=True, timeout=300)
    if pulled.returncode == 0:
        return DEFAULT_BASE
    log(f"cannot pull {DEFAULT_BASE}: building {LOCAL_BASE} with scripts/docker-base.sh")
    run(str(ROOT / "scripts" / "docker-base.sh"), LOCAL_BASE)
    return LOCAL_BASE


def offer_torch_wheel() -> None:
    """Put this machine's CPU torch wheel where the learner's build looks first (deploy/wheels)."""
    for wheel in sorted(TORCH_WHEELS.glob("torch-*+cpu-*.whl")) if TORCH_WHEELS.is_dir() else []:
        target = ROOT / "deploy" / "wheels" / wheel.name
        if not target.exists():
            shutil.copy2(wheel, target)
            log(f"using the local wheel {wheel.name}")


class Api:
    def __init__(self, url: str, token: str, context: ssl.SSLContext | None = None) -> None:
        self.url, self.token, self.context = url, token, context

    def call(self, method: str, path: str, body: Any = None) -> Any:
        request = urllib.request.Request(
            self.url + path,
            data=None if body is None else json.dumps(body).encode(),
            method=method,
            headers={"Authorization": f"Bearer {self.token}", "Content-Type": "application/json"},
        )
        with urllib.request.urlopen(request, timeout=10, context=self.context) as response:
            return json.loads(response.read() or b"null")

    def get(self, path: str) -> Any:
        try:
            return self.call("GET", path)
        except (urllib.error.URLError, OSError, ValueError):
            return None

    def run(self) -> dict[str, Any] | None:
        run: dict[str, Any] | None = self.get(f"/api/v1/runs/{RUN_ID}")
        return run


class Compose:
    def __init__(self, env: dict[str, str], files: list[str]) -> None:
        self.env = env
        self.files = [part for name in files for part in ("-f", str(ROOT / name))]

    def argv(self, *args: str) -> list[str]:
        return ["docker", "compose", "-p", PROJECT, *self.files, *args]

    def __call__(self, *args: str, check: bool = True, capture: bool = False, timeout: float = 1800) -> str:
        result = subprocess.run(
            self.argv(*args),
            env=self.env,
            cwd=ROOT,
            check=False,
            capture_output=capture,
            text=True,
            timeout=timeout,
        )
        if check and result.returncode != 0:
            raise CheckFailed(f"docker compose {' '.join(args)} exited {result.returncode}: {result.stderr}")
        return result.stdout if capture else ""

    def containers(self, service: str) -> list[dict[str, Any]]:
        ids = self("ps", "-a", "-q", service, capture=True).split()
        if not ids:
            return []
        return list(json.loads(run("docker", "inspect", *ids, capture=True)))


def check_robots(api: Api, robots: int, prefix: str) -> list[dict[str, Any]]:
    def online() -> list[dict[str, Any]] | None:
        workers = api.get(f"/api/v1/runs/{RUN_ID}/workers") or []
        live = [w for w in workers if w["online"] and w["registered"]]
        return live if len(live) >= robots else None

    workers: list[dict[str, Any]] = wait_for(f"{robots} robots registered and online", online, 240)
    slots = {w["slot"] for w in workers}
    seeds = {w["noise_seed"] for w in workers}
    if len(slots) != robots or len(seeds) != robots:
        raise CheckFailed(f"robots share slots or noise seeds: {workers}")
    names = {w["actor_id"] for w in workers}
    if names != {f"{prefix}{n}" for n in range(robots)}:
        raise CheckFailed(f"robots are not named {prefix}0..{robots - 1} by their replica: {sorted(names)}")
    return workers


def steps_after(api: Api, wait_s: float) -> tuple[int, int]:
    first = (api.run() or {}).get("num_timesteps", 0)
    time.sleep(wait_s)
    return int(first), int((api.run() or {}).get("num_timesteps", 0))


def check_dashboard(api: Api) -> None:
    with urllib.request.urlopen(api.url + "/dashboard", timeout=10, context=api.context) as response:
        page = response.read().decode(errors="replace")
    if response.status != 200 or "<html" not in page.lower():
        raise CheckFailed(
            f"the dashboard at {api.url}/dashboard did not answer with a page ({response.status})"
        )


def check_router_tls(compose: Compose, port: int) -> str:
    """With compose.secure.yaml the router's port speaks TLS with a certificate of the deployment's CA
    (the one the robots hold) for the name `localhost`; returns the TLS version."""
    ca = compose("exec", "-T", "api", "cat", "/secrets/api/ca.pem", capture=True)
    context = ssl.create_default_context(cadata=ca)
    with (
        socket.create_connection(("127.0.0.1", port), timeout=10) as raw,
        context.wrap_socket(raw, server_hostname="localhost") as tls,
    ):
        return str(tls.version())


def secured_api(compose: Compose, port: int, token: str) -> Api:
    """With compose.secure.yaml the api serves HTTPS with a certificate of the deployment's CA (the
    robots verify it before they take their Zenoh password); plain HTTP gets no answer."""
    ca = compose("exec", "-T", "api", "cat", "/secrets/api/ca.pem", capture=True)
    try:
        urllib.request.urlopen(f"http://127.0.0.1:{port}/readyz", timeout=5)
    except (urllib.error.URLError, OSError):
        pass
    else:
        raise CheckFailed("the secured api answered plain HTTP")
    return Api(f"https://127.0.0.1:{port}", token, ssl.create_default_context(cadata=ca))


def check_pause_resume(api: Api) -> None:
    api.call("POST", f"/api/v1/runs/{RUN_ID}/pause", {"reason": "compose-test"})
    time.sleep(2.0)  # commands in flight and the last batches land
    before, after = steps_after(api, 4.0)
    if after != before:
        raise CheckFailed(f"paused, yet the run went on from {before} to {after} steps")
    api.call("POST", f"/api/v1/runs/{RUN_ID}/resume", {"reason": "compose-test"})
    wait_for("steps after resume", lambda: (api.run() or {}).get("num_timesteps", 0) > after, 60)
    log(f"pause held the robots at {after} steps; resume let them go on")


def learner_container(compose: Compose) -> dict[str, Any]:
    containers = compose.containers("learner")
    if len(containers) != 1:
        raise CheckFailed(f"expected one learner container, got {len(containers)}")
    return containers[0]


def check_learner_restart(api: Api, compose: Compose) -> dict[str, Any]:
    before = api.run() or {}
    restarts = learner_container(compose)["RestartCount"]
    wait_for("a first checkpoint", lambda: "checkpoint at" in compose("logs", "learner", capture=True), 120)
    killed = compose("exec", "-T", "learner", "python3", "-c", KILL_LEARNER, capture=True).split()
    if not killed:
        raise CheckFailed("found no learner process to kill")
    killed_at = time.monotonic()
    log(f"killed learner pid {killed[0]} at {before['num_timesteps']} steps, v{before['weights_version']}")
    wait_for(
        "Docker to restart the learner", lambda: learner_container(compose)["RestartCount"] > restarts, 120
    )
    resumed = wait_for(
        "the learner to resume from its checkpoint",
        lambda: [
            line
            for line in compose("logs", "learner", capture=True).splitlines()
            if f"resumed run {RUN_ID}" in line
        ],
        180,
    )
    back = wait_for(
        "weights above the version before the kill",
        lambda: (
            (r := api.run())
            and r["learner_online"]
            and r["weights_version"] > before["weights_version"]
            and r
        ),
        240,
    )
    if back["state"] != "running":
        raise CheckFailed(f"the run is {back['state']} after the learner restart")
    log(f"learner restarted and {resumed[-1].split('learner INFO ')[-1]}; v{back['weights_version']} now")
    return {"learner_back_s": round(time.monotonic() - killed_at, 1), "resumed": resumed[-1].strip()}


def check_estop(api: Api, compose: Compose, robots: int) -> float:
    sent = time.monotonic()
    api.call("POST", f"/api/v1/runs/{RUN_ID}/estop", {"reason": "compose-test"})

    def stopped() -> list[dict[str, Any]] | None:
        containers = compose.containers("robot")
        done = [c for c in containers if not c["State"]["Running"]]
        return containers if len(done) == len(containers) == robots else None

    containers = wait_for("every robot to stop after the e-stop", stopped, 60, every_s=0.5)
    took = time.monotonic() - sent
    codes = [c["State"]["ExitCode"] for c in containers]
    if any(codes):
        raise CheckFailed(f"robots exited {codes} after the e-stop (0 expected: not restarted)")
    counts = [c["RestartCount"] for c in containers]
    time.sleep(5.0)
    later = compose.containers("robot")
    if any(c["State"]["Running"] for c in later) or [c["RestartCount"] for c in later] != counts:
        raise CheckFailed("a robot was restarted after the e-stop")
    run_state = api.run() or {}
    if not run_state.get("estopped"):
        raise CheckFailed(f"the api does not record the e-stop: {run_state}")
    return took


def check_refused_robot_stays_down(compose: Compose, robots: int) -> None:
    """Robots started again after the e-stop are refused by the api (the run is over): each says
    so, exits 0 and is not restarted by `restart: on-failure`."""
    before = {c["Id"]: c["RestartCount"] for c in compose.containers("robot")}
    run("docker", "start", *before)  # the containers themselves, as after a reboot of their host

    def refused() -> bool:
        logs = compose("logs", "--since", "60s", "robot", capture=True)
        return logs.count("refused for good") >= robots

    wait_for("the restarted robots to be refused for good", refused, 90)
    time.sleep(3.0)
    after = compose.containers("robot")
    if any(c["State"]["Running"] or c["State"]["ExitCode"] for c in after):
        raise CheckFailed("a robot refused for good is running or failed")
    if {c["Id"]: c["RestartCount"] for c in after} != before:
        raise CheckFailed("Docker restarted a robot that was refused for good")


def image_sizes() -> dict[str, float]:
    sizes = {}
    for image in IMAGES:
        out = run("docker", "image", "inspect", "--format", "{{.Size}}", image, capture=True)
        sizes[image] = round(int(out.strip()) / 1e6, 1)
    return sizes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else "")
    parser.add_argument("--robots", type=int, default=3, help="--scale robot=N (compose's default is 2).")
    parser.add_argument("--keep", action="store_true", help="Leave the project up (down -v yourself).")
    parser.add_argument(
        "--secure", action="store_true", help="With compose.secure.yaml (Zenoh TLS, login, ACL)."
    )
    parser.add_argument("--json", type=Path, default=None, help="Write the figures here as JSON.")
    args = parser.parse_args()
    if shutil.which("docker") is None:
        print("compose-test: no docker CLI on PATH", file=sys.stderr)
        return 1
    token = secrets.token_urlsafe(24)
    api_port, router_port = free_port(), free_port()
    env = {
        **os.environ,
        "DOCKER_BUILDKIT": os.environ.get("DOCKER_BUILDKIT", "0"),
        "COMPOSE_BAKE": "false",
        "STEADY_ADMIN_TOKEN": token,
        "STEADY_RUN_SPEC": SPEC,
        "STEADY_API_PORT": str(api_port),
        "STEADY_ROUTER_PORT": str(router_port),
    }
    figures: dict[str, Any] = {"robots": args.robots, "secure": args.secure}
    compose = Compose(env, ["compose.yaml", *(["compose.secure.yaml"] if args.secure else [])])
    try:
        env["STEADY_BASE_IMAGE"] = figures["base_image"] = base_image()
        offer_torch_wheel()
        compose("down", "-v", "--remove-orphans", check=False, capture=True)
        started = time.monotonic()
        build_log = ROOT / "runs" / "compose-test-build.log"
        build_log.parent.mkdir(exist_ok=True)
        log(f"building the images (output in {build_log})")
        with build_log.open("w") as out:
            built = subprocess.run(
                compose.argv("build"), env=env, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT
            )
        if built.returncode != 0:
            raise CheckFailed(f"docker compose build exited {built.returncode}: see {build_log}")
        figures["build_s"] = round(time.monotonic() - started, 1)
        figures["image_mb"] = image_sizes()
        log(f"built in {figures['build_s']} s: {figures['image_mb']}")
        api = Api(f"http://127.0.0.1:{api_port}", token)
        started = time.monotonic()
        compose("up", "-d", "--scale", f"robot={args.robots}")
        figures["up_s"] = round(time.monotonic() - started, 1)
        log(f"`up -d` returned after {figures['up_s']} s (router and api healthy, setup done)")
        if args.secure:
            api = secured_api(compose, api_port, token)
            log("the api speaks HTTPS only, with the deployment's certificate")
        run_ = wait_for("the run in the api", lambda: (r := api.run()) and r["state"] == "running" and r, 60)
        log(f"run {run_['id']} is {run_['state']} in the api")
        check_dashboard(api)
        if args.secure:
            figures["router_tls"] = check_router_tls(compose, router_port)
            log(f"the router speaks {figures['router_tls']} with the deployment's certificate")
        first = wait_for(
            "the first weights", lambda: (r := api.run()) and r["weights_version"] >= 1 and r, 300
        )
        figures["first_weights_s"] = round(time.monotonic() - started, 1)
        log(f"weights v{first['weights_version']} {figures['first_weights_s']} s after up")
        workers = check_robots(api, args.robots, "worker-" if args.secure else "robot-")
        figures["robots_online_s"] = round(time.monotonic() - started, 1)
        log(f"robots online: {[(w['actor_id'], w['slot'], w['noise_seed']) for w in workers]}")
        v1 = first["weights_version"]
        wait_for(
            "weights versions to rise", lambda: (api.run() or {}).get("weights_version", 0) > v1 + 2, 120
        )
        check_pause_resume(api)
        figures.update(check_learner_restart(api, compose))
        figures["estop_to_robots_stopped_s"] = round(check_estop(api, compose, args.robots), 2)
        log(f"e-stop: every robot stopped within {figures['estop_to_robots_stopped_s']} s, none restarted")
        check_refused_robot_stays_down(compose, args.robots)
        log("robots started again after the e-stop were refused for good and stayed down")
        figures["ok"] = True
    except (CheckFailed, subprocess.TimeoutExpired, urllib.error.URLError, KeyError) as error:
        figures["ok"] = False
        figures["error"] = str(error)
        log(f"FAILED: {error}")
        print(compose("logs", "--tail", "40", check=False, capture=True), file=sys.stderr)
    finally:
        if not args.keep:
            compose("down", "-v", "--remove-orphans", check=False, capture=True)
    print(json.dumps(figures, indent=2))
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0 if figures["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
