"""A source backed by a Python function: ``--intervene MODULE:NAME``.

NAME is a function or callable object ``(obs, step) -> action | None`` (see `source.py`), imported
from MODULE when the actor starts; an object's own ``start_episode()`` is called at each reset.
Tests and simulations use it to stand in for a person (a scripted expert that catches the robot in
some states); on a real robot it can wrap a teleoperation driver (a gamepad or leader-arm reader
that keeps its latest command in memory and returns it).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

import numpy as np

Controller = Callable[[np.ndarray, int], "np.ndarray | None"]


class ScriptedSource:
    """Asks `controller` at every step."""

    def __init__(self, controller: Controller, name: str = "") -> None:
        self.controller = controller
        self.name = name or getattr(controller, "__name__", type(controller).__name__)

    @classmethod
    def load(cls, spec: str) -> ScriptedSource:
        """The source of ``MODULE:NAME`` (ValueError naming what could not be found)."""
        module_name, _, attr = spec.partition(":")
        if not module_name or not attr:
            raise ValueError(f"--intervene {spec!r}: expected MODULE:NAME")
        try:
            module = importlib.import_module(module_name)
        except ImportError as error:
            raise ValueError(f"--intervene {spec!r}: cannot import {module_name}: {error}") from None
        controller = getattr(module, attr, None)
        if not callable(controller):
            raise ValueError(f"--intervene {spec!r}: {module_name} has no callable {attr!r}")
        return cls(controller, spec)

    def start_episode(self) -> None:
        """Tell the controller an episode starts, if it has a `start_episode` of its own."""
        hook = getattr(self.controller, "start_episode", None)
        if callable(hook):
            hook()

    def action(self, obs: np.ndarray, step: int) -> np.ndarray | None:
        chosen = self.controller(obs, step)
        return None if chosen is None else np.asarray(chosen, dtype=np.float32)
