"""Wire constraints of message fields, declared on the fields themselves with ``typing.Annotated``.

Every field of a message class in :mod:`steady_shared.protocol.messages` is declared once, as
``name: Annotated[<python type>, <constraint>] = <default>``, with exactly one constraint below and,
for a field a later schema version added, a :class:`Since`. :mod:`steady_shared.protocol.codec` derives its
decode and encode rules from these declarations (:func:`constraints`); nothing else lists the fields.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Final, Literal, get_type_hints

INT64_MIN: Final[int] = -(2**63)
INT64_MAX: Final[int] = 2**63 - 1
UINT32_MAX: Final[int] = 2**32 - 1


@dataclass(frozen=True, slots=True)
class Int:
    """An int (not a bool) in ``[low, high]``; int64 unless narrower."""

    low: int = INT64_MIN
    high: int = INT64_MAX


@dataclass(frozen=True, slots=True)
class Float:
    """A finite float ``>= low`` (an int or numpy scalar is accepted by ``encode`` and sent as float)."""

    low: float = -math.inf


@dataclass(frozen=True, slots=True)
class Flag:
    """A bool."""


@dataclass(frozen=True, slots=True)
class Text:
    """Any str (at most the codec's ``MAX_STR_LEN`` bytes of UTF-8)."""


@dataclass(frozen=True, slots=True)
class Id:
    """A str matching ``messages.ID_PATTERN``; with ``empty_ok`` also ``""``."""

    empty_ok: bool = False


@dataclass(frozen=True, slots=True)
class OneOf:
    """A str that is one of ``values``; ``noun`` names it in errors (``unknown <noun> 'x'``)."""

    values: frozenset[str]
    noun: str


@dataclass(frozen=True, slots=True)
class Array:
    """A numpy array of ``dtype`` (little-endian float32 or bool); float32 data must be finite.

    ``ndim`` fixes the number of dimensions, ``min_ndim`` bounds it from below. With ``optional`` the
    field may also be ``None`` (msgpack nil on the wire): the field's default, meaning "absent".
    """

    dtype: Literal["float32", "bool"]
    ndim: int | None = None
    min_ndim: int = 0
    optional: bool = False


@dataclass(frozen=True, slots=True)
class Space:
    """A ``BoxSpace``: float32 bounds of equal shape, never NaN, ``low <= high``."""


@dataclass(frozen=True, slots=True)
class ArrayMap:
    """A non-empty map from names to float32 arrays of any shape (finite values)."""


@dataclass(frozen=True, slots=True)
class ValueMap:
    """A map from names to str, int64, finite float or bool values; with ``lists`` also lists of int64."""

    lists: bool


@dataclass(frozen=True, slots=True)
class IntMap:
    """A map from names to int64 ints."""


@dataclass(frozen=True, slots=True)
class FloatMap:
    """A map from names to floats; NaN and infinity allowed (``LearnerStatus.metrics``)."""


Constraint = Int | Float | Flag | Text | Id | OneOf | Array | Space | ArrayMap | ValueMap | IntMap | FloatMap
CONSTRAINTS: Final = (Int, Float, Flag, Text, Id, OneOf, Array, Space, ArrayMap, ValueMap, IntMap, FloatMap)


@dataclass(frozen=True, slots=True)
class Since:
    """The schema version that added the field (a message of an older version does not carry it)."""

    version: int


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """One field as declared: its name, constraint, the version that added it, and its default."""

    name: str
    constraint: Constraint
    since: int | None
    default: Any


def constraints(cls: type) -> list[FieldSpec]:
    """Return the declared fields of the message dataclass ``cls``, in declaration order.

    Raises ``TypeError`` if a field does not carry exactly one constraint.
    """
    hints = get_type_hints(cls, include_extras=True)
    specs = []
    for f in fields(cls):
        metadata = getattr(hints[f.name], "__metadata__", ())
        found = [m for m in metadata if isinstance(m, CONSTRAINTS)]
        if len(found) != 1:
            raise TypeError(f"{cls.__name__}.{f.name} must be Annotated with exactly one wire constraint")
        since = next((m.version for m in metadata if isinstance(m, Since)), None)
        specs.append(FieldSpec(f.name, found[0], since, f.default))
    return specs
