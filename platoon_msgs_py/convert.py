"""The error type, the value checks, and sim time <-> ``builtin_interfaces/Time``.

The per-message conversions are not written here: each message's field specification
(:mod:`platoon_msgs_py.fields`, rows of :mod:`platoon_msgs_py.channels`) drives one generic
converter, ``channels.BEACONS.to_msg(beacon)`` / ``channels.BEACONS.from_msg(msg)``.

Errors: :class:`InvalidMessageError` (a ``ValueError``) with a one-line message that names the
type and field, e.g. ``V2VBeacon.speed_mps: not finite (nan)``. A node catches it, logs it and
drops the message; it must not crash on a bad input.

Sim time: seconds (float) <-> ``builtin_interfaces/Time`` goes through integer nanoseconds,
``round(stamp_s * 1e9)``, split exactly into ``sec`` and ``nanosec``. Hence ns -> s -> ns is
exact (tested up to 2**50 ns, 13 days), and s -> ns -> s returns the double nearest to the stamp's
whole nanoseconds, i.e. is exact for ns-quantised stamps and idempotent after one pass.

Importing this module needs no ROS: rclpy's ``Time`` and ``Header`` are imported on first use.
"""

from __future__ import annotations

import functools
import math
import operator
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, Final

import numpy as np
from numpy.typing import NDArray

from platoon_msgs_py import ROAD_FRAME

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

__all__ = [
    "NS_PER_S",
    "InvalidMessageError",
    "header",
    "ns_to_seconds",
    "seconds_to_ns",
    "split_ns",
    "stamp_ns",
    "time_from_msg",
    "time_to_msg",
]

NS_PER_S: Final = 1_000_000_000
INT32_MIN: Final = -(2**31)
INT32_MAX: Final = 2**31 - 1
FLOAT32_MAX: Final = float(np.finfo(np.float32).max)


class InvalidMessageError(ValueError):
    """A message or dataclass field out of range; the text names ``Type.field``."""


@functools.cache
def ros() -> SimpleNamespace:
    """The generated ROS message modules, imported on first use."""
    import builtin_interfaces.msg
    import std_msgs.msg

    return SimpleNamespace(Time=builtin_interfaces.msg.Time, Header=std_msgs.msg.Header)


# --- checks --------------------------------------------------------------------------------


def fail(where: str, field: str, what: str) -> InvalidMessageError:
    """The error for ``where.field``: ``what``."""
    return InvalidMessageError(f"{where}.{field}: {what}")


def finite(where: str, field: str, value: Any) -> float:
    """``value`` as a finite float, else an error naming the field."""
    x = number(where, field, value)
    if not math.isfinite(x):
        raise fail(where, field, f"not finite ({x!r})")
    return x


def number(where: str, field: str, value: Any) -> float:
    """``value`` as a float (inf and nan allowed; not a str), else an error naming the field."""
    if isinstance(value, (str, bytes)):
        raise fail(where, field, f"not a number ({value!r})")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise fail(where, field, f"not a number ({value!r})") from None


def integer(where: str, field: str, value: Any) -> int:
    """``value`` as an int (no float, no str), else an error naming the field."""
    try:
        return operator.index(value)
    except TypeError:
        raise fail(where, field, f"not an integer ({value!r})") from None


def raise_first(bad: NDArray[np.bool_], where: str, name: str, what: str, a: NDArray[Any]) -> None:
    """The error for the first element marked ``bad``, naming ``where.name[i]``, if any."""
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise fail(where, f"{name}[{i}]", f"{what} ({a[i].item()!r})")


def check_range(a: NDArray[Any], low: int, high: int, where: str, name: str, what: str) -> None:
    """Every element in [low, high] (two reductions; the mask only to name a bad one)."""
    if a.size and (a.min() < low or a.max() > high):
        raise_first((a < low) | (a > high), where, name, what, a)


# --- time ----------------------------------------------------------------------------------


def seconds_to_ns(stamp_s: float) -> int:
    """Sim seconds to integer nanoseconds (nearest)."""
    if not math.isfinite(stamp_s):
        raise InvalidMessageError(f"stamp_s: not finite ({stamp_s!r})")
    return round(stamp_s * NS_PER_S)


def ns_to_seconds(ns: int) -> float:
    """Integer nanoseconds to sim seconds (the double nearest to ``ns / 1e9``)."""
    return ns / NS_PER_S  # int / int: correctly rounded


def split_ns(stamp_s: float) -> tuple[int, int]:
    """Sim seconds as ``builtin_interfaces/Time`` ``(sec, nanosec)``, range-checked."""
    sec, nanosec = divmod(seconds_to_ns(stamp_s), NS_PER_S)
    if not INT32_MIN <= sec <= INT32_MAX:
        raise InvalidMessageError(f"stamp_s: out of builtin_interfaces/Time range ({stamp_s!r})")
    return sec, nanosec


def time_to_msg(stamp_s: float) -> Time:
    """Sim seconds to ``builtin_interfaces/Time`` (via exact integer nanoseconds)."""
    sec, nanosec = split_ns(stamp_s)
    return ros().Time(sec=sec, nanosec=nanosec)


def stamp_ns(time: Any) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` (any object with sec, nanosec)."""
    return operator.index(time.sec) * NS_PER_S + operator.index(time.nanosec)


def time_from_msg(time: Any) -> float:
    """``builtin_interfaces/Time`` to sim seconds."""
    return ns_to_seconds(stamp_ns(time))


def header(stamp_s: float, frame_id: str = ROAD_FRAME) -> Header:
    """A ``std_msgs/Header`` with the sim time ``stamp_s`` and frame ``road``."""
    return ros().Header(stamp=time_to_msg(stamp_s), frame_id=frame_id)
