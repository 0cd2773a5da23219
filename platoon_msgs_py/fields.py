"""Field specifications, and the one converter they drive: core dataclass <-> ROS message.

A :class:`Message` lists a message's fields in ``.msg`` order: each :class:`Field` names the
message field, the dataclass attribute it carries (the same name unless given) and its
:class:`Kind` (:class:`Int`, :class:`Float`, :class:`Bool`, :class:`Enum`, :class:`String`,
:class:`Array` of these, :class:`OptionalFloat`, :class:`Stamp`).

- :meth:`Message.to_msg` checks every attribute: integers fit their wire type, enums are known,
  floats finite (an :class:`~platoon_msgs_py.convert.InvalidMessageError` names ``Class.attr``).
- :meth:`Message.from_msg` first checks what the wire type cannot guarantee (floats finite,
  enums known, parallel arrays equally long, nanosec below 1e9, string bounds; the error names
  ``Message.field``), unless ``validate=False``. It reads attributes only: rclpy messages,
  rosbags-decoded ones and plain objects work alike.

A :class:`Message` whose fields do not cover its dataclass exactly fails at import.
"""

from __future__ import annotations

import array
import dataclasses
import functools
import importlib
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from enum import IntEnum
from types import ModuleType
from typing import Any, Final, Generic, NamedTuple, TypeVar

import numpy as np
from numpy.typing import NDArray

from platoon_msgs_py import MSG_PACKAGE, ROAD_FRAME
from platoon_msgs_py.convert import (
    INT32_MAX,
    INT32_MIN,
    NS_PER_S,
    check_range,
    fail,
    finite,
    integer,
    number,
    raise_first,
    ros,
    time_from_msg,
)

__all__ = [
    "BOOL",
    "F32",
    "F64",
    "I8",
    "STAMP",
    "U8",
    "U16",
    "U32",
    "U64",
    "Array",
    "Bool",
    "Enum",
    "Field",
    "Float",
    "Int",
    "Kind",
    "Message",
    "OptionalFloat",
    "Stamp",
    "String",
    "WireStamp",
]

T = TypeVar("T")


class WireStamp(NamedTuple):
    """A checked header stamp, before it becomes an rclpy or a rosbags ``Header``."""

    sec: int
    nanosec: int


class Kind(ABC):
    """How one field travels: its ``.msg`` type, and the check and conversion each way."""

    @property
    @abstractmethod
    def ros_type(self) -> str:
        """The field's type as the ``.msg`` spells it (``uint32``, ``float64[]``, ...)."""

    @abstractmethod
    def to_wire(self, where: str, name: str, value: Any) -> Any:
        """A core value as the wire value, checked (the error names ``where.name``)."""

    @abstractmethod
    def from_wire(self, value: Any) -> Any:
        """A wire value as the core value (no checks)."""

    def check(self, where: str, name: str, value: Any, msg: Any) -> None:  # noqa: B027
        """Raise if a received wire value is bad in a way its wire type allows (default: never)."""

    def encode(self, where: str, field: Field, obj: Any, out: dict[str, Any]) -> None:
        """Put the message field(s) of ``obj``'s attribute into ``out``."""
        out[field.name] = self.to_wire(where, field.attr, getattr(obj, field.attr))

    def decode(self, field: Field, msg: Any, out: dict[str, Any]) -> None:
        """Put the dataclass attribute read from ``msg`` into ``out``."""
        out[field.attr] = self.from_wire(getattr(msg, field.name))

    def wire_fields(self, field: Field) -> tuple[tuple[str, str], ...]:
        """The message fields this field occupies, with their ``.msg`` types."""
        return ((field.name, self.ros_type),)


@dataclass(frozen=True)
class Int(Kind):
    """An integer of ``bits`` bits, unsigned unless ``signed``; core ``int``."""

    bits: int
    signed: bool = False
    dtype: np.dtype[Any] = dataclasses.field(init=False, repr=False, compare=False)
    """The numpy dtype of the wire type."""
    low: int = dataclasses.field(init=False, repr=False, compare=False)
    high: int = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        low = -(1 << (self.bits - 1)) if self.signed else 0
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", low + (1 << self.bits) - 1)
        object.__setattr__(
            self, "dtype", np.dtype(f"{'i' if self.signed else 'u'}{self.bits // 8}")
        )

    @property
    def ros_type(self) -> str:
        return f"{'int' if self.signed else 'uint'}{self.bits}"

    def to_wire(self, where: str, name: str, value: Any) -> int:
        i = integer(where, name, value)
        if not self.low <= i <= self.high:
            raise fail(where, name, f"out of {self.ros_type} range ({i})")
        return i

    def from_wire(self, value: Any) -> int:
        return int(value)


