"""A numpy policy's actor network for one observation, the robot's control step (SAC's actor, and
the ``pi`` net of PPO / A2C): preallocated buffers, biases folded into the matrix products, and
``mu`` and the gSDE noise in one product.

An actor evaluates its policy once per control step on a single observation, so the cost is numpy's
per-call overhead (0.5-1 us a call) more than arithmetic: of [400, 300] (HalfCheetah's dims) the
two matrix-vector products are 9 us, each other call about half a microsecond. Three things cut
calls without changing what is computed:

* every hidden layer but the first writes into a buffer one element longer than the layer, whose
  last element is a constant 1; the next layer's weights carry their bias as an extra row, so
  ``[h, 1] @ [[W^T], [b]]`` is ``h @ W^T + b`` in one product (the first layer reads the caller's
  observation and adds its bias apart, since copying the observation into such a buffer would cost
  the call it saves);
* the head is ``[h, 1] @ [[W_mu^T, theta], [b_mu, 0]]``: one product gives ``mu`` and the gSDE
  noise ``h @ theta`` side by side;
* the head keeps the matrix it was last given. An exploration matrix that is read-only and owns its
  memory (what :class:`~steady_shared.exploration.gsde.GSDENoise` hands out) is taken as unchanging,
  so passing the same object again reuses the head; any other matrix is copied in at every call.

The float32 results match the separate products to rounding (the order of the sums differs: a few
ulp of the largest term), which is also how close numpy's products are to torch's.

Not thread-safe: the returned arrays are views into buffers the next call overwrites.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from steady_shared.finite import all_finite
from steady_shared.policies.layer import Layer

__all__ = ["OBS_NOT_FINITE", "SingleStep"]

OBS_NOT_FINITE = "observation contains NaN or inf."
"""The error for an observation with a NaN or an infinity."""


def _with_one(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A float32 buffer of ``n + 1`` whose last element is 1, and the view of its first ``n``."""
    buf = np.empty(n + 1, dtype=np.float32)
    buf[n] = 1.0
    return buf, buf[:n]


class SingleStep:
    """One observation through the hidden layers and the mean head of a policy.

    ``layers`` are the hidden layers (none: the latent is the observation itself);
    ``activation(x, scratch)`` works in place (``relu`` picks a cheaper ReLU); ``mean`` is the head
    ``mu``; ``latent_noise`` says whether the policy's exploration
    matrix reads the latent (gSDE), which :meth:`mean_and_noise` needs. :meth:`latent` checks that
    the observation is finite (the policy checks its shape and dtype first); the policy checks the
    matrix.
    """

    def __init__(
        self,
        layers: Sequence[Layer],
        activation: Callable[[np.ndarray, np.ndarray], None],
        relu: bool,
        mean: Layer,
        *,
        latent_noise: bool,
    ) -> None:
        self._activation = activation
        self._relu = relu
        latent_dim, action_dim = mean.wt.shape
        # a layer: its input, weights (the bias folded in as the last row, after the first layer),
        # output view, ReLU's other operand (zeros: numpy converts a scalar at every call) and the
        # activation's workspace
        self._first: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._rest: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._input_copy = np.empty(0, dtype=np.float32)
        if layers:
            first = layers[0]
            buf, view = _with_one(first.b.shape[0])
            self._first = (first.wt, first.b, view, np.zeros_like(view), np.empty_like(view))
            for layer in layers[1:]:
                prev = buf
                buf, view = _with_one(layer.b.shape[0])
                self._rest.append((prev, layer.folded, view, np.zeros_like(view), np.empty_like(view)))
        else:  # the latent is the observation: copied into a buffer that ends with the constant 1
            buf, view = _with_one(latent_dim)
            self._input_copy = view
        self._head_input = buf
        self._latent = view
        self._mean_head = mean.folded
        self._mean_out = np.empty(action_dim, dtype=np.float32)
        if latent_noise:
            self._fused = np.zeros((latent_dim + 1, 2 * action_dim), dtype=np.float32)
            self._fused[:, :action_dim] = self._mean_head
            self._fused_theta = self._fused[:latent_dim, action_dim:]
            self._fused_out = np.empty(2 * action_dim, dtype=np.float32)
            self._fused_mu = self._fused_out[:action_dim]
            self._fused_noise = self._fused_out[action_dim:]
        self.theta: np.ndarray | None = None
        """The matrix in the head when it may be reused (read-only and owning its memory); not to
        be set from outside."""

    def latent(self, x: np.ndarray) -> np.ndarray:
        """The last hidden layer for observation ``x`` (float32 ``[obs_dim]``): a view the next call
        overwrites. ValueError when ``x`` is not finite, or so large that the first layer
        overflows."""
        if self._first is None:
            if not all_finite(x):
                raise ValueError(OBS_NOT_FINITE)
            self._input_copy[...] = x
            return self._latent
        wt, b, view, zeros, scratch = self._first
        np.dot(x, wt, out=view)
        np.add(view, b, out=view)
        if not math.isfinite(view[0]):
            # a NaN or infinity in x makes every output of the first layer NaN or infinite (the
            # weights are finite, and inf * 0 is NaN), so one element stands for the whole check
            self._raise_not_finite(x)
        if self._relu:
            np.maximum(view, zeros, out=view)
        else:
            self._activation(view, scratch)
        for prev, folded, view, zeros, scratch in self._rest:
            np.dot(prev, folded, out=view)
            if self._relu:
                np.maximum(view, zeros, out=view)
            else:
                self._activation(view, scratch)
        return self._latent

    @staticmethod
    def _raise_not_finite(x: np.ndarray) -> None:
        if not all_finite(x):
            raise ValueError(OBS_NOT_FINITE)
        largest = float(np.abs(x).max())
        raise ValueError(f"observation overflows the policy's first layer (largest magnitude {largest:.3g}).")

    def mean(self) -> np.ndarray:
        """``W_mu h + b_mu`` for the latent of the last :meth:`latent` call (a reused buffer)."""
        return np.dot(self._head_input, self._mean_head, out=self._mean_out)

    def mean_and_noise(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(W_mu h + b_mu, h @ theta)`` for the latent of the last :meth:`latent` call, from one
        product (views of a reused buffer). ``theta`` is float32 ``[noise_dim, action_dim]``."""
        if theta is not self.theta:
            self._fused_theta[...] = theta
            self.theta = theta if not theta.flags.writeable and theta.base is None else None
        np.dot(self._head_input, self._fused, out=self._fused_out)
        return self._fused_mu, self._fused_noise
