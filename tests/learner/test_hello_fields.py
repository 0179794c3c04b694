"""The hello reply takes its algorithm fields from the run's `Algorithm`: a SAC reply keeps the
version-2/3 defaults, an on-policy run tells `algorithm` and `rollout_steps`, a refusal leaves them at
their defaults (so an old actor reads it), and an on-policy run refuses actors older than protocol 4."""

from pathlib import Path
from typing import Any

import numpy as np
from steady_learner.intake.ingest import Admission
from steady_learner.sac.algorithm import SACAlgorithm
from steady_learner.service import Learner
from steady_learner.settings import LearnerSettings
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.sac import SACParams
from steady_shared.protocol.codec import encode
from steady_shared.protocol.messages import ActorHello, BoxSpace
from steady_shared.zenoh.session import ZenohSettings

OBS = BoxSpace.of(np.full(3, -1.0, np.float32), np.full(3, 1.0, np.float32))
ACT = BoxSpace.of(np.full(1, -2.0, np.float32), np.full(1, 2.0, np.float32))


class OnPolicyFields(SACAlgorithm):
    """SAC with an on-policy name and hello fields: only what the Learner reads from the seam here."""

    name = "ppo"

    def hello_fields(self) -> dict[str, Any]:
        return {**super().hello_fields(), "algorithm": "ppo", "rollout_steps": 8, "learning_starts": 0}


def learner(tmp_path: Path, algorithm: str = "sac") -> Learner:
    settings = LearnerSettings(run_id="r", run_dir=tmp_path, zenoh=ZenohSettings(), algorithm=algorithm)
    exploration = Exploration.parse("gsde")
    kind = OnPolicyFields if algorithm == "ppo" else SACAlgorithm
    return Learner(settings, kind(settings, SACParams.from_zoo({}), exploration), exploration)


def hello(protocol: int = 0) -> ActorHello:
    return ActorHello(
        run_id="r",
        actor_id="a0",
        observation_space=OBS,
        action_space=ACT,
        control_hz=0.0,
        exploration="auto",
        sde_sample_freq=0,
        seed=1,
        incarnation=5,
        protocol=protocol,
    )


def test_a_sac_reply_keeps_the_defaults(tmp_path: Path) -> None:
    reply = learner(tmp_path)._hello_reply(Admission(hello(), ""))
    assert (reply.algorithm, reply.rollout_steps, reply.learning_starts) == ("sac", 0, 100)


def test_an_on_policy_reply_tells_the_algorithm_and_rollout_steps(tmp_path: Path) -> None:
    run = learner(tmp_path, "ppo")
    reply = run._hello_reply(Admission(hello(4), ""))
    assert reply.accepted and (reply.algorithm, reply.rollout_steps) == ("ppo", 8)
    refused = run._hello_reply(Admission(hello(4), "no room"))
    assert not refused.accepted and (refused.algorithm, refused.rollout_steps) == ("sac", 0)


def test_an_on_policy_run_refuses_an_actor_older_than_protocol_4(tmp_path: Path) -> None:
    run = learner(tmp_path, "ppo")
    old = run.ingest.admit(encode(hello(0)))
    assert "the actor must speak protocol version 4" in old.reason
    assert run.ingest.counter_values()["transport/rejected/algorithm_mismatch"] == 1
    assert run.ingest.admit(encode(hello(4))).reason == ""
    assert learner(tmp_path / "sac").ingest.admit(encode(hello(0))).reason == ""
