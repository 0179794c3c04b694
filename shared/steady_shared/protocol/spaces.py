"""A run's declared spaces: the observation and action boxes a run trains on, fixed before any robot
says hello (the learner's `--spaces`, the api's `spaces` field of a run spec).

Without them the learner takes the spaces of the first hello it accepts (trust on first use, logged);
with them a hello that announces other spaces is refused as `space_mismatch` from the first one on,
so no login can fix a run's spaces for its real robots (issue 15).

JSON form, one box per role; `low` and `high` are a number (every element; needs `shape`) or a
nested list of the box's shape; `"inf"` and `"-inf"` stand for unbounded observation elements:

    {"observation": {"low": -8, "high": 8, "shape": [3]},
     "action": {"low": [-2.0], "high": [2.0]}}
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from steady_shared.protocol.messages import BoxSpace

MAX_SPACE_ELEMENTS = 1 << 16
"""Most elements a declared box may have (a robot's state vector, not an image)."""
ROLES = ("observation", "action")


class SpacesError(ValueError):
    """A spaces declaration that cannot be used; the message names the role and field."""


def action_space_problem(space: BoxSpace) -> str:
    """Why the learner cannot use this action space ("" if it can): every bound must be finite and
    low < high, because actions are rescaled from [low, high] to [-1, 1]."""
    low, high = np.asarray(space.low), np.asarray(space.high)
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        bad = int(np.count_nonzero(~np.isfinite(low)) + np.count_nonzero(~np.isfinite(high)))
        return f"action space has {bad} non-finite bound{'s' if bad != 1 else ''} (SAC needs finite bounds)"
    if (equal := int(np.count_nonzero(low >= high))) > 0:
        return f"action space has low == high at {equal} position{'s' if equal != 1 else ''} (empty range)"
    if low.size == 0:
        return "action space has no dimensions"
    return ""


def _number(value: Any, where: str) -> float:
    if isinstance(value, str) and value in ("inf", "-inf", "+inf"):
        return float(value)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpacesError(f"{where}: bounds must be numbers (or 'inf' / '-inf'), got {value!r}")
    number = float(value)
    if math.isnan(number):
        raise SpacesError(f"{where}: a bound is NaN")
    return number


def _bounds(value: Any, where: str, depth: int = 0) -> Any:
    if isinstance(value, list):
        if depth >= 8:
            raise SpacesError(f"{where}: nested more than 8 deep")
        return [_bounds(item, where, depth + 1) for item in value]
    return _number(value, where)


def _shape(value: Any, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not all(type(d) is int and 0 < d <= MAX_SPACE_ELEMENTS for d in value):
        raise SpacesError(f"{where}.shape must be a list of positive ints, got {value!r}")
    if math.prod(value) > MAX_SPACE_ELEMENTS:
        raise SpacesError(f"{where}.shape {value} has more than {MAX_SPACE_ELEMENTS} elements")
    return tuple(value)


def parse_box(value: Any, where: str) -> BoxSpace:
    """One box from its JSON form (see the module docstring); SpacesError naming `where` otherwise."""
    if (
        not isinstance(value, dict)
        or not {"low", "high"} <= set(value)
        or set(value) - {"low", "high", "shape"}
    ):
        raise SpacesError(f"{where} must be an object with low, high and optionally shape")
    low, high = _bounds(value["low"], f"{where}.low"), _bounds(value["high"], f"{where}.high")
    shape = _shape(value["shape"], where) if "shape" in value else None
    try:
        low_array = np.array(low, dtype=np.float64)
        high_array = np.array(high, dtype=np.float64)
    except ValueError as error:  # ragged lists
        raise SpacesError(f"{where}: bounds are not a rectangular array ({error})") from None
    if shape is None:
        shape = (
            np.broadcast_shapes(low_array.shape, high_array.shape)
            if low_array.ndim or high_array.ndim
            else ()
        )
        if not shape:
            raise SpacesError(f"{where}: scalar bounds need a shape")
    for name, array in (("low", low_array), ("high", high_array)):
        if array.ndim and array.shape != shape:
            raise SpacesError(f"{where}.{name} has shape {list(array.shape)}, not {list(shape)}")
    if math.prod(shape) > MAX_SPACE_ELEMENTS:
        raise SpacesError(f"{where} has more than {MAX_SPACE_ELEMENTS} elements")
    try:
        return BoxSpace.of(np.broadcast_to(low_array, shape), np.broadcast_to(high_array, shape))
    except ValueError as error:
        raise SpacesError(f"{where}: {error}") from None


def _json_bounds(array: np.ndarray) -> Any:
    values = [float(v) for v in array.reshape(-1)]
    if len(set(values)) == 1:
        return values[0] if math.isfinite(values[0]) else str(values[0])
    return np.vectorize(lambda v: float(v) if math.isfinite(v) else str(float(v)), otypes=[object])(
        array
    ).tolist()


def box_json(space: BoxSpace) -> dict[str, Any]:
    """A box's JSON form (uniform bounds as one number with the shape)."""
    return {"low": _json_bounds(space.low), "high": _json_bounds(space.high), "shape": list(space.shape)}


@dataclass(frozen=True)
class RunSpaces:
    """The spaces a run trains on, declared ahead of its robots."""

    observation: BoxSpace
    action: BoxSpace

    @classmethod
    def parse(cls, value: Any) -> RunSpaces:
        """From the JSON form's object; SpacesError naming the field otherwise."""
        if not isinstance(value, dict) or set(value) != set(ROLES):
            raise SpacesError("spaces must be an object with exactly observation and action")
        spaces = cls(parse_box(value["observation"], "observation"), parse_box(value["action"], "action"))
        if problem := action_space_problem(spaces.action):
            raise SpacesError(problem)
        return spaces

    @classmethod
    def load(cls, text: str) -> RunSpaces:
        """From a `--spaces` value: JSON text, or the path of a JSON file."""
        if not text.lstrip().startswith("{"):
            try:
                with open(text, encoding="utf-8") as handle:
                    text = handle.read(1 << 24)
            except OSError as error:
                raise SpacesError(f"cannot read the spaces file {text}: {error}") from None
        try:
            return cls.parse(json.loads(text))
        except ValueError as error:
            if isinstance(error, SpacesError):
                raise
            raise SpacesError(f"spaces are not JSON: {error}") from None

    def to_json(self) -> dict[str, Any]:
        return {"observation": box_json(self.observation), "action": box_json(self.action)}

    def dumps(self) -> str:
        """Compact JSON text (what the api puts on a learner's command line)."""
        return json.dumps(self.to_json(), separators=(",", ":"))

    def differences(self, observation: BoxSpace, action: BoxSpace) -> str:
        """ "" when these are the declared spaces, else what differs (shapes, or bounds)."""
        wrong = [
            f"{role} {list(got.shape)} (declared {list(want.shape)}"
            + (", bounds differ)" if got.shape == want.shape else ")")
            for role, got, want in (
                ("observation", observation, self.observation),
                ("action", action, self.action),
            )
            if got != want
        ]
        return "; ".join(wrong)
