"""A short SAC training run with Zenoh security on: a secured steady-router, and learner and actor
as clients that each got one setting, STEADY_ZENOH_SECURITY (the actor's password from the api's
hand-out variable, STEADY_ZENOH_PASSWORD). Meanwhile another robot's legitimate login tries to act as
the training robot through the hello (issue 15): refused, and the training robot's stream is untouched."""

import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from steady_launcher.processes import start
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import ActorHello, BoxSpace, HelloReply
from steady_shared.protocol.spaces import RunSpaces
from steady_shared.zenoh.certs import generate
from steady_shared.zenoh.security import parse_user_lines
from steady_shared.zenoh.session import ZenohSettings, open_session

from .conftest import Processes, endpoint, read_json, wait_exit

OBS = BoxSpace.of(np.array([-1, -1, -8], np.float32), np.array([1, 1, 8], np.float32))  # Pendulum-v1
ACT = BoxSpace.of(np.array([-2], np.float32), np.array([2], np.float32))


FORGED = ActorHello(
    run_id="test",
    actor_id="worker-0",
    observation_space=OBS,
    action_space=ACT,
    control_hz=0.0,
    exploration="auto",
    sde_sample_freq=0,
    seed=0,
    incarnation=987654321,
    resend_window=64,
    protocol=5,
)
"""worker-0's hello with a new incarnation, as another login would forge it."""


def hello_replies(
    router_endpoint: str, secrets: Path, password: str, asks: list[tuple[str, ActorHello]]
) -> list[list[HelloReply]]:
    """worker-1's login asks each (key, hello): the replies it gets, asked again until the last ask
    has an answer (the learner is up) or 60 s have passed."""
    settings = ZenohSettings(
        mode="client",
        connect=(router_endpoint,),
        security=str(secrets / "robot"),
        user="worker-1",
        password=password,
    )
    with open_session(settings) as session:
        deadline = time.monotonic() + 60
        while True:
            replies = [
                [
                    decode(r.ok.payload.to_bytes(), expect=HelloReply)
                    for r in session.get(key, payload=encode(hello), timeout=2.0)
                    if r.ok
                ]
                for key, hello in asks
            ]
            if replies[-1] or time.monotonic() > deadline:
                return replies
            time.sleep(0.5)


pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="steady-certs needs openssl")


def test_training_runs_with_zenoh_security_on(processes: Processes, tmp_path: Path) -> None:
    secrets = tmp_path / "secrets"
    generate(secrets, robots=2, router_names=("127.0.0.1",))
    passwords = parse_user_lines(secrets / "router" / "users.txt")
    password = passwords["worker-0"]
    logs, router_endpoint = tmp_path / "logs", endpoint(processes.port)
    router = start(
        "router",
        "steady_shared.zenoh.router",
        ["--listen", router_endpoint],
        logs,
        {"STEADY_ZENOH_SECURITY": str(secrets / "router")},
    )
    processes.children.append(router)
    client = ["--zenoh-mode", "client", "--zenoh-connect", router_endpoint]
    run_dir = tmp_path / "run"
    learner_args = ["--run-id", "test", "--torch-threads", "1", "-p", "learning_starts=50"]
    learner_args += ["-p", "n_timesteps=300", "-p", "policy_kwargs=dict(net_arch=[16])"]
    learner_args += ["--spaces", RunSpaces(OBS, ACT).dumps()]  # declared: no hello can fix others
    learner = start(
        "learner",
        "steady_learner.main",
        [*learner_args, "--run-dir", str(run_dir), *client],
        logs,
        {"STEADY_ZENOH_SECURITY": str(secrets / "learner")},
    )
    processes.children.append(learner)
    # before the training robot: worker-1's own hello with other spaces does not fix the run's spaces
    # (it did: the real robot was then refused, "spaces differ")
    other_spaces = replace(
        FORGED, actor_id="worker-1", observation_space=BoxSpace.of(-np.ones(5), np.ones(5))
    )
    asks = [(Keys("test").hello_from("worker-1"), other_spaces)]
    [refused] = hello_replies(router_endpoint, secrets, passwords["worker-1"], asks)
    assert len(refused) == 1 and not refused[0].accepted
    assert "differ from this run's declared" in refused[0].reason
    actor_args = ["--run-id", "test", "--actor-id", "worker-0", "--env", "Pendulum-v1"]
    actor = start(
        "worker-0",
        "steady_actor.main",
        [*actor_args, "--summary-file", str(tmp_path / "a0.json"), *client],
        logs,
        {
            "STEADY_ZENOH_SECURITY": str(secrets / "robot"),
            "STEADY_ZENOH_USER": "worker-0",
            "STEADY_ZENOH_PASSWORD": password,
        },
    )
    processes.children.append(actor)
    keys = Keys("test")
    asks = [
        (keys.hello_from("worker-0"), FORGED),
        (keys.hello(), FORGED),
        (keys.hello_from("worker-1"), FORGED),
    ]
    on_own_key, on_shared_key, on_victims_key = hello_replies(
        router_endpoint, secrets, passwords["worker-1"], asks
    )
    assert on_own_key == [] and on_shared_key == []  # the router lets worker-1 ask only its own key
    assert len(on_victims_key) == 1 and not on_victims_key[0].accepted  # the learner: not its key's actor
    assert "asked on 'worker-1'" in on_victims_key[0].reason
    assert wait_exit(learner, 120) == 0
    assert wait_exit(actor, 30) == 0
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == 300
    counters = summary["counters"]
    assert counters["transport/transitions"] == read_json(tmp_path / "a0.json")["sent_transitions"]
    assert counters.get("transport/incarnations", 0) == 0  # worker-0's stream was never reset
    assert counters.get("transport/stale_incarnation", 0) == 0
    assert counters["transport/rejected/key_mismatch"] >= 1
    assert counters["transport/rejected/space_mismatch"] == 1
    assert "secured by" in (logs / "router.log").read_text()


