"""Value parsers for hyperparameters written as the RL Zoo writes them (torch-free).

Each parser takes a raw value (from YAML, JSON or a ``key=value`` override) and returns it typed, or
raises ValueError saying what was wrong; :class:`HyperparamError` then names the key. Integral floats
(``!!float 1e6``) become ints, booleans are never numbers, strings are never read as numbers, and
``dict(...)`` strings are read with ``ast`` (never evaluated). Used by the SAC declaration
(:mod:`steady_shared.params.sac`), the PPO/A2C one (:mod:`steady_shared.params.on_policy`) and
``normalize`` (:mod:`steady_shared.params.normalize`).
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Callable
from typing import Any

__all__ = [
    "NUMBER",
    "HyperparamError",
    "boolean",
    "finite",
    "integer",
    "is_number",
    "mapping_from_text",
    "optional",
    "real",
    "schedule",
    "schedule_up_to",
]

NUMBER = r"[0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?"
"""A non-negative decimal number as a regex (the x of ``lin_<x>`` and ``auto_<x>``)."""


class HyperparamError(ValueError):
    """A hyperparameter was unknown or had a value the algorithm cannot use; the message names the key."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"{key}: {message}")


def is_number(value: Any) -> bool:
    """An int or float that is not a bool."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def finite(value: Any) -> float:
    """A finite number as a float."""
    if not is_number(value):
        raise ValueError(f"expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"must be finite, got {value!r}")
    return float(value)


def _int(value: Any) -> int:
    if not is_number(value):
        raise ValueError(f"expected an integer, got {value!r}")
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        raise ValueError(f"expected an integer, got {value!r}")
    return int(value)


def integer(low: int, high: int, *, minus_one: bool = False) -> Callable[[Any], int]:
    """An int in [low, high] (or -1 when `minus_one`); an integral float (1e6) becomes an int."""
    allowed = f"-1 or {low}..{high}" if minus_one else f"{low}..{high}"

    def parse(value: Any) -> int:
        number = _int(value)
        if not (low <= number <= high or (minus_one and number == -1)):
            raise ValueError(f"must be {allowed}, got {value!r}")
        return number

    return parse


def real(low: float, high: float, *, low_open: bool = False) -> Callable[[Any], float]:
    """A finite float in [low, high] ((low, high] when `low_open`)."""

    def parse(value: Any) -> float:
        number = finite(value)
        if not ((low < number if low_open else low <= number) and number <= high):
            raise ValueError(f"must be in {'(' if low_open else '['}{low:g}, {high:g}], got {value!r}")
        return number

    return parse


def boolean(value: Any) -> bool:
    """true or false (never 0/1 or a string)."""
    if not isinstance(value, bool):
        raise ValueError(f"expected true or false, got {value!r}")
    return value


def optional(parse: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """`parse`, or None (YAML's null) left as None."""

    def parse_or_none(value: Any) -> Any:
        return None if value is None else parse(value)

    return parse_or_none


def schedule(value: Any) -> float | str:
    """A number > 0, or the Zoo's linear schedule ``lin_<x>`` (x > 0), kept as its string."""
    if isinstance(value, str):
        if not re.fullmatch(f"lin_{NUMBER}", value) or float(value[4:]) <= 0:
            raise ValueError(f"expected a number > 0 or lin_<x> with x > 0, got {value!r}")
        return value
    number = finite(value)
    if number <= 0:
        raise ValueError(f"must be > 0, got {value!r}")
    return number


def schedule_up_to(high: float) -> Callable[[Any], float | str]:
    """:func:`schedule` with the number (or the x of ``lin_<x>``) at most `high`."""

    def parse(value: Any) -> float | str:
        typed = schedule(value)
        start = float(typed[4:]) if isinstance(typed, str) else typed
        if start > high:
            raise ValueError(f"must be at most {high:g}, got {value!r}")
        return typed

    return parse


def mapping_from_text(text: str) -> dict[str, Any]:
    """The mapping of a Zoo string such as ``"dict(net_arch=[64], activation_fn=nn.ReLU)"`` or
    ``"{'norm_obs': False}"``: literals only, ``nn.Name`` kept as its string name."""
    if len(text) > 10_000:
        raise ValueError(f"too long ({len(text)} characters)")
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError as error:
        raise ValueError(f"cannot parse {text!r}: {error.msg}") from None
    if _is_dict_call(tree) or isinstance(tree, ast.Dict):
        literal = _literal_or_activation(tree)
        if isinstance(literal, dict):
            return literal
    raise ValueError(f"expected dict(...) or a {{...}} mapping, got {text!r}")


def _is_dict_call(node: ast.expr) -> bool:
    return isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict"


def _literal_or_activation(node: ast.expr) -> Any:
    """A literal, ``dict(key=...)`` of those, or an activation written as ``nn.Name`` (kept as its
    string name)."""
    if isinstance(node, ast.Call) and _is_dict_call(node):
        if node.args or any(kw.arg is None for kw in node.keywords):
            raise ValueError("dict(...) takes keyword arguments only")
        return {str(kw.arg): _literal_or_activation(kw.value) for kw in node.keywords}
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "nn":
        return f"nn.{node.attr}"
    try:
        return ast.literal_eval(node)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        raise ValueError(f"{ast.unparse(node)!r} is not a literal value") from None
