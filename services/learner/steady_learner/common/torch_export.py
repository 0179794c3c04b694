"""Torch modules and tensors as the numpy policies read them: activation names and float32 copies.
Used by both exports (`sac.export`, `on_policy.export`)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn


def activation_name(module: nn.Module) -> str:
    """Name (as in :data:`steady_shared.policies.base.SUPPORTED_ACTIVATIONS`) of a torch
    activation module.

    Only the exact classes with the parameters the numpy policy implements are accepted:
    ``ReLU``, ``Tanh``, ``ELU(alpha=1)``, ``LeakyReLU(negative_slope=0.01)``, ``SiLU`` and
    ``GELU(approximate="none")``.  Subclasses are refused because they may override ``forward``.
    """
    if type(module) is nn.ReLU:
        return "relu"
    if type(module) is nn.Tanh:
        return "tanh"
    if type(module) is nn.SiLU:
        return "silu"
    if type(module) is nn.ELU:
        if float(module.alpha) != 1.0:
            raise ValueError(
                f"ELU with alpha={module.alpha} is not supported by the numpy policy (only alpha=1)."
            )
        return "elu"
    if type(module) is nn.LeakyReLU:
        if float(module.negative_slope) != 0.01:
            raise ValueError(
                f"LeakyReLU with negative_slope={module.negative_slope} is not supported "
                "by the numpy policy (only 0.01)."
            )
        return "leaky_relu"
    if type(module) is nn.GELU:
        if module.approximate != "none":
            raise ValueError(
                "GELU(approximate='tanh') is not supported by the numpy policy (only the erf form)."
            )
        return "gelu"
    raise ValueError(
        f"activation {type(module).__name__} is not supported by the numpy policy; "
        "use ReLU, Tanh, ELU, LeakyReLU, SiLU or GELU."
    )


def tensor_array(t: torch.Tensor) -> np.ndarray:
    """A detached float32 numpy copy of ``t``, safe to ship while training goes on."""
    arr: np.ndarray = t.detach().cpu().to(torch.float32).numpy().copy()
    return arr
