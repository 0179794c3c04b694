"""msgpack encoding and strict validation of Steady's messages.

Wire format (see ``docs/protocol.md``): one msgpack map per message, ``{"v": <schema version>, "type":
"<snake_case name>", <field>: <value>, ...}``. A numpy array is a map ``{"dtype": "<f4" | "|b1",
"shape": [int, ...], "data": <bin: raw little-endian C-order bytes>}``; a :class:`BoxSpace` is a map
``{"low": <array>, "high": <array>}``. Nothing is pickled.

``decode`` never trusts its input: every problem raises :class:`ProtocolError`, whose ``kind`` says
what sort of problem it was, and nothing else ever escapes it. It reads schema versions
:data:`OLDEST_SCHEMA_VERSION` to :data:`SCHEMA_VERSION`; ``encode`` writes the lowest version that
carries the message (see :mod:`steady_shared.protocol.messages`). Both take their rules from the field
declarations of :mod:`steady_shared.protocol.messages` (constraints of
:mod:`steady_shared.protocol.schema`); ``encode`` checks the message's own values, so a message it
returns is one ``decode`` accepts (given the same
``max_bytes``) without being decoded again.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Set
from dataclasses import dataclass
from typing import Any, Final, Literal, TypeVar, cast, get_args, overload

import msgpack
import numpy as np

from steady_shared.finite import all_finite
from steady_shared.protocol.messages import (
    ID_PATTERN,
    MESSAGE_TYPES,
    OLDEST_SCHEMA_VERSION,
    ON_POLICY_ALGORITHMS,
    SCHEMA_VERSION,
    TYPE_NAMES,
    TYPE_SINCE,
    ActorHello,
    BatchAck,
    BoxSpace,
    Command,
    Credit,
    EpisodeReport,
    HelloReply,
    LearnerStatus,
    Message,
    PolicyWeights,
    TransitionBatch,
    is_valid_id,
)
from steady_shared.protocol.schema import (
    INT64_MAX,
    INT64_MIN,
    UINT32_MAX,
    Array,
    ArrayMap,
    Constraint,
    Flag,
    Float,
    FloatMap,
    Id,
    Int,
    IntMap,
    OneOf,
    Space,
    Text,
    ValueMap,
    constraints,
)

DEFAULT_MAX_BYTES: Final[int] = 8 * 1024 * 1024
"""Largest encoded message ``decode`` accepts by default (8 MiB)."""

MAX_STR_LEN: Final[int] = 65536
"""Longest msgpack str accepted anywhere in a message."""
MAX_CONTAINER_LEN: Final[int] = 4096
"""Most entries in any msgpack array or map (shape lists, config lists, weight and config maps)."""
MAX_NDIM: Final[int] = 32
"""Most dimensions of an encoded array."""
MAX_DIM: Final[int] = 2**31 - 1
"""Largest length of one array dimension."""
MAX_ELEMENTS: Final[int] = 2**31 - 1
"""Largest product of an array's dimensions, zero-length ones counted as 1 (numpy refuses shapes whose
nonzero dimensions overflow its index type even when the array is empty)."""
MAX_NAME_LEN: Final[int] = 256
"""Longest key of ``PolicyWeights.arrays``/``config`` and ``LearnerStatus.counters``/``metrics``."""


ErrorKind = Literal[
    "malformed",
    "schema_version",
    "unknown_type",
    "field",
    "dtype",
    "shape",
    "non_finite",
    "oversized",
    "space_mismatch",
]
ERROR_KINDS: Final[frozenset[str]] = frozenset(get_args(ErrorKind))
"""Every value :attr:`ProtocolError.kind` can take."""


class ProtocolError(ValueError):
    """A message that breaks the protocol.

    ``str(error)`` says what was wrong and where, e.g. ``"transition_batch.rewards: 2 non-finite
    values"``. ``kind`` is a short machine-readable category (one of :data:`ERROR_KINDS`) so that a
    receiver can count rejections:

    - ``malformed``: not bytes, not msgpack, or the top level is not a map
    - ``schema_version``: ``"v"`` missing, not an int, or outside :data:`OLDEST_SCHEMA_VERSION` ..
      :data:`SCHEMA_VERSION`, or a field or message type that the message's version does not have
    - ``unknown_type``: ``"type"`` missing or unknown, or not the type the caller expected
    - ``field``: a missing or unknown field, a wrong Python type, a value out of range, a bad id
    - ``dtype``: an array with the wrong dtype (or bool bytes other than 0 and 1)
    - ``shape``: a bad shape list, data length not matching the shape, inconsistent batch sizes
    - ``non_finite``: NaN or infinity where finite values are required
    - ``oversized``: the message exceeds the byte limit
    - ``space_mismatch``: a batch that does not fit the actor's declared spaces
    """

    kind: ErrorKind

    def __init__(self, kind: ErrorKind, message: str) -> None:
        if kind not in ERROR_KINDS:
            raise ValueError(f"unknown ProtocolError kind {kind!r}")
        super().__init__(message)
        self.kind = kind

    def __reduce__(self) -> tuple[type[ProtocolError], tuple[str, str]]:
        return (type(self), (self.kind, str(self)))


_MISSING: Final = object()
_ENVELOPE: Final = frozenset({"v", "type"})
_ARRAY_KEYS: Final = frozenset({"dtype", "shape", "data"})
_BOX_KEYS: Final = frozenset({"low", "high"})
_F32: Final = "<f4"
_BOOL: Final = "|b1"
_NP_DTYPES: Final = {_F32: np.dtype(_F32), _BOOL: np.dtype(_BOOL)}
_DTYPE_NAMES: Final = {_F32: "float32", _BOOL: "bool"}


def _type_name(value: object) -> str:
    return "nil" if value is None else type(value).__name__


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _dtype_display(dtype: object) -> str:
    """Describe a received dtype value; only short strings are parsed (the input is untrusted)."""
    if not isinstance(dtype, str):
        return f"a {_type_name(dtype)}"
    if len(dtype) <= 16:
        try:
            return f"{np.dtype(dtype).name} ({dtype!r})"
        except Exception:  # numpy raises TypeError, ValueError, ... for unparsable dtype strings
            pass
    return _short(dtype)


def _key_list(keys: Set[Any]) -> str:
    return ", ".join(sorted(repr(k) for k in keys))


# ---------------------------------------------------------------------------------------------------
# Readers: validate one wire value and return the Python value (a reader never mutates its input).
# ---------------------------------------------------------------------------------------------------

Reader = Callable[[Any, str], Any]


def _int(low: int, high: int = INT64_MAX) -> Reader:
    bound = f">= {low}" if high == INT64_MAX else f"in [{low}, {high}]"

    def read(value: Any, path: str) -> int:
        if type(value) is not int:
            raise ProtocolError("field", f"{path}: expected int, got {_type_name(value)}")
        if not low <= value <= high:
            raise ProtocolError("field", f"{path}: must be {bound}, got {value}")
        return value

    return read


def _float(low: float = -math.inf) -> Reader:
    def read(value: Any, path: str) -> float:
        if type(value) is not float:
            raise ProtocolError("field", f"{path}: expected float, got {_type_name(value)}")
        if not math.isfinite(value):
            raise ProtocolError("non_finite", f"{path}: non-finite value {value}")
        if value < low:
            raise ProtocolError("field", f"{path}: must be >= {low}, got {value}")
        return value

    return read


def _bool(value: Any, path: str) -> bool:
    if type(value) is not bool:
        raise ProtocolError("field", f"{path}: expected bool, got {_type_name(value)}")
    return value


def _str(value: Any, path: str) -> str:
    if type(value) is not str:
        raise ProtocolError("field", f"{path}: expected str, got {_type_name(value)}")
    # decode's msgpack limits already hold; these keep encode from producing what decode refuses.
    if not value.isascii():
        try:
            value.encode()
        except UnicodeEncodeError as exc:
            raise ProtocolError("field", f"{path}: not encodable as UTF-8 ({exc.reason})") from None
    if len(value) > MAX_STR_LEN // 4 and len(value.encode()) > MAX_STR_LEN:
        raise ProtocolError("field", f"{path}: longer than {MAX_STR_LEN} bytes")
    return value


def _map(value: Any, path: str, what: str = "a map") -> dict[Any, Any]:
    if type(value) is not dict:
        raise ProtocolError("field", f"{path}: expected {what}, got {_type_name(value)}")
    if len(value) > MAX_CONTAINER_LEN:
        raise ProtocolError("field", f"{path}: {len(value)} entries exceed the limit of {MAX_CONTAINER_LEN}")
    return value


def _id_or_empty(value: Any, path: str) -> str:
    if type(value) is str and value == "":
        return value
    return _id(value, path)


def _id(value: Any, path: str) -> str:
    _str(value, path)
    if not is_valid_id(value):
        raise ProtocolError("field", f"{path}: invalid id {_short(value)} (must match {ID_PATTERN})")
    return cast(str, value)


def _one_of(values: frozenset[str], noun: str) -> Reader:
    allowed = sorted(values)

    def read(value: Any, path: str) -> str:
        _str(value, path)
        if value not in values:
            raise ProtocolError("field", f"{path}: unknown {noun} {_short(value)} (allowed: {allowed})")
        return cast(str, value)

    return read


def _check_dtype(got: Any, path: str, dtype: str) -> None:
    if got != dtype or type(got) is not str:
        raise ProtocolError(
            "dtype",
            f"{path}: expected dtype {_DTYPE_NAMES[dtype]}, got {_dtype_display(got)}; "
            f"the wire dtype must be {dtype!r}",
        )


def _check_shape(shape: list[Any], path: str, ndim: int | None, min_ndim: int) -> None:
    rank = len(shape)
    if rank > MAX_NDIM:
        raise ProtocolError("shape", f"{path}: {rank} dimensions exceed the limit of {MAX_NDIM}")
    elements = 1  # zero-length dimensions count as 1 (see MAX_ELEMENTS)
    for dim in shape:
        if type(dim) is not int or not 0 <= dim <= MAX_DIM:
            raise ProtocolError("shape", f"{path}: shape {_short(shape)} must hold ints in [0, {MAX_DIM}]")
        if dim:
            elements *= dim
    if elements > MAX_ELEMENTS:
        raise ProtocolError("shape", f"{path}: shape {_short(shape)} exceeds {MAX_ELEMENTS} elements")
    if ndim is not None and rank != ndim:
        raise ProtocolError("shape", f"{path}: expected {ndim}-D array, got shape {shape}")
    if rank < min_ndim:
        raise ProtocolError("shape", f"{path}: expected at least {min_ndim}-D array, got shape {shape}")


def _read_array(
    value: Any, path: str, dtype: str, *, ndim: int | None = None, min_ndim: int = 0
) -> np.ndarray:
    """Check an array map and return a read-only ``np.frombuffer`` view of its data (no copy)."""
    if type(value) is not dict:
        raise ProtocolError(
            "field", f"{path}: expected an array map {{dtype, shape, data}}, got {_type_name(value)}"
        )
    if value.keys() != _ARRAY_KEYS:
        keys = set(value)
        if missing := _ARRAY_KEYS - keys:
            raise ProtocolError("field", f"{path}: array map is missing {_key_list(missing)}")
        raise ProtocolError("field", f"{path}: array map has unknown key(s) {_key_list(keys - _ARRAY_KEYS)}")
    _check_dtype(value["dtype"], path, dtype)
    shape = value["shape"]
    if type(shape) is not list:
        raise ProtocolError("shape", f"{path}: shape must be a list of ints, got {_type_name(shape)}")
    _check_shape(shape, path, ndim, min_ndim)
    data = value["data"]
    if type(data) is not bytes:
        raise ProtocolError("field", f"{path}.data: expected bin, got {_type_name(data)}")
    np_dtype = _NP_DTYPES[dtype]
    needed = math.prod(shape) * np_dtype.itemsize
    if len(data) != needed:
        raise ProtocolError(
            "shape",
            f"{path}: data has {len(data)} bytes, shape {shape} of {_DTYPE_NAMES[dtype]} needs {needed}",
        )
    if dtype == _BOOL and data.translate(None, b"\x00\x01"):
        raise ProtocolError("dtype", f"{path}: bool data must hold only bytes 0 and 1")
    return np.ndarray(shape, np_dtype, data)  # a read-only view of the bytes: one call, no copy


def _require_finite(array: np.ndarray, path: str) -> None:
    if not all_finite(array):
        bad = array.size - int(np.count_nonzero(np.isfinite(array)))
        raise ProtocolError("non_finite", f"{path}: {bad} non-finite value{'s' if bad != 1 else ''}")


def _array_reader(dtype: str, ndim: int | None = None, min_ndim: int = 0) -> Reader:
    def read(value: Any, path: str) -> np.ndarray:
        array = _read_array(value, path, dtype, ndim=ndim, min_ndim=min_ndim)
        if dtype == _F32:
            _require_finite(array, path)
        return array

    return read


def _box(value: Any, path: str) -> BoxSpace:
    if type(value) is not dict:
        raise ProtocolError("field", f"{path}: expected a box map {{low, high}}, got {_type_name(value)}")
    if value.keys() != _BOX_KEYS:
        keys = set(value)
        if missing := _BOX_KEYS - keys:
            raise ProtocolError("field", f"{path}: box map is missing {_key_list(missing)}")
        raise ProtocolError("field", f"{path}: box map has unknown key(s) {_key_list(keys - _BOX_KEYS)}")
    low = _read_array(value["low"], f"{path}.low", _F32)
    high = _read_array(value["high"], f"{path}.high", _F32)
    _check_bounds(low, high, path)
    return BoxSpace(low=low, high=high)


def _check_bounds(low: np.ndarray, high: np.ndarray, path: str) -> None:
    for name, bound in (("low", low), ("high", high)):
        if nan := int(np.count_nonzero(np.isnan(bound))):
            raise ProtocolError("non_finite", f"{path}.{name}: {nan} NaN value{'s' if nan != 1 else ''}")
    if low.shape != high.shape:
        raise ProtocolError("shape", f"{path}: low has shape {list(low.shape)}, high has {list(high.shape)}")
    if inverted := int(np.count_nonzero(low > high)):
        raise ProtocolError(
            "field", f"{path}: low > high at {inverted} position{'s' if inverted != 1 else ''}"
        )


def _name(key: Any, path: str) -> str:
    if type(key) is not str or not 1 <= len(key) <= MAX_NAME_LEN:
        raise ProtocolError(
            "field", f"{path}: keys must be str of 1 to {MAX_NAME_LEN} characters, got {_short(key)}"
        )
    if not key.isascii():
        _str(key, f"{path} key {_short(key)}")
    return key


def _weight_arrays(value: Any, path: str) -> dict[str, np.ndarray]:
    _map(value, path, "a map of arrays")
    if not value:
        raise ProtocolError("field", f"{path}: must hold at least one array")
    read = _array_reader(_F32)
    return {_name(k, path): read(v, f"{path}[{k!r}]") for k, v in value.items()}


def _config(value: Any, path: str, *, lists: bool = True) -> dict[str, Any]:
    _map(value, path)
    out: dict[str, Any] = {}
    for key, item in value.items():
        _name(key, path)
        where = f"{path}[{key!r}]"
        kind = type(item)
        if kind is int:
            _int(INT64_MIN)(item, where)
        elif kind is list and lists:
            if len(item) > MAX_CONTAINER_LEN:
                raise ProtocolError("field", f"{where}: more than {MAX_CONTAINER_LEN} elements")
            for element in item:
                if type(element) is not int or not INT64_MIN <= element <= INT64_MAX:
                    raise ProtocolError(
                        "field", f"{where}: a list value must hold only int64 ints, got {_short(element)}"
                    )
            item = list(item)
        elif kind is float:
            _float()(item, where)
        elif kind is str:
            _str(item, where)
        elif kind is not bool:
            allowed = "str, int, float, bool or list of int" if lists else "str, int, float or bool"
            raise ProtocolError("field", f"{where}: expected {allowed}, got {_type_name(item)}")
        out[key] = item
    return out


def _counters(value: Any, path: str) -> dict[str, int]:
    _map(value, path)
    read = _int(INT64_MIN)
    return {_name(k, path): read(v, f"{path}[{k!r}]") for k, v in value.items()}


def _metrics(value: Any, path: str) -> dict[str, float]:
    _map(value, path)
    for key, item in value.items():
        _name(key, path)
        if type(item) is not float:
            raise ProtocolError("field", f"{path}[{key!r}]: expected float, got {_type_name(item)}")
    return dict(value)


# ---------------------------------------------------------------------------------------------------
# Writers: check one message field for ``encode`` and return its wire value. A writer applies its
# reader's rule, with the same error text, to the Python value directly: numpy scalars become Python
# scalars first, and an array is checked in place and copied once into its wire bytes, never read back.
# ---------------------------------------------------------------------------------------------------

Writer = Callable[[Any, str], Any]


def _plain(value: Any, path: str) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    return value


def _float_wire(value: Any, path: str) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return value
    if isinstance(value, (int, float, np.integer, np.floating)):
        try:
            return float(value)
        except OverflowError:  # an int beyond float range stays an int, which the reader refuses
            return int(value)
    return value


def _scalar(read: Reader, convert: Writer = _plain) -> Writer:
    def write(value: Any, path: str) -> Any:
        return read(convert(value, path), path)

    return write


def _array_writer(dtype: str, ndim: int | None = None, min_ndim: int = 0, *, finite: bool = True) -> Writer:
    np_dtype = _NP_DTYPES[dtype]

    def write(value: Any, path: str) -> dict[str, Any]:
        if not isinstance(value, np.ndarray):
            raise ProtocolError("field", f"{path}: expected a numpy array, got {_type_name(value)}")
        if (got := value.dtype.str) != dtype:
            if got != ">f4" or dtype != _F32:
                _check_dtype(got, path, dtype)
            value = value.astype(_F32)
        shape = list(value.shape)
        rank = len(shape)
        # a non-empty array of at most MAX_ELEMENTS elements has every dimension <= MAX_DIM
        if not (
            0 < value.size <= MAX_ELEMENTS and min_ndim <= rank <= MAX_NDIM and (ndim is None or rank == ndim)
        ):
            _check_shape(shape, path, ndim, min_ndim)
        data = value.tobytes()  # the checks below read these bytes, the ones that go out
        if dtype == _F32:
            if finite:
                _require_finite(np.frombuffer(data, np_dtype), path)
        elif data.translate(None, b"\x00\x01"):  # a bool array viewed from other bytes
            raise ProtocolError("dtype", f"{path}: bool data must hold only bytes 0 and 1")
        return {"dtype": dtype, "shape": shape, "data": data}

    return write


_WEIGHT_ARRAY: Final = _array_writer(_F32)
_BOUND: Final = _array_writer(_F32, finite=False)


def _box_writer(value: Any, path: str) -> dict[str, Any]:
    if not isinstance(value, BoxSpace):
        raise ProtocolError("field", f"{path}: expected a BoxSpace, got {_type_name(value)}")
    wire = {"low": _BOUND(value.low, f"{path}.low"), "high": _BOUND(value.high, f"{path}.high")}
    low, high = (np.frombuffer(wire[k]["data"], _F32).reshape(wire[k]["shape"]) for k in ("low", "high"))
    _check_bounds(low, high, path)
    return wire


def _arrays_writer(value: Any, path: str) -> dict[str, Any]:
    _map(value, path, "a map of arrays")
    if not value:
        raise ProtocolError("field", f"{path}: must hold at least one array")
    return {_name(k, path): _WEIGHT_ARRAY(v, f"{path}[{k!r}]") for k, v in value.items()}


def _config_writer(lists: bool) -> Writer:
    def write(value: Any, path: str) -> dict[str, Any]:
        if isinstance(value, dict):
            value = {
                k: [_plain(x, path) for x in v] if isinstance(v, (list, tuple)) else _plain(v, path)
                for k, v in value.items()
            }
        return _config(value, path, lists=lists)

    return write


def _metrics_writer(value: Any, path: str) -> dict[str, float]:
    if isinstance(value, dict):
        value = {k: _float_wire(v, path) for k, v in value.items()}
    return _metrics(value, path)


# ---------------------------------------------------------------------------------------------------
# Schemas, derived from the field declarations in steady_shared.protocol.messages
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Field:
    read: Reader
    write: Writer
    array: bool = False  # a cross-field check sees the message's ndarray, not its wire map


_WIRE_DTYPES: Final = {"float32": _F32, "bool": _BOOL}


def _or_none(rule: Callable[[Any, str], Any]) -> Callable[[Any, str], Any]:
    """``rule``, letting ``None`` (msgpack nil: an optional field left absent) through unchanged."""

    def apply(value: Any, path: str) -> Any:
        return None if value is None else rule(value, path)

    return apply


def _rule(constraint: Constraint) -> _Field:
    """The reader and writer of a declared constraint."""
    match constraint:
        case Int(low=low, high=high):
            read = _int(low, high)
            return _Field(read, _scalar(read))
        case Float(low=low):
            read = _float(low)
            return _Field(read, _scalar(read, _float_wire))
        case Flag():
            return _Field(_bool, _scalar(_bool))
        case Text():
            return _Field(_str, _scalar(_str))
        case Id(empty_ok=empty_ok):
            read = _id_or_empty if empty_ok else _id
            return _Field(read, _scalar(read))
        case OneOf(values=values, noun=noun):
            read = _one_of(values, noun)
            return _Field(read, _scalar(read))
        case Array(dtype=dtype, ndim=ndim, min_ndim=min_ndim, optional=optional):
            wire = _WIRE_DTYPES[dtype]
            read, write = _array_reader(wire, ndim, min_ndim), _array_writer(wire, ndim, min_ndim)
            if optional:
                read, write = _or_none(read), _or_none(write)
            return _Field(read, write, array=True)
        case Space():
            return _Field(_box, _box_writer)
        case ArrayMap():
            return _Field(_weight_arrays, _arrays_writer)
        case ValueMap(lists=lists):
            return _Field(lambda value, path: _config(value, path, lists=lists), _config_writer(lists))
        case IntMap():
            return _Field(_counters, _counters)
        case FloatMap():
            return _Field(_metrics, _metrics_writer)
    raise TypeError(f"no wire rule for {constraint!r}")


@dataclass(frozen=True, slots=True)
class _Schema:
    cls: type[Message]
    fields: dict[str, _Field]
    check: Callable[[dict[str, Any], str], None] | None
    keys: frozenset[str]  # the fields plus the envelope keys "v" and "type"
    paths: tuple[tuple[str, Reader, str], ...]  # (field, reader, "type_name.field") in field order
    writers: tuple[tuple[str, Writer, str, bool], ...]  # (field, writer, path, array) in field order
    since: int  # the first schema version with this message type
    added: dict[str, int]  # field -> the later version that added it (absent from older messages)
    defaults: dict[str, Any]  # the dataclass default of every added field
    keys_at: dict[int, frozenset[str]]  # version -> the keys of a message of that version, envelope too


def _schema(cls: type[Message], check: Callable[[dict[str, Any], str], None] | None = None) -> _Schema:
    name = TYPE_NAMES[cls]
    specs = constraints(cls)
    fields = {spec.name: _rule(spec.constraint) for spec in specs}
    paths = tuple((field, rule.read, f"{name}.{field}") for field, rule in fields.items())
    writers = tuple((field, rule.write, f"{name}.{field}", rule.array) for field, rule in fields.items())
    since = TYPE_SINCE.get(name, OLDEST_SCHEMA_VERSION)
    added = {spec.name: spec.since for spec in specs if spec.since is not None}
    defaults = {spec.name: spec.default for spec in specs if spec.since is not None}
    keys_at = {
        version: frozenset(f for f in fields if added.get(f, since) <= version) | _ENVELOPE
        for version in range(since, SCHEMA_VERSION + 1)
    }
    return _Schema(
        cls, fields, check, frozenset(fields) | _ENVELOPE, paths, writers, since, added, defaults, keys_at
    )


def _check_reply(values: dict[str, Any], name: str) -> None:
    if values["accepted"] and values["reason"]:
        raise ProtocolError("field", f"{name}.reason: must be empty when accepted is true")
    if not values["accepted"] and not values["reason"]:
        raise ProtocolError("field", f"{name}.reason: must explain a refusal (accepted is false)")
    if values["algorithm"] not in ON_POLICY_ALGORITHMS and values["rollout_steps"] != 0:
        raise ProtocolError(
            "field",
            f"{name}.rollout_steps: must be 0 for algorithm {values['algorithm']!r}, "
            f"got {values['rollout_steps']}",
        )
    if values["accepted"] and values["algorithm"] in ON_POLICY_ALGORITHMS and values["rollout_steps"] < 1:
        raise ProtocolError(
            "field", f"{name}.rollout_steps: an accepted {values['algorithm']} reply needs rollout_steps >= 1"
        )


def _check_command(values: dict[str, Any], name: str) -> None:
    if (values["command"] == "reseed") != (values["seed"] >= 0):
        raise ProtocolError("field", f"{name}.seed: a reseed command needs a seed >= 0, every other one -1")
    if (values["command"] == "evaluate") != (values["episodes"] >= 1):
        raise ProtocolError(
            "field", f"{name}.episodes: an evaluate command needs episodes >= 1, every other one 0"
        )
    if values["command"] != "evaluate" and values["weights_version"] != -1:
        raise ProtocolError("field", f"{name}.weights_version: only an evaluate command names weights")
    stamp = (
        bool(values["issuer"]),
        values["issuer_epoch"] > 0,
        values["issuer_seq"] > 0,
        values["sent_at"] > 0,
    )
    if any(stamp) and not all(stamp):
        raise ProtocolError(
            "field",
            f"{name}.issuer: a stamped command needs issuer, issuer_epoch >= 1, issuer_seq >= 1 and "
            "sent_at > 0 (an unstamped one none of them)",
        )


def _check_batch(values: dict[str, Any], name: str) -> None:
    n = values["observations"].shape[0]
    if n < 1:
        raise ProtocolError("shape", f"{name}: empty batch (observations has 0 transitions)")
    for field in ("actions", "rewards", "next_observations", "terminated", "truncated"):
        if (m := values[field].shape[0]) != n:
            raise ProtocolError("shape", f"{name}.{field}: {m} transitions, observations has {n}")
    if values["oldest_held"] > values["seq"]:
        raise ProtocolError(
            "field", f"{name}.oldest_held: {values['oldest_held']} is past seq {values['seq']}"
        )
    intervened = values["intervened"]
    if intervened is not None and (m := intervened.shape[0]) != n:
        raise ProtocolError("shape", f"{name}.intervened: {m} transitions, observations has {n}")
    if values["next_observations"].shape != values["observations"].shape:
        raise ProtocolError(
            "shape",
            f"{name}.next_observations: shape {list(values['next_observations'].shape)} differs from "
            f"observations {list(values['observations'].shape)}",
        )


def _check_report(values: dict[str, Any], name: str) -> None:
    if values["intervened_steps"] > values["length"]:
        raise ProtocolError(
            "field",
            f"{name}.intervened_steps: {values['intervened_steps']} is more than the episode's "
            f"{values['length']} steps",
        )


_CHECKS: Final[dict[type[Message], Callable[[dict[str, Any], str], None]]] = {
    HelloReply: _check_reply,
    Command: _check_command,
    TransitionBatch: _check_batch,
    EpisodeReport: _check_report,
}
"""Rules that relate several fields of one message (checked after every field)."""

_SCHEMAS: Final[dict[str, _Schema]] = {
    name: _schema(cls, _CHECKS.get(cls)) for name, cls in MESSAGE_TYPES.items()
}


def _newer_fields(fields: Set[str], added: dict[str, int]) -> str:
    """``field(s) 'a', 'b' exist from schema version 3 on[, 'c' from schema version 4 on]``."""
    by_version: dict[int, set[str]] = {}
    for field in fields:
        by_version.setdefault(added[field], set()).add(field)
    parts = [f"{_key_list(names)} from schema version {v} on" for v, names in sorted(by_version.items())]
    verb = " exist from" if len(fields) > 1 else " exists from"
    return f"field{'s' if len(fields) > 1 else ''} {parts[0].replace(' from', verb, 1)}" + "".join(
        f", {part}" for part in parts[1:]
    )


def _from_wire(obj: Any, expect: type[Message] | None) -> Message:
    if type(obj) is not dict:
        raise ProtocolError("malformed", f"top-level msgpack value is {_type_name(obj)}, expected a map")
    version = obj.get("v", _MISSING)
    if version is _MISSING:
        raise ProtocolError("schema_version", "message has no schema version field 'v'")
    if type(version) is not int:
        raise ProtocolError("schema_version", f"schema version 'v' must be an int, got {_type_name(version)}")
    if not OLDEST_SCHEMA_VERSION <= version <= SCHEMA_VERSION:
        raise ProtocolError(
            "schema_version",
            f"unknown schema version {version} "
            f"(this peer speaks {OLDEST_SCHEMA_VERSION} to {SCHEMA_VERSION})",
        )
    name = obj.get("type", _MISSING)
    if name is _MISSING:
        raise ProtocolError("unknown_type", "message has no 'type' field")
    schema = _SCHEMAS.get(name) if type(name) is str else None
    if schema is None:
        raise ProtocolError(
            "unknown_type", f"unknown message type {_short(name)} (known: {', '.join(_SCHEMAS)})"
        )
    if expect is not None and schema.cls is not expect:
        raise ProtocolError("unknown_type", f"expected a {TYPE_NAMES[expect]} message, got a {name} message")
    if version < schema.since:
        raise ProtocolError("schema_version", f"{name} messages exist from schema version {schema.since} on")
    wanted = schema.keys_at[version]
    if obj.keys() != wanted:
        keys = set(obj)
        if missing := wanted - keys:
            plural = "s" if len(missing) > 1 else ""
            raise ProtocolError("field", f"{name}: missing field{plural} {_key_list(missing)}")
        unknown = keys - wanted
        if unknown <= schema.added.keys():
            raise ProtocolError("schema_version", f"{name}: {_newer_fields(unknown, schema.added)}")
        plural = "s" if len(unknown) > 1 else ""
        raise ProtocolError("field", f"{name}: unknown field{plural} {_key_list(unknown)}")
    if len(wanted) < len(schema.keys):
        obj = {**obj, **{f: d for f, d in schema.defaults.items() if f not in wanted}}
    values = {field: read(obj[field], path) for field, read, path in schema.paths}
    if schema.check is not None:
        schema.check(values, name)
    return schema.cls(**values)


# ---------------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------------

M = TypeVar(
    "M",
    ActorHello,
    HelloReply,
    TransitionBatch,
    PolicyWeights,
    EpisodeReport,
    Command,
    LearnerStatus,
    BatchAck,
    Credit,
)


def encode(msg: Message, *, max_bytes: int = DEFAULT_MAX_BYTES) -> bytes:
    """Check ``msg`` against the rules :func:`decode` applies and pack it as a msgpack map.

    Every field is checked once, on the message itself (the packed bytes are not decoded again), so a
    message this returns is one ``decode`` accepts (given the same ``max_bytes``). Arrays must already
    have the dtype the protocol requires (float32 or bool; a big-endian float32 array is converted to
    little-endian, anything else raises ``ProtocolError`` kind ``"dtype"``). Numeric fields may be
    Python or numpy scalars; float fields also accept ints. Raises ``ProtocolError`` (kind
    ``"oversized"``) if the encoded message is larger than ``max_bytes``, and ``TypeError`` if ``msg``
    is not a protocol message.
    """
    name = TYPE_NAMES.get(type(msg))
    if name is None:
        raise TypeError(f"encode() takes a protocol message, got {type(msg).__name__}")
    schema = _SCHEMAS[name]
    wire: dict[str, Any] = {"v": SCHEMA_VERSION, "type": name}
    arrays: dict[str, np.ndarray] = {}
    for field, write, path, array in schema.writers:
        value = getattr(msg, field)
        wire[field] = write(value, path)
        if array:
            arrays[field] = value
    if schema.check is not None:
        schema.check(wire | arrays, name)
    # write the lowest version that carries the message: one whose later fields hold their defaults
    # is exactly what the older version wrote, and an older peer reads it
    version = max(
        (schema.added[k] for k, default in schema.defaults.items() if wire[k] != default),
        default=schema.since,
    )
    if version < SCHEMA_VERSION:
        wire = {k: v for k, v in wire.items() if k in schema.keys_at[version]}
        wire["v"] = version
    data = cast(bytes, msgpack.packb(wire, use_bin_type=True))
    if len(data) > max_bytes:
        raise ProtocolError("oversized", f"message of {len(data)} bytes exceeds the {max_bytes}-byte limit")
    return data


@overload
def decode(data: bytes | bytearray | memoryview, *, max_bytes: int = ..., expect: None = None) -> Message: ...
@overload
def decode(data: bytes | bytearray | memoryview, *, max_bytes: int = ..., expect: type[M]) -> M: ...
def decode(
    data: bytes | bytearray | memoryview,
    *,
    max_bytes: int = DEFAULT_MAX_BYTES,
    expect: type[Any] | None = None,
) -> Message:
    """Decode and validate one message; raise :class:`ProtocolError` on any violation.

    The size is checked before anything is unpacked. With ``expect`` set to a message class, a message
    of another type raises ``ProtocolError`` kind ``"unknown_type"`` (and the return type narrows).

    Decoded arrays are **read-only** ``np.frombuffer`` views of the unpacked bytes (no copy); call
    ``.copy()`` on an array to modify it. Passing something that is not a message class as ``expect``
    raises ``TypeError``.
    """
    if expect is not None and expect not in TYPE_NAMES:
        raise TypeError(f"expect must be a message class, got {expect!r}")
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError("malformed", f"expected bytes, got {_type_name(data)}")
    size = data.nbytes if isinstance(data, memoryview) else len(data)
    if size > max_bytes:
        raise ProtocolError("oversized", f"message of {size} bytes exceeds the {max_bytes}-byte limit")
    try:
        obj = msgpack.unpackb(
            data,
            raw=False,
            strict_map_key=True,
            use_list=True,
            max_bin_len=max_bytes,
            max_str_len=MAX_STR_LEN,
            max_array_len=MAX_CONTAINER_LEN,
            max_map_len=MAX_CONTAINER_LEN,
            max_ext_len=0,
        )
    except Exception as exc:  # msgpack raises ValueError subclasses, TypeError, UnicodeDecodeError, ...
        raise ProtocolError("malformed", f"not a valid msgpack message: {exc}") from exc
    try:
        return _from_wire(obj, expect)
    except ProtocolError:
        raise
    except Exception as exc:  # a rule this module missed must still never take a receiver down
        raise ProtocolError("malformed", f"undecodable message ({type(exc).__name__}: {exc})") from exc


def check_batch_against_spaces(
    batch: TransitionBatch,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    *,
    action_tolerance: float = 1e-4,
) -> None:
    """Raise ``ProtocolError`` kind ``"space_mismatch"`` if ``batch`` does not fit the declared spaces.

    Observations and next observations must have the observation space's shape per transition, and
    actions the action space's shape. Every action must lie in ``[low - action_tolerance, high +
    action_tolerance]`` (NaN counts as outside). Observations are deliberately not range-checked:
    real sensors exceed their declared bounds.
    """
    if not action_tolerance >= 0:
        raise ValueError(f"action_tolerance must be >= 0, got {action_tolerance}")
    for field in ("observations", "next_observations"):
        got = getattr(batch, field).shape[1:]
        if got != observation_space.shape:
            raise ProtocolError(
                "space_mismatch",
                f"transition_batch.{field}: per-transition shape {list(got)} does not match the observation "
                f"space shape {list(observation_space.shape)}",
            )
    actions = batch.actions
    if actions.shape[1:] != action_space.shape:
        raise ProtocolError(
            "space_mismatch",
            f"transition_batch.actions: per-transition shape {list(actions.shape[1:])} does not match the "
            f"action space shape {list(action_space.shape)}",
        )
    inside = (actions >= action_space.low - action_tolerance) & (
        actions <= action_space.high + action_tolerance
    )
    if not inside.all():
        outside = int(inside.size - np.count_nonzero(inside))
        raise ProtocolError(
            "space_mismatch",
            f"transition_batch.actions: {outside} value{'s' if outside != 1 else ''} outside the action "
            f"space bounds (tolerance {action_tolerance})",
        )


__all__ = [
    "DEFAULT_MAX_BYTES",
    "ERROR_KINDS",
    "INT64_MAX",
    "INT64_MIN",
    "MESSAGE_TYPES",
    "UINT32_MAX",
    "ErrorKind",
    "ProtocolError",
    "check_batch_against_spaces",
    "decode",
    "encode",
]