@dataclass(frozen=True)
class Float(Kind):
    """A float of ``bits`` bits; core ``float``. ``finite``: nan and inf are rejected (only
    while the bool attribute / field ``finite_if`` is true, if given; else carried as they are)."""

    bits: int = 64
    finite: bool = True
    finite_if: str | None = None
    dtype: np.dtype[Any] = dataclasses.field(init=False, repr=False, compare=False)
    """The numpy dtype of the wire type."""
    limit: float = dataclasses.field(init=False, repr=False, compare=False)
    """The largest finite magnitude of the wire type."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "dtype", np.dtype(f"f{self.bits // 8}"))
        object.__setattr__(self, "limit", float(np.finfo(self.dtype).max))

    @property
    def ros_type(self) -> str:
        return f"float{self.bits}"

    def _required(self, holder: Any) -> bool:
        return self.finite and (self.finite_if is None or bool(getattr(holder, self.finite_if)))

    def to_wire(self, where: str, name: str, value: Any) -> float:
        x = finite(where, name, value) if self.finite else number(where, name, value)
        if abs(x) > self.limit and math.isfinite(x):
            raise fail(where, name, f"out of {self.ros_type} range ({x!r})")
        return x

    def encode(self, where: str, field: Field, obj: Any, out: dict[str, Any]) -> None:
        value = getattr(obj, field.attr)
        checked = self._required(obj)
        out[field.name] = (self.to_wire if checked else number)(where, field.attr, value)

    def check(self, where: str, name: str, value: Any, msg: Any) -> None:
        if self._required(msg):
            finite(where, name, value)

    def from_wire(self, value: Any) -> float:
        return float(value)


@dataclass(frozen=True)
class Bool(Kind):
    """A bool; core ``bool``."""

    @property
    def ros_type(self) -> str:
        return "bool"

    def to_wire(self, where: str, name: str, value: Any) -> bool:
        return bool(value)

    def from_wire(self, value: Any) -> bool:
        return bool(value)


@dataclass(frozen=True)
class Enum(Kind):
    """A value of ``cls`` (an ``IntEnum``) as a ``wire`` integer; ``prefix`` names the ``.msg``
    constants of its values (``ROLE_`` -> ``ROLE_NONE``, ...), which a test compares."""

    cls: type[IntEnum]
    wire: Int = Int(8)
    prefix: str = ""
    known: frozenset[int] = dataclasses.field(init=False, repr=False, compare=False)
    contiguous: bool = dataclasses.field(init=False, repr=False, compare=False)
    """The values are ``range(min, max + 1)``: an array is checked by its minimum and maximum."""

    def __post_init__(self) -> None:
        known = frozenset(int(v) for v in self.cls)
        object.__setattr__(self, "known", known)
        object.__setattr__(self, "contiguous", known == set(range(min(known), max(known) + 1)))

    @property
    def ros_type(self) -> str:
        return self.wire.ros_type

    @property
    def dtype(self) -> np.dtype[Any]:
        """The numpy dtype of the wire type."""
        return self.wire.dtype

    def to_wire(self, where: str, name: str, value: Any) -> int:
        i = integer(where, name, value)
        if i not in self.known:
            raise fail(where, name, f"unknown value {i} (known: {sorted(self.known)})")
        return i

    def check(self, where: str, name: str, value: Any, msg: Any) -> None:
        self.to_wire(where, name, value)

    def from_wire(self, value: Any) -> IntEnum:
        return self.cls(int(value))


@dataclass(frozen=True)
class String(Kind):
    """A UTF-8 string of at most ``max_len`` characters (``None``: unbounded); core ``str``."""

    max_len: int | None = None

    @property
    def ros_type(self) -> str:
        return "string" if self.max_len is None else f"string<={self.max_len}"

    def to_wire(self, where: str, name: str, value: Any) -> str:
        if not isinstance(value, str):
            raise fail(where, name, f"not a str ({type(value).__name__})")
        self.check(where, name, value, None)
        return value

    def check(self, where: str, name: str, value: Any, msg: Any) -> None:
        if self.max_len is not None and len(value) > self.max_len:
            raise fail(where, name, f"longer than {self.max_len} characters ({len(value)})")

    def from_wire(self, value: Any) -> str:
        return str(value)


@dataclass(frozen=True)
class OptionalFloat(Kind):
    """A float the core sets to ``absent`` (inf) when there is none; on the wire the bool field
    ``flag`` says whether there is one, and the value is finite (0 when there is none)."""

    flag: str
    absent: float = math.inf

    @property
    def ros_type(self) -> str:
        return "float64"

    def wire_fields(self, field: Field) -> tuple[tuple[str, str], ...]:
        return ((self.flag, "bool"), (field.name, self.ros_type))

    def to_wire(self, where: str, name: str, value: Any) -> float:
        return finite(where, name, value)

    def encode(self, where: str, field: Field, obj: Any, out: dict[str, Any]) -> None:
        value = getattr(obj, field.attr)
        present = bool(value != self.absent)  # nan and -inf are values, and rejected
        out[self.flag] = present
        out[field.name] = self.to_wire(where, field.attr, value) if present else 0.0

    def check(self, where: str, name: str, value: Any, msg: Any) -> None:
        if getattr(msg, self.flag):
            finite(where, name, value)

    def decode(self, field: Field, msg: Any, out: dict[str, Any]) -> None:
        value = getattr(msg, field.name)
        out[field.attr] = float(value) if getattr(msg, self.flag) else self.absent

    def from_wire(self, value: Any) -> float:
        return float(value)


@dataclass(frozen=True)
class Stamp(Kind):
    """A ``std_msgs/Header``: the stamp from float sim seconds (exact integer nanoseconds, see
    :mod:`platoon_msgs_py.convert`), frame ``road``."""

    @property
    def ros_type(self) -> str:
        return "std_msgs/Header"

    def to_wire(self, where: str, name: str, value: Any) -> WireStamp:
        x = finite(where, name, value)
        sec, nanosec = divmod(round(x * NS_PER_S), NS_PER_S)
        if not INT32_MIN <= sec <= INT32_MAX:
            raise fail(where, name, f"out of builtin_interfaces/Time range ({x!r})")
        return WireStamp(sec, nanosec)

    def check(self, where: str, name: str, value: Any, msg: Any) -> None:
        nanosec = integer(where, f"{name}.stamp.nanosec", value.stamp.nanosec)
        if not 0 <= nanosec < NS_PER_S:
            raise fail(where, f"{name}.stamp.nanosec", f"out of [0, 1e9) ({nanosec})")

    def from_wire(self, value: Any) -> float:
        return time_from_msg(value.stamp)


@dataclass(frozen=True)
class Array(Kind):
    """A sequence of ``of``: a tuple in the core, or a numpy array of dtype ``core``.
    ``parallel``: as long as the message's first parallel array (index i: the same thing)."""

    of: Int | Float | Enum
    core: type[np.generic] | None = None
    parallel: bool = False

    @property
    def ros_type(self) -> str:
        return f"{self.of.ros_type}[]"

    def to_wire(self, where: str, name: str, value: Any) -> NDArray[Any]:
        """A contiguous numpy array of the wire dtype, checked by whole-array reductions (an
        element-wise mask only to name the first bad element)."""
        a = np.asarray(value)
        of = self.of
        if a.ndim != 1:
            raise fail(where, name, f"must be 1-D, got shape {a.shape}")
        if a.size == 0 and self.core is None:  # an empty tuple has no dtype to check
            return np.zeros(0, dtype=of.dtype)
        if isinstance(of, Float):
            if a.dtype.kind not in "fiub":
                raise fail(where, name, f"not numeric (dtype {a.dtype})")
            if of.finite and a.size and not (-of.limit <= a.min() and a.max() <= of.limit):
                a64 = a.astype(np.float64, copy=False)  # (nan fails every comparison)
                raise_first(
                    ~(np.abs(a64) <= of.limit), where, name, "not finite or out of range", a64
                )
        else:
            if a.dtype.kind not in "iub":
                raise fail(where, name, f"not integer (dtype {a.dtype})")
            if isinstance(of, Enum):  # known values fit the wire type
                _check_known(a, of, where, name, f"unknown value (known: {sorted(of.known)})")
            else:
                check_range(a, of.low, of.high, where, name, f"out of {of.ros_type} range")
        return np.ascontiguousarray(a, dtype=of.dtype)

    def check(self, where: str, name: str, value: Any, msg: Any) -> None:
        if not len(value) or not isinstance(self.of, Float | Enum):
            return
        a = np.asarray(value)
        if a.dtype.kind not in ("fiub" if isinstance(self.of, Float) else "iub"):
            raise fail(where, name, f"not {self.of.ros_type} values (dtype {a.dtype})")
        if isinstance(self.of, Enum):
            _check_known(a, self.of, where, name, "unknown value")
        elif self.of.finite and not (-math.inf < a.min() and a.max() < math.inf):
            raise_first(~np.isfinite(a), where, name, "not finite", a)

    def from_wire(self, value: Any) -> Any:
        if self.core is None:
            return tuple(self.of.from_wire(v) for v in value)
        return np.array(value, dtype=self.core)  # a copy, through the buffer protocol


