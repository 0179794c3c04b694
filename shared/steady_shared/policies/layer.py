"""A linear layer of a numpy policy, stored once in the layout both forward passes multiply."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Layer"]


class Layer(NamedTuple):
    """A linear layer as the forward passes multiply it: ``folded`` is ``[[W^T], [b]]`` (``[in + 1,
    out]``, read-only float32), ``wt`` (``W^T``, C-contiguous) and ``b`` are views of it. The batched
    pass uses ``x @ wt + b``; the single-observation pass multiplies ``[h, 1] @ folded`` in one call
    (:mod:`steady_shared.policies.single_step`)."""

    wt: np.ndarray
    b: np.ndarray
    folded: np.ndarray

    @classmethod
    def of(cls, weight: np.ndarray, bias: np.ndarray) -> Layer:
        """The layer of a torch-layout ``weight`` ``[out, in]`` and ``bias`` ``[out]``."""
        out_dim, in_dim = weight.shape
        folded = np.empty((in_dim + 1, out_dim), dtype=np.float32)
        folded[:in_dim] = weight.T
        folded[in_dim] = bias
        folded.flags.writeable = False
        return cls(folded[:in_dim], folded[in_dim], folded)
