"""Deep copies of torch state (a module's or an optimizer's state_dict), for the training guards'
last good state."""

from __future__ import annotations

import copy
from typing import Any

import torch


def clone_state(state: Any) -> Any:
    """A deep copy of a state_dict (tensors cloned, detached)."""
    if isinstance(state, torch.Tensor):
        return state.detach().clone()
    if isinstance(state, dict):
        return {key: clone_state(value) for key, value in state.items()}
    if isinstance(state, list | tuple):
        return type(state)(clone_state(value) for value in state)
    return copy.copy(state)