def _check_known(a: NDArray[Any], enum: Enum, where: str, name: str, what: str) -> None:
    """Every element a value of ``enum`` (a range check when its values are contiguous)."""
    if enum.contiguous:
        check_range(a, min(enum.known), max(enum.known), where, name, what)
    elif a.size:
        raise_first(~np.isin(a, sorted(enum.known)), where, name, what, a)


U8: Final = Int(8)
U16: Final = Int(16)
U32: Final = Int(32)
U64: Final = Int(64)
I8: Final = Int(8, signed=True)
F32: Final = Float(32)
F64: Final = Float()
BOOL: Final = Bool()
STAMP: Final = Stamp()


@dataclass(frozen=True)
class Field:
    """One field: its name on the message, its kind, the dataclass attribute ("" = the name)."""

    name: str
    kind: Kind
    attr: str = ""

    def __post_init__(self) -> None:
        if not self.attr:
            object.__setattr__(self, "attr", self.name)


_TYPECODES: Final = {np.dtype(c): c for c in "bBhHiIqQfd"}
"""array.array typecode of each wire dtype (rclpy stores sequences as array.array)."""


@functools.cache
def _module(package: str) -> ModuleType:
    return importlib.import_module(f"{package}.msg")


def _rclpy_value(value: Any) -> Any:
    if isinstance(value, WireStamp):
        stamp = ros().Time(sec=value.sec, nanosec=value.nanosec)
        return ros().Header(stamp=stamp, frame_id=ROAD_FRAME)
    if isinstance(value, np.ndarray):
        return array.array(_TYPECODES[value.dtype], value.tobytes())
    return value


