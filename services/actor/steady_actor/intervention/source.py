"""The intervention seam: what a source is, and how `--intervene SPEC` names one.

A source is any object with ``action(obs, step) -> np.ndarray | None``: called once per training step
with the raw observation and the step's index in its episode, it must return at once. An array is
the action to apply instead of the policy's (env units, the action space's shape; values beyond the
bounds are clipped, a non-finite one holds the safe action like any unsafe input); None lets the
policy act. ``start_episode()`` and ``close()`` are optional.

Specs: ``terminal`` (type actions at the terminal, `terminal.py`) or ``MODULE:NAME`` (a function or
callable object ``(obs, step) -> action | None``, `scripted.py`; ``steady_actor.intervention.experts``
has some).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from steady_shared.finite import all_finite


class InterventionSource(Protocol):
    """Something that may command the robot instead of the policy (see the module docstring)."""

    def action(self, obs: np.ndarray, step: int) -> np.ndarray | None: ...


def make_source(spec: str, low: np.ndarray, high: np.ndarray) -> InterventionSource:
    """The source `spec` names, for an action space ``[low, high]`` (ValueError: no such source)."""
    if spec == "terminal":
        from steady_actor.intervention.terminal import TerminalSource

        return TerminalSource(low, high)
    if ":" in spec:
        from steady_actor.intervention.scripted import ScriptedSource

        return ScriptedSource.load(spec)
    raise ValueError(
        f"--intervene: unknown source {spec!r} (expected 'terminal' or MODULE:NAME of a function "
        "(obs, step) -> action or None)"
    )


def checked_command(chosen: object, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """A source's answer as the action to apply: float32, clipped into ``[low, high]``; ValueError
    when it is not finite or not of the action's shape (unsafe input for the caller to handle)."""
    action = np.asarray(chosen, dtype=np.float32)
    if action.shape != low.shape or not all_finite(action):
        raise ValueError(
            f"the intervention source's action is not finite or has shape {list(action.shape)}, "
            f"not {list(low.shape)}"
        )
    return np.clip(action, low, high)


def start_episode(source: InterventionSource) -> None:
    """Tell `source` an episode starts, if it wants to know."""
    hook = getattr(source, "start_episode", None)
    if callable(hook):
        hook()


def close(source: InterventionSource) -> None:
    """Close `source`, if it has anything to close."""
    hook = getattr(source, "close", None)
    if callable(hook):
        hook()
