"""Issue 16: a deployable policy. The policy file the learner writes (steady_shared.policy_file) runs
with numpy alone and, converted to ONNX (steady_cli.onnx_export), in ONNX Runtime; both match SB3's
own `predict(obs, deterministic=True)` to 1e-5 for SAC (gSDE and Gaussian, a Hardtanh-clipped mean),
TD3, and PPO / A2C (squashed gSDE and a clipped Gaussian), with and without observation normalization."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import A2C, PPO, SAC, TD3
from steady_actor.control.weights import build_policy
from steady_learner.on_policy.export import export_actor_critic
from steady_learner.sac.export import export_actor
from steady_learner.td3.export import export_td3_actor
from steady_learner.td3.policy import GSDETD3Policy
from steady_shared.policies.obs_normalization import ObsNormalizer
from steady_shared.policies.sac_actor import SACActorPolicy
from steady_shared.policy_file import PolicyFile
from steady_shared.protocol.messages import BoxSpace, PolicyWeights

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")
from steady_cli.onnx_export import to_onnx  # noqa: E402

ENV = "MountainCarContinuous-v0"  # observation bounds that differ per element, action bounds [-1, 1]
ON = {"n_steps": 16, "batch_size": 16}
SDE = {"use_sde": True}
nn = torch.nn


def net(*arch: int, **policy_kwargs: Any) -> dict[str, Any]:
    return {"net_arch": list(arch), **policy_kwargs}


CASES: dict[str, tuple[type[Any], Any, dict[str, Any]]] = {
    "sac-gsde": (SAC, "MlpPolicy", {"use_sde": True, "policy_kwargs": net(32, 16, log_std_init=-1.0)}),
    "sac-gaussian": (SAC, "MlpPolicy", {"policy_kwargs": net(32, activation_fn=nn.Tanh)}),
    "sac-clip-elu": (
        SAC, "MlpPolicy", {"use_sde": True, "policy_kwargs": net(16, 16, activation_fn=nn.ELU, clip_mean=0.5)}
    ),
    "td3-gsde": (TD3, GSDETD3Policy, {"policy_kwargs": net(32, 32, use_sde=True)}),
    "td3": (TD3, GSDETD3Policy, {"policy_kwargs": net(32)}),
    "ppo-squash-gsde": (PPO, "MlpPolicy", {**SDE, **ON, "policy_kwargs": net(32, squash_output=True)}),
    "ppo-gaussian-silu": (PPO, "MlpPolicy", {**ON, "policy_kwargs": net(16, 16, activation_fn=nn.SiLU)}),
    "a2c-gelu": (A2C, "MlpPolicy", {"n_steps": 5, "policy_kwargs": net(16, activation_fn=nn.GELU)}),
}  # fmt: skip


def _model(case: str) -> Any:
    algorithm, policy, kwargs = CASES[case]
    model = algorithm(policy, gym.make(ENV), seed=3, device="cpu", **kwargs)
    with torch.no_grad():  # weights away from their initialisation (a trained policy's are)
        for parameter in model.policy.parameters():
            parameter.add_(torch.randn_like(parameter) * 0.3)
    return model


def _policy_file(case: str, model: Any, normalizer: ObsNormalizer | None) -> PolicyFile:
    algorithm = case.split("-")[0]
    if algorithm in ("ppo", "a2c"):
        arrays, config = export_actor_critic(model)
    elif algorithm == "td3":
        arrays, config = export_td3_actor(model)
    else:
        arrays, config = export_actor(model)
    arrays, wire_config = dict(arrays), config.to_dict()
    if normalizer is not None:
        arrays |= normalizer.arrays()
        wire_config |= normalizer.config()
    weights = PolicyWeights(
        run_id="r", version=7, num_timesteps=1234, n_updates=99, arrays=arrays, config=wire_config
    )
    space = model.observation_space
    return PolicyFile(
        algorithm,
        BoxSpace.of(space.low, space.high),
        BoxSpace.of(model.action_space.low, model.action_space.high),
        weights,
    )


@pytest.mark.parametrize("normalized", [False, True], ids=["raw", "normalized"])
@pytest.mark.parametrize("case", list(CASES))
def test_numpy_and_onnx_match_sb3s_deterministic_action(case: str, normalized: bool, tmp_path: Any) -> None:
    model = _model(case)
    rng = np.random.default_rng(11)
    space = model.observation_space
    obs = rng.uniform(space.low, space.high, size=(64, space.shape[0])).astype(np.float32)
    normalizer = (
        ObsNormalizer(np.array([-0.3, 0.01], np.float32), np.array([0.2, 4e-4], np.float32), 10.0, 1e-8)
        if normalized
        else None
    )
    policy_file = _policy_file(case, model, normalizer)
    again = PolicyFile.read(policy_file.write(tmp_path / "policy.steady"))  # the file round-trips
    model_input = obs if normalizer is None else normalizer(obs)
    expected, _ = model.predict(
        model_input, deterministic=True
    )  # SB3's own action, normalization applied first
    ready = build_policy(
        again.weights,
        again.algorithm,
        again.action_space.low,
        again.action_space.high,
        obs_dim=2,
        action_dim=1,
    )
    x = obs if ready.normalizer is None else ready.normalizer(obs)
    numpy_action = (
        ready.policy.deterministic_action(x)
        if isinstance(ready.policy, SACActorPolicy)
        else ready.policy.predict_deterministic(x)
    )
    session = ort.InferenceSession(to_onnx(again), providers=["CPUExecutionProvider"])
    (onnx_action,) = session.run(["action"], {"obs": obs})
    np.testing.assert_allclose(numpy_action, expected, rtol=0, atol=1e-5)
    np.testing.assert_allclose(onnx_action, expected, rtol=0, atol=1e-5)
    (single,) = session.run(["action"], {"obs": obs[:1]})  # any batch size, one included
    np.testing.assert_allclose(single, expected[:1], rtol=0, atol=1e-5)


@pytest.mark.process  # steady-actor --policy in a process of its own
def test_the_onnx_file_runs_on_the_robot_and_acts_as_the_numpy_one(tmp_path: Any) -> None:
    """steady-actor --policy FILE.onnx --deterministic: ONNX Runtime (the robot's [onnx] extra) acts as
    the .steady file does, in a process without torch; an env of other sizes is refused."""
    import json
    import subprocess
    import sys

    from steady_actor import deploy

    policy_file = _policy_file("sac-gsde", _model("sac-gsde"), None)
    onnx_path = tmp_path / "policy.onnx"
    onnx_path.write_bytes(to_onnx(policy_file))
    env = gym.make(ENV)
    numpy_act, onnx_act = deploy.policy_actor(policy_file), deploy.onnx_actor(onnx_path, env)
    rng = np.random.default_rng(2)
    for obs in rng.uniform(env.observation_space.low, env.observation_space.high, (32, 2)).astype(np.float32):
        np.testing.assert_allclose(onnx_act(obs), numpy_act(obs), rtol=0, atol=1e-5)
    summary_file = tmp_path / "onnx.json"
    done = subprocess.run(
        [
            *(sys.executable, "-m", "steady_actor.main", "--policy", str(onnx_path), "--deterministic"),
            *("--env", ENV, "--max-steps", "120", "--summary-file", str(summary_file)),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(summary_file.read_text())
    assert summary["steps"] == 120 and summary["format"] == "onnx" and summary["heavy_modules_loaded"] == []
    with pytest.raises(ValueError, match=r"sizes are \(2, 1\), the env's \(observation, action\) \(3, 1\)"):
        deploy.onnx_actor(onnx_path, gym.make("Pendulum-v1"))