@dataclass(frozen=True)
class Message(Generic[T]):
    """A message type, the dataclass it carries and its field specification (``.msg`` order)."""

    name: str
    carries: type[T]
    fields: tuple[Field, ...]
    package: str = MSG_PACKAGE

    def __post_init__(self) -> None:
        attrs = [f.attr for f in self.fields]
        want = {f.name for f in dataclasses.fields(self.carries)}  # type: ignore[arg-type]
        if len(set(attrs)) != len(attrs) or set(attrs) != want:
            raise TypeError(
                f"{self.name}: the fields carry {sorted(attrs)}, "
                f"{self.carries.__name__} has {sorted(want)}"
            )

    @classmethod
    def define(cls, name: str, carries: type[T], **kinds: Kind) -> Message[T]:
        """A message with a ``header`` (the dataclass's ``stamp_s``), then ``kinds`` in order."""
        fields = (Field("header", STAMP, "stamp_s"), *(Field(n, k) for n, k in kinds.items()))
        return cls(name, carries, fields)

    @property
    def type_name(self) -> str:
        """``pkg/msg/Name``, as rosbag2 and MCAP name it."""
        return f"{self.package}/msg/{self.name}"

    @functools.cached_property
    def parallel(self) -> tuple[Field, ...]:
        """The parallel array fields (index i of each: the same thing), in order."""
        return tuple(f for f in self.fields if isinstance(f.kind, Array) and f.kind.parallel)

    def _check_lengths(self, where: str, lengths: list[tuple[str, int]]) -> None:
        for name, n in lengths[1:]:
            if n != lengths[0][1]:
                raise fail(where, name, f"length {n} != len({lengths[0][0]}) {lengths[0][1]}")

    def wire(self, obj: T) -> dict[str, Any]:
        """The message's field values for ``obj``, checked: ints, floats, bools and strs, a
        :class:`WireStamp` for the header and numpy arrays of the wire dtypes for sequences."""
        where = self.carries.__name__
        out: dict[str, Any] = {}
        for f in self.fields:
            f.kind.encode(where, f, obj, out)
        self._check_lengths(where, [(f.attr, len(out[f.name])) for f in self.parallel])
        return out

    def to_msg(self, obj: T) -> Any:
        """``obj`` as an rclpy message (the generated package is imported on first use)."""
        values = {k: _rclpy_value(v) for k, v in self.wire(obj).items()}
        return getattr(_module(self.package), self.name)(**values)

    def validate(self, msg: Any) -> None:
        """Raise :class:`~platoon_msgs_py.convert.InvalidMessageError` on a bad field."""
        where = self.name
        self._check_lengths(where, [(f.name, len(getattr(msg, f.name))) for f in self.parallel])
        for f in self.fields:
            f.kind.check(where, f.name, getattr(msg, f.name), msg)

    def from_msg(self, msg: Any, *, validate: bool = True) -> T:
        """``msg`` (rclpy, rosbags, or any object with the fields) as the dataclass."""
        if validate:
            self.validate(msg)
        out: dict[str, Any] = {}
        for f in self.fields:
            f.kind.decode(f, msg, out)
        return self.carries(**out)