def test_a_replayed_or_unstamped_command_is_refused_and_an_estop_always_obeyed(
    processes: Processes, tmp_path: Path
) -> None:
    """Issue 15: a pause captured and republished later with the api's own login paused the robots
    while the api said running. Now the api's stamped pause, then its resume, then the captured pause
    again: the replay is refused by the robot and the learner; an unstamped pause is refused by the
    robot (its learner stamps); an unstamped e-stop still stops it."""
    from steady_shared.protocol.freshness import CommandIssuer
    from steady_shared.protocol.messages import Command, LearnerStatus

    secrets = tmp_path / "secrets"
    generate(secrets, robots=1, router_names=("127.0.0.1",))
    passwords = parse_user_lines(secrets / "router" / "users.txt")
    logs, router_endpoint = tmp_path / "logs", endpoint(processes.port)
    router = start(
        "router", "steady_shared.zenoh.router", ["--listen", router_endpoint], logs,
        {"STEADY_ZENOH_SECURITY": str(secrets / "router")},
    )  # fmt: skip
    client = ["--zenoh-mode", "client", "--zenoh-connect", router_endpoint]
    run_dir = tmp_path / "run"
    learner = start(
        "learner",
        "steady_learner.main",
        ["--run-id", "test", "--torch-threads", "1", "-p", "learning_starts=50", "-p", "n_timesteps=100000",
         "-p", "policy_kwargs=dict(net_arch=[8])", "--run-dir", str(run_dir), *client],
        logs,
        {"STEADY_ZENOH_SECURITY": str(secrets / "learner")},
    )  # fmt: skip
    actor = start(
        "worker-0",
        "steady_actor.main",
        ["--run-id", "test", "--actor-id", "worker-0", "--env", "Pendulum-v1", "--control-hz", "100",
         "--summary-file", str(tmp_path / "a0.json"), *client],
        logs,
        {"STEADY_ZENOH_SECURITY": str(secrets / "robot"), "STEADY_ZENOH_USER": "worker-0",
         "STEADY_ZENOH_PASSWORD": passwords["worker-0"]},
    )  # fmt: skip
    processes.children += [router, learner, actor]
    keys, api_issuer = Keys("test"), CommandIssuer("api")
    steps: list[int] = []
    api_settings = ZenohSettings(mode="client", connect=(router_endpoint,), security=str(secrets / "api"))
    with open_session(api_settings) as api:
        api.declare_subscriber(
            keys.learner_status(),
            lambda s: steps.append(decode(s.payload.to_bytes(), expect=LearnerStatus).num_timesteps),
        )
        deadline = time.monotonic() + 90
        while (not steps or steps[-1] < 200) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert steps and steps[-1] >= 200, "the run did not start"

        def command(name: str, **fields: object) -> Command:
            return Command(run_id="test", command=name, reason="test", **fields)  # type: ignore[arg-type]

        captured = encode(api_issuer.stamp(command("pause")))
        api.put(keys.commands(), captured)
        time.sleep(1.0)
        api.put(keys.commands(), encode(api_issuer.stamp(command("resume"))))
        time.sleep(1.0)
        api.put(keys.commands(), captured)  # the replay
        api.put(keys.commands(), encode(command("pause", actor_id="worker-0")))  # unstamped
        time.sleep(1.0)
        before = steps[-1]
        time.sleep(4.0)
        assert steps[-1] > before + 100, "the robot stopped moving: a refused pause was obeyed"
        api.put(keys.commands(), encode(command("estop")))  # unstamped: obeyed all the same
        assert wait_exit(actor, 30) == 0
    assert wait_exit(learner, 60) == 0
    robot = read_json(tmp_path / "a0.json")
    assert robot["refused_commands"] == 2 and robot["unverified_estops"] == 1, robot
    counters = read_json(run_dir / "summary.json")["counters"]
    assert counters["transport/rejected/stale_command"] == 1  # the learner refused the replay too
