"""A deployable policy (`steady_shared.policy_file`) as an ONNX model: `steady export RUN --format onnx`.

The graph computes SB3's `predict(obs, deterministic=True)` from the same arrays the numpy actor uses,
with no torch: input `obs` float32 `[batch, obs_dim]` (any batch), output `action` float32
`[batch, action_dim]`, in env units. SAC and TD3: the run's frozen observation normalization when it
had one (`clip((obs - mean) / sqrt(var + eps))`), the latent MLP, `mu` (Hardtanh-clipped when
`clip_mean` > 0), tanh, rescaled to the action bounds. PPO and A2C: the policy MLP and `mu`, then
tanh and the rescale with `squash_output`, else a clip to the bounds. Opset 17 (ONNX Runtime 1.12 or
newer); every activation of the numpy policies (relu, tanh, elu, leaky_relu, silu, gelu). Needs the
`onnx` package (`pip install onnx`); running the file needs only ONNX Runtime, in any language.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from steady_shared.policies.actor_critic import ActorCriticConfig
from steady_shared.policies.obs_normalization import split_normalization
from steady_shared.policies.sac_actor import PolicyConfig
from steady_shared.policy_file import PolicyFile
from steady_shared.protocol.messages import ON_POLICY_ALGORITHMS

OPSET = 17
INPUT, OUTPUT = "obs", "action"


class _Graph:
    def __init__(self) -> None:
        from onnx import helper, numpy_helper

        self.helper, self.numpy_helper = helper, numpy_helper
        self.nodes: list[Any] = []
        self.initializers: list[Any] = []
        self._count = 0

    def name(self, base: str) -> str:
        self._count += 1
        return f"{base}_{self._count}"

    def const(self, base: str, value: np.ndarray) -> str:
        name = self.name(base)
        self.initializers.append(self.numpy_helper.from_array(np.asarray(value, np.float32), name))
        return name

    def op(self, kind: str, *inputs: str, **attributes: Any) -> str:
        out = self.name(kind.lower())
        self.nodes.append(self.helper.make_node(kind, list(inputs), [out], **attributes))
        return out

    def dense(self, x: str, weight: np.ndarray, bias: np.ndarray, base: str) -> str:
        """x @ weight.T + bias (torch's [out, in] layout)."""
        product = self.op("MatMul", x, self.const(f"{base}_w", np.ascontiguousarray(weight.T)))
        return self.op("Add", product, self.const(f"{base}_b", bias))

    def activation(self, kind: str, x: str) -> str:
        if kind == "relu":
            return self.op("Relu", x)
        if kind == "tanh":
            return self.op("Tanh", x)
        if kind == "elu":
            return self.op("Elu", x, alpha=1.0)
        if kind == "leaky_relu":
            return self.op("LeakyRelu", x, alpha=0.01)
        if kind == "silu":
            return self.op("Mul", x, self.op("Sigmoid", x))
        if kind == "gelu":  # exact erf form: 0.5 x (1 + erf(x / sqrt 2))
            erf = self.op("Erf", self.op("Mul", x, self.const("inv_sqrt2", np.array(math.sqrt(0.5)))))
            one_plus = self.op("Add", erf, self.const("one", np.array(1.0)))
            return self.op("Mul", self.op("Mul", x, one_plus), self.const("half", np.array(0.5)))
        raise ValueError(f"no ONNX form for activation {kind!r}")

    def clip(self, x: str, low: np.ndarray, high: np.ndarray) -> str:
        """Element-wise min/max (bounds per element, unlike Clip's scalars)."""
        return self.op("Min", self.op("Max", x, self.const("low", low)), self.const("high", high))

    def rescale(self, squashed: str, low: np.ndarray, high: np.ndarray) -> str:
        """low + 0.5 * (a + 1) * (high - low), in the numpy policy's order of operations."""
        plus_one = self.op("Add", squashed, self.const("one", np.array(1.0)))
        half = self.op("Mul", plus_one, self.const("half", np.array(0.5)))
        scaled = self.op("Mul", half, self.const("range", (high - low).astype(np.float32)))
        return self.op("Add", scaled, self.const("low", low))


def to_onnx(policy: PolicyFile) -> bytes:
    """The ONNX model (serialized) of `policy`'s deterministic action; ValueError for a policy this
    cannot express."""
    from onnx import TensorProto, checker, helper

    weights = policy.weights
    obs_dim, action_dim = policy.observation_space.shape[0], policy.action_space.shape[0]
    normalizer, arrays, config = split_normalization(weights.arrays, weights.config, obs_dim)
    low = policy.action_space.low.astype(np.float32)
    high = policy.action_space.high.astype(np.float32)
    graph = _Graph()
    x = INPUT
    if normalizer is not None:
        scale = np.sqrt(normalizer.var.astype(np.float64) + normalizer.epsilon)
        centred = graph.op("Sub", x, graph.const("obs_mean", normalizer.mean))
        x = graph.op("Div", centred, graph.const("obs_scale", scale))
        bound = np.full(obs_dim, normalizer.clip, np.float32)
        x = graph.clip(x, -bound, bound)
    on_policy = policy.algorithm in ON_POLICY_ALGORITHMS
    if on_policy:
        ac = ActorCriticConfig.from_dict(config)
        activation, prefix, sizes, squash, clip_mean = ac.activation, "pi", ac.pi_arch, ac.squash_output, 0.0
    else:
        sac = PolicyConfig.from_dict(config)
        activation, prefix, sizes, squash, clip_mean = (
            sac.activation,
            "latent",
            sac.net_arch,
            True,
            sac.clip_mean,
        )
    for i in range(len(sizes)):
        x = graph.activation(
            activation,
            graph.dense(x, arrays[f"{prefix}.{i}.weight"], arrays[f"{prefix}.{i}.bias"], f"{prefix}{i}"),
        )
    mu = graph.dense(x, arrays["mu.weight"], arrays["mu.bias"], "mu")
    if clip_mean > 0:
        bound = np.full(action_dim, clip_mean, np.float32)
        mu = graph.clip(mu, -bound, bound)
    action = graph.rescale(graph.op("Tanh", mu), low, high) if squash else graph.clip(mu, low, high)
    graph.nodes.append(helper.make_node("Identity", [action], [OUTPUT]))
    model = helper.make_model(
        helper.make_graph(
            graph.nodes,
            f"steady_{policy.algorithm}_policy_v{weights.version}",
            [helper.make_tensor_value_info(INPUT, TensorProto.FLOAT, ["batch", obs_dim])],
            [helper.make_tensor_value_info(OUTPUT, TensorProto.FLOAT, ["batch", action_dim])],
            graph.initializers,
        ),
        opset_imports=[helper.make_opsetid("", OPSET)],
        producer_name="steady",
        doc_string=(
            f"SB3 {policy.algorithm} deterministic action, weights version {weights.version} "
            f"({weights.num_timesteps} steps trained): obs [batch, {obs_dim}] -> action [batch, {action_dim}]"
        ),
    )
    model.ir_version = 8  # readable by ONNX Runtime 1.12 and newer
    checker.check_model(model)
    return bytes(model.SerializeToString())
