"""The robot side never loads torch, stable-baselines3 or FastAPI (checked in a fresh interpreter;
the end-to-end tests also check the running actor's own `heavy_modules_loaded`)."""

import subprocess
import sys

import pytest

ROBOT_MODULES = [
    "steady_actor.main",
    "steady_actor.control.sac_loop",
    "steady_actor.control.rollout_loop",
    "steady_actor.control.rollout_noise",
    "steady_actor.control.safety",
    "steady_actor.control.weights",
    "steady_actor.transport.link",
    "steady_actor.envs.build",
    "steady_actor.control.timing",
    "steady_actor.transport.batching",
    "steady_actor.control.explorers",
    "steady_actor.envs.wrappers",
    "steady_actor.register",
    "steady_actor.control.realtime",
    "steady_shared.protocol.codec",
    "steady_shared.protocol.messages",
    "steady_shared.protocol.keys",
    "steady_shared.policies.sac_actor",
    "steady_shared.exploration.gsde",
    "steady_shared.policies.actor_critic",
    "steady_shared.policies.obs_normalization",
    "steady_shared.continuity",
    "steady_shared.exploration.strategies",
    "steady_shared.exploration.ou",
    "steady_shared.exploration.lowpass",
    "steady_shared.exploration.param_noise",
    "steady_shared.zenoh.session",
]


@pytest.mark.process
def test_importing_the_actor_loads_no_training_stack() -> None:
    code = (
        f"import importlib, sys\nfor m in {ROBOT_MODULES!r}: importlib.import_module(m)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
        "{'torch', 'stable_baselines3', 'fastapi', 'sqlalchemy', 'steady_learner', 'scipy', 'httpx'}))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert result.stdout.strip() == "[]", result.stdout + result.stderr
