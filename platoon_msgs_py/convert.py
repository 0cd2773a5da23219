"""Core dataclasses (:mod:`platoon.types`) <-> ``platoon_msgs`` ROS messages.

``*_to_msg`` builds an rclpy message; it imports the generated ``platoon_msgs`` (and
``std_msgs``, ``builtin_interfaces``) on first use, so importing this module needs no ROS.
``*_from_msg`` reads attributes only, so it accepts rclpy messages and the objects rosbags
deserializes alike (arrays may be ``array.array``, numpy arrays or sequences).

Validation: every ``*_from_msg`` first runs the matching ``validate_*`` (unless
``validate=False``), and every ``*_to_msg`` checks the dataclass. Both raise
:class:`InvalidMessageError` (a ``ValueError``) with a one-line message that names the message
type and field, e.g. ``V2VBeacon.speed_mps: not finite (nan)``. A node catches it, logs it
and drops the message; it must not crash on a bad input. Floating-point fields must be finite,
except the measurement fields of a ``Sensing`` whose ``valid`` is false (meaningless then, so
anything is carried through); integers must fit their wire type; enums must be known values.

Sim time: seconds (float) <-> ``builtin_interfaces/Time`` goes through integer nanoseconds,
``round(stamp_s * 1e9)``, split exactly into ``sec`` and ``nanosec``. Hence ns -> s -> ns is
exact (tested up to 2**50 ns, 13 days), and s -> ns -> s returns the double nearest to the stamp's
whole nanoseconds, i.e. is exact for ns-quantised stamps and idempotent after one pass.

Precision: ``length_m`` is ``float32`` on the wire, so a length comes back as the nearest
float32 (4.5 stays 4.5, 4.7 becomes 4.699999809...).
"""

from __future__ import annotations

import array
import functools
import math
import operator
from types import ModuleType, SimpleNamespace
from typing import TYPE_CHECKING, Any, Final, Literal

import numpy as np
from numpy.typing import NDArray

from platoon.types import (
    Beacon,
    Command,
    CommandKind,
    EventKind,
    FormationStep,
    PlatoonStatus,
    Role,
    Sensing,
    VehicleClass,
    WorldEvent,
    WorldSnapshot,
)
from platoon_msgs_py import ROAD_FRAME

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time
    from platoon_msgs.msg import FormationStep as FormationStepMsg
    from platoon_msgs.msg import PlatoonCommand, V2VBeacon, WorldState
    from platoon_msgs.msg import PlatoonStatus as PlatoonStatusMsg
    from platoon_msgs.msg import Sensing as SensingMsg
    from platoon_msgs.msg import WorldEvent as WorldEventMsg
    from std_msgs.msg import Header

__all__ = [
    "InvalidMessageError",
    "beacon_from_msg",
    "beacon_to_msg",
    "command_from_msg",
    "command_to_msg",
    "event_from_msg",
    "event_to_msg",
    "formation_step_from_msg",
    "formation_step_to_msg",
    "header",
    "ns_to_seconds",
    "seconds_to_ns",
    "sensing_from_msg",
    "sensing_to_msg",
    "stamp_ns",
    "status_from_msg",
    "status_to_msg",
    "time_from_msg",
    "time_to_msg",
    "validate_beacon",
    "validate_command",
    "validate_event",
    "validate_formation_step",
    "validate_sensing",
    "validate_status",
    "validate_world_state",
    "world_from_msg",
    "world_to_msg",
]

NS_PER_S: Final = 1_000_000_000
_INT32_MIN: Final = -(2**31)
_INT32_MAX: Final = 2**31 - 1
_FLOAT32_MAX: Final = float(np.finfo(np.float32).max)

_ROLES: Final = frozenset(int(r) for r in Role)
_KINDS: Final = frozenset(int(k) for k in CommandKind)
_CLASSES: Final = frozenset(int(c) for c in VehicleClass)
_EVENTS: Final = frozenset(int(k) for k in EventKind)


class InvalidMessageError(ValueError):
    """A message or dataclass field out of range; the text names ``Type.field``."""


# --- generated message classes, imported on first use ------------------------------------


@functools.cache
def _ros() -> SimpleNamespace:
    import builtin_interfaces.msg
    import platoon_msgs.msg
    import std_msgs.msg

    return SimpleNamespace(
        Time=builtin_interfaces.msg.Time,
        Header=std_msgs.msg.Header,
        msg=platoon_msgs.msg,
    )


def _msg_module() -> ModuleType:
    module: ModuleType = _ros().msg
    return module


# --- checks --------------------------------------------------------------------------------


def _fail(where: str, field: str, what: str) -> InvalidMessageError:
    return InvalidMessageError(f"{where}.{field}: {what}")


def _finite(where: str, field: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise _fail(where, field, f"not a number ({value!r})") from None
    if not math.isfinite(x):
        raise _fail(where, field, f"not finite ({x!r})")
    return x


def _finite32(where: str, field: str, value: Any) -> float:
    x = _finite(where, field, value)
    if abs(x) > _FLOAT32_MAX:
        raise _fail(where, field, f"out of float32 range ({x!r})")
    return x


def _uint(where: str, field: str, value: Any, bits: int) -> int:
    try:
        i = operator.index(value)
    except TypeError:
        raise _fail(where, field, f"not an integer ({value!r})") from None
    if not 0 <= i < (1 << bits):
        raise _fail(where, field, f"out of uint{bits} range ({i})")
    return i


def _int(where: str, field: str, value: Any, bits: int) -> int:
    try:
        i = operator.index(value)
    except TypeError:
        raise _fail(where, field, f"not an integer ({value!r})") from None
    if not -(1 << (bits - 1)) <= i < (1 << (bits - 1)):
        raise _fail(where, field, f"out of int{bits} range ({i})")
    return i


def _enum(where: str, field: str, value: Any, known: frozenset[int]) -> int:
    try:
        i = operator.index(value)
    except TypeError:
        raise _fail(where, field, f"not an integer ({value!r})") from None
    if i not in known:
        raise _fail(where, field, f"unknown value {i} (known: {sorted(known)})")
    return i


def _check_stamp(where: str, msg: Any) -> None:
    stamp = msg.header.stamp
    nanosec = operator.index(stamp.nanosec)
    if not 0 <= nanosec < NS_PER_S:
        raise _fail(where, "header.stamp.nanosec", f"out of [0, 1e9) ({nanosec})")


# --- time ----------------------------------------------------------------------------------


def seconds_to_ns(stamp_s: float) -> int:
    """Sim seconds to integer nanoseconds (nearest)."""
    if not math.isfinite(stamp_s):
        raise InvalidMessageError(f"stamp_s: not finite ({stamp_s!r})")
    return round(stamp_s * NS_PER_S)


def ns_to_seconds(ns: int) -> float:
    """Integer nanoseconds to sim seconds (the double nearest to ``ns / 1e9``)."""
    return ns / NS_PER_S  # int / int: correctly rounded


def time_to_msg(stamp_s: float) -> Time:
    """Sim seconds to ``builtin_interfaces/Time`` (via exact integer nanoseconds)."""
    sec, nanosec = divmod(seconds_to_ns(stamp_s), NS_PER_S)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise InvalidMessageError(f"stamp_s: out of builtin_interfaces/Time range ({stamp_s!r})")
    return _ros().Time(sec=sec, nanosec=nanosec)


def stamp_ns(time: Any) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` (any object with sec, nanosec)."""
    return operator.index(time.sec) * NS_PER_S + operator.index(time.nanosec)


def time_from_msg(time: Any) -> float:
    """``builtin_interfaces/Time`` to sim seconds."""
    return ns_to_seconds(stamp_ns(time))


def header(stamp_s: float, frame_id: str = ROAD_FRAME) -> Header:
    """A ``std_msgs/Header`` with the sim time ``stamp_s`` and frame ``road``."""
    return _ros().Header(stamp=time_to_msg(stamp_s), frame_id=frame_id)


# --- V2VBeacon -----------------------------------------------------------------------------


def beacon_to_msg(beacon: Beacon) -> V2VBeacon:
    """A :class:`~platoon.types.Beacon` as a ``platoon_msgs/msg/V2VBeacon``."""
    w = "Beacon"
    return _msg_module().V2VBeacon(
        header=header(beacon.stamp_s),
        vehicle_id=_uint(w, "vehicle_id", beacon.vehicle_id, 32),
        lane=_int(w, "lane", beacon.lane, 8),
        position_m=_finite(w, "position_m", beacon.position_m),
        speed_mps=_finite(w, "speed_mps", beacon.speed_mps),
        accel_mps2=_finite(w, "accel_mps2", beacon.accel_mps2),
        length_m=_finite32(w, "length_m", beacon.length_m),
        platoon_id=_uint(w, "platoon_id", beacon.platoon_id, 32),
        platoon_index=_uint(w, "platoon_index", beacon.platoon_index, 16),
        role=_enum(w, "role", beacon.role, _ROLES),
        seq=_uint(w, "seq", beacon.seq, 32),
        step=_uint(w, "step", beacon.step, 64),
    )


def validate_beacon(msg: Any) -> None:
    """Raise :class:`InvalidMessageError` if a ``V2VBeacon`` has a bad field."""
    w = "V2VBeacon"
    _check_stamp(w, msg)
    _finite(w, "position_m", msg.position_m)
    _finite(w, "speed_mps", msg.speed_mps)
    _finite(w, "accel_mps2", msg.accel_mps2)
    _finite(w, "length_m", msg.length_m)
    _enum(w, "role", msg.role, _ROLES)


def beacon_from_msg(msg: Any, *, validate: bool = True) -> Beacon:
    """A ``V2VBeacon`` as a :class:`~platoon.types.Beacon` (validated first)."""
    if validate:
        validate_beacon(msg)
    return Beacon(
        vehicle_id=int(msg.vehicle_id),
        lane=int(msg.lane),
        position_m=float(msg.position_m),
        speed_mps=float(msg.speed_mps),
        accel_mps2=float(msg.accel_mps2),
        length_m=float(msg.length_m),
        platoon_id=int(msg.platoon_id),
        platoon_index=int(msg.platoon_index),
        role=Role(int(msg.role)),
        seq=int(msg.seq),
        stamp_s=time_from_msg(msg.header.stamp),
        step=int(msg.step),
    )


# --- Sensing -------------------------------------------------------------------------------

_AHEAD_FLOATS: Final = ("gap_m", "spacing_m", "ahead_speed_mps", "ahead_accel_mps2")
"""Meaningless (and carried as they are, inf and nan too) when ``valid`` is false."""
_OWN_FLOATS: Final = ("own_position_m", "own_speed_mps", "hold_speed_mps")
"""Always checked."""


def sensing_to_msg(sensing: Sensing) -> SensingMsg:
    """A :class:`~platoon.types.Sensing` as a ``platoon_msgs/msg/Sensing``.

    With ``valid`` false the measurement fields of the vehicle ahead are carried as they are.
    """
    w = "Sensing"
    valid = bool(sensing.valid)
    ahead = {f: getattr(sensing, f) for f in _AHEAD_FLOATS}
    checked = (
        {f: _finite(w, f, v) for f, v in ahead.items()}
        if valid
        else {f: float(v) for f, v in ahead.items()}
    )
    capped = sensing.speed_cap_mps != math.inf  # nan and -inf are caps, and rejected
    return _msg_module().Sensing(
        header=header(sensing.stamp_s),
        vehicle_id=_uint(w, "vehicle_id", sensing.vehicle_id, 32),
        valid=valid,
        ahead_id=_uint(w, "ahead_id", sensing.ahead_id, 32),
        step=_uint(w, "step", sensing.step, 64),
        own_position_m=_finite(w, "own_position_m", sensing.own_position_m),
        own_speed_mps=_finite(w, "own_speed_mps", sensing.own_speed_mps),
        hold=bool(sensing.hold),
        hold_speed_mps=_finite(w, "hold_speed_mps", sensing.hold_speed_mps),
        command_seq=_uint(w, "command_seq", sensing.command_seq, 32),
        on_road=bool(sensing.on_road),
        own_lane=_int(w, "own_lane", sensing.own_lane, 8),
        speed_capped=capped,
        speed_cap_mps=_finite(w, "speed_cap_mps", sensing.speed_cap_mps) if capped else 0.0,
        **checked,
    )


def validate_sensing(msg: Any) -> None:
    """Raise :class:`InvalidMessageError` if a ``Sensing`` has a bad field.

    The measurements of the vehicle ahead are only checked when ``valid`` is true.
    """
    w = "Sensing"
    _check_stamp(w, msg)
    if msg.valid:
        for f in _AHEAD_FLOATS:
            _finite(w, f, getattr(msg, f))
    for f in _OWN_FLOATS:
        _finite(w, f, getattr(msg, f))
    if msg.speed_capped:
        _finite(w, "speed_cap_mps", msg.speed_cap_mps)


def sensing_from_msg(msg: Any, *, validate: bool = True) -> Sensing:
    """A ``Sensing`` message as a :class:`~platoon.types.Sensing` (validated first)."""
    if validate:
        validate_sensing(msg)
    return Sensing(
        vehicle_id=int(msg.vehicle_id),
        valid=bool(msg.valid),
        ahead_id=int(msg.ahead_id),
        gap_m=float(msg.gap_m),
        spacing_m=float(msg.spacing_m),
        ahead_speed_mps=float(msg.ahead_speed_mps),
        ahead_accel_mps2=float(msg.ahead_accel_mps2),
        stamp_s=time_from_msg(msg.header.stamp),
        step=int(msg.step),
        own_position_m=float(msg.own_position_m),
        own_speed_mps=float(msg.own_speed_mps),
        hold=bool(msg.hold),
        hold_speed_mps=float(msg.hold_speed_mps),
        command_seq=int(msg.command_seq),
        on_road=bool(msg.on_road),
        own_lane=int(msg.own_lane),
        speed_cap_mps=float(msg.speed_cap_mps) if msg.speed_capped else math.inf,
    )


# --- PlatoonCommand ------------------------------------------------------------------------


def command_to_msg(command: Command) -> PlatoonCommand:
    """A :class:`~platoon.types.Command` as a ``platoon_msgs/msg/PlatoonCommand``."""
    w = "Command"
    return _msg_module().PlatoonCommand(
        header=header(command.stamp_s),
        vehicle_id=_uint(w, "vehicle_id", command.vehicle_id, 32),
        kind=_enum(w, "kind", command.kind, _KINDS),
        platoon_id=_uint(w, "platoon_id", command.platoon_id, 32),
        target_vehicle_id=_uint(w, "target_vehicle_id", command.target_vehicle_id, 32),
        target_lane=_uint(w, "target_lane", command.target_lane, 8),
        catchup_speed_mps=_finite(w, "catchup_speed_mps", command.catchup_speed_mps),
        catchup_timeout_s=_finite(w, "catchup_timeout_s", command.catchup_timeout_s),
        seq=_uint(w, "seq", command.seq, 32),
        platoon_index=_uint(w, "platoon_index", command.platoon_index, 16),
    )


def validate_command(msg: Any) -> None:
    """Raise :class:`InvalidMessageError` if a ``PlatoonCommand`` has a bad field."""
    w = "PlatoonCommand"
    _check_stamp(w, msg)
    _enum(w, "kind", msg.kind, _KINDS)
    _finite(w, "catchup_speed_mps", msg.catchup_speed_mps)
    _finite(w, "catchup_timeout_s", msg.catchup_timeout_s)


def command_from_msg(msg: Any, *, validate: bool = True) -> Command:
    """A ``PlatoonCommand`` as a :class:`~platoon.types.Command` (validated first)."""
    if validate:
        validate_command(msg)
    return Command(
        vehicle_id=int(msg.vehicle_id),
        kind=CommandKind(int(msg.kind)),
        platoon_id=int(msg.platoon_id),
        target_vehicle_id=int(msg.target_vehicle_id),
        target_lane=int(msg.target_lane),
        catchup_speed_mps=float(msg.catchup_speed_mps),
        catchup_timeout_s=float(msg.catchup_timeout_s),
        seq=int(msg.seq),
        stamp_s=time_from_msg(msg.header.stamp),
        platoon_index=int(msg.platoon_index),
    )


# --- FormationStep -------------------------------------------------------------------------


def formation_step_to_msg(step: FormationStep) -> FormationStepMsg:
    """A :class:`~platoon.types.FormationStep` as a ``platoon_msgs/msg/FormationStep``."""
    w = "FormationStep"
    if len(step.command_seqs) != len(step.vehicle_ids):
        what = f"length {len(step.command_seqs)} != len(vehicle_ids) {len(step.vehicle_ids)}"
        raise _fail(w, "command_seqs", what)
    ids = [_uint(w, f"vehicle_ids[{i}]", v, 32) for i, v in enumerate(step.vehicle_ids)]
    seqs = [_uint(w, f"command_seqs[{i}]", v, 32) for i, v in enumerate(step.command_seqs)]
    return _msg_module().FormationStep(
        header=header(step.stamp_s),
        step=_uint(w, "step", step.step, 64),
        vehicle_ids=array.array("I", ids),
        command_seqs=array.array("I", seqs),
    )


def validate_formation_step(msg: Any) -> None:
    """Raise :class:`InvalidMessageError` if a ``FormationStep`` has a bad field."""
    w = "FormationStep"
    _check_stamp(w, msg)
    if len(msg.command_seqs) != len(msg.vehicle_ids):
        what = f"length {len(msg.command_seqs)} != len(vehicle_ids) {len(msg.vehicle_ids)}"
        raise _fail(w, "command_seqs", what)


def formation_step_from_msg(msg: Any, *, validate: bool = True) -> FormationStep:
    """A ``FormationStep`` message as a :class:`~platoon.types.FormationStep`."""
    if validate:
        validate_formation_step(msg)
    return FormationStep(
        step=int(msg.step),
        stamp_s=time_from_msg(msg.header.stamp),
        vehicle_ids=tuple(int(v) for v in msg.vehicle_ids),
        command_seqs=tuple(int(v) for v in msg.command_seqs),
    )


# --- WorldEvent ----------------------------------------------------------------------------


def event_to_msg(event: WorldEvent) -> WorldEventMsg:
    """A :class:`~platoon.types.WorldEvent` as a ``platoon_msgs/msg/WorldEvent``."""
    w = "WorldEvent"
    if not isinstance(event.detail, str):
        raise _fail(w, "detail", f"not a str ({type(event.detail).__name__})")
    return _msg_module().WorldEvent(
        header=header(event.stamp_s),
        step=_uint(w, "step", event.step, 64),
        kind=_enum(w, "kind", event.kind, _EVENTS),
        vehicle_id=_uint(w, "vehicle_id", event.vehicle_id, 32),
        detail=event.detail,
    )


def validate_event(msg: Any) -> None:
    """Raise :class:`InvalidMessageError` if a ``WorldEvent`` has a bad field."""
    w = "WorldEvent"
    _check_stamp(w, msg)
    _enum(w, "kind", msg.kind, _EVENTS)


def event_from_msg(msg: Any, *, validate: bool = True) -> WorldEvent:
    """A ``WorldEvent`` message as a :class:`~platoon.types.WorldEvent` (validated first)."""
    if validate:
        validate_event(msg)
    return WorldEvent(
        step=int(msg.step),
        stamp_s=time_from_msg(msg.header.stamp),
        kind=EventKind(int(msg.kind)),
        vehicle_id=int(msg.vehicle_id),
        detail=str(msg.detail),
    )


# --- PlatoonStatus -------------------------------------------------------------------------


def status_to_msg(status: PlatoonStatus) -> PlatoonStatusMsg:
    """A :class:`~platoon.types.PlatoonStatus` as a ``platoon_msgs/msg/PlatoonStatus``."""
    w = "PlatoonStatus"
    members = array.array(
        "I", [_uint(w, f"member_ids[{i}]", m, 32) for i, m in enumerate(status.member_ids)]
    )
    return _msg_module().PlatoonStatus(
        header=header(status.stamp_s),
        platoon_id=_uint(w, "platoon_id", status.platoon_id, 32),
        leader_id=_uint(w, "leader_id", status.leader_id, 32),
        member_ids=members,
        lane=_uint(w, "lane", status.lane, 8),
        speed_mps=_finite(w, "speed_mps", status.speed_mps),
        max_size=_uint(w, "max_size", status.max_size, 16),
    )


def validate_status(msg: Any) -> None:
    """Raise :class:`InvalidMessageError` if a ``PlatoonStatus`` has a bad field."""
    w = "PlatoonStatus"
    _check_stamp(w, msg)
    _finite(w, "speed_mps", msg.speed_mps)


def status_from_msg(msg: Any, *, validate: bool = True) -> PlatoonStatus:
    """A ``PlatoonStatus`` message as a :class:`~platoon.types.PlatoonStatus`."""
    if validate:
        validate_status(msg)
    return PlatoonStatus(
        platoon_id=int(msg.platoon_id),
        leader_id=int(msg.leader_id),
        member_ids=tuple(int(m) for m in msg.member_ids),
        lane=int(msg.lane),
        speed_mps=float(msg.speed_mps),
        max_size=int(msg.max_size),
        stamp_s=time_from_msg(msg.header.stamp),
    )


# --- WorldState ----------------------------------------------------------------------------

# field -> (array typecode on the wire (== numpy char code), core dtype)
_WORLD_ARRAYS: Final[dict[str, tuple[str, type[np.generic]]]] = {
    "vehicle_id": ("I", np.int64),
    "vehicle_class": ("B", np.int64),
    "lane": ("b", np.int64),
    "position_m": ("d", np.float64),
    "speed_mps": ("d", np.float64),
    "accel_mps2": ("d", np.float64),
    "length_m": ("f", np.float64),
    "platoon_id": ("I", np.int64),
    "role": ("B", np.int64),
    "fuel_rate_lps": ("d", np.float64),
}
_WORLD_ENUMS: Final = {"vehicle_class": _CLASSES, "role": _ROLES}


def _first_bad(mask: NDArray[np.bool_]) -> int:
    return int(np.flatnonzero(mask)[0])


def _pack(where: str, field: str, values: Any, typecode: str) -> array.array[Any]:
    """A 1-D numeric array as the ``array.array`` rclpy stores, range-checked, fast."""
    a = np.asarray(values)
    if a.ndim != 1:
        raise _fail(where, field, f"must be 1-D, got shape {a.shape}")
    wire = np.dtype(typecode)
    if wire.kind == "f":
        if a.dtype.kind not in "fiub":
            raise _fail(where, field, f"not numeric (dtype {a.dtype})")
        a64 = a.astype(np.float64, copy=False)
        bad = ~np.isfinite(a64)
        if wire.itemsize == 4:
            bad |= np.abs(a64) > _FLOAT32_MAX
        if bad.any():
            i = _first_bad(bad)
            raise _fail(where, f"{field}[{i}]", f"not finite or out of range ({a64[i]!r})")
    else:
        if a.dtype.kind not in "iub":
            raise _fail(where, field, f"not integer (dtype {a.dtype})")
        if a.size:
            info = np.iinfo(wire)
            a_int = a.astype(np.int64, copy=False)
            bad = (a_int < info.min) | (a_int > info.max)
            if bad.any():
                i = _first_bad(bad)
                raise _fail(where, f"{field}[{i}]", f"out of {wire} range ({a_int[i]})")
        enum = _WORLD_ENUMS.get(field)
        if enum is not None and a.size:
            bad = ~np.isin(a, list(enum))
            if bad.any():
                i = _first_bad(bad)
                what = f"unknown value {a[i]} (known: {sorted(enum)})"
                raise _fail(where, f"{field}[{i}]", what)
    return array.array(typecode, np.ascontiguousarray(a, dtype=wire).tobytes())


def world_to_msg(snapshot: WorldSnapshot) -> WorldState:
    """A :class:`~platoon.types.WorldSnapshot` as a ``platoon_msgs/msg/WorldState``."""
    w = "WorldSnapshot"
    n = len(snapshot.vehicle_id)
    packed: dict[str, array.array[Any]] = {}
    for field, (typecode, _) in _WORLD_ARRAYS.items():
        values = getattr(snapshot, field)
        if len(values) != n:
            raise _fail(w, field, f"length {len(values)} != len(vehicle_id) {n}")
        packed[field] = _pack(w, field, values, typecode)
    return _msg_module().WorldState(
        header=header(snapshot.stamp_s),
        step=_uint(w, "step", snapshot.step, 64),
        collisions=_uint(w, "collisions", snapshot.collisions, 32),
        **packed,
    )


def _unpack(values: Any, dtype: type[np.generic]) -> NDArray[Any]:
    # array.array and numpy arrays go through the buffer protocol (no per-element work).
    return np.array(values, dtype=dtype)


def validate_world_state(msg: Any) -> None:
    """Raise :class:`InvalidMessageError` if a ``WorldState`` has a bad field."""
    w = "WorldState"
    _check_stamp(w, msg)
    n = len(msg.vehicle_id)
    for field, (_, dtype) in _WORLD_ARRAYS.items():
        values = getattr(msg, field)
        if len(values) != n:
            raise _fail(w, field, f"length {len(values)} != len(vehicle_id) {n}")
        if dtype is np.float64 and n:
            a = np.asarray(values, dtype=np.float64)
            bad = ~np.isfinite(a)
            if bad.any():
                i = _first_bad(bad)
                raise _fail(w, f"{field}[{i}]", f"not finite ({a[i]!r})")
    for field, known in _WORLD_ENUMS.items():
        values = np.asarray(getattr(msg, field), dtype=np.int64)
        if values.size:
            bad = ~np.isin(values, list(known))
            if bad.any():
                i = _first_bad(bad)
                raise _fail(w, f"{field}[{i}]", f"unknown value {values[i]}")


def world_from_msg(msg: Any, *, validate: bool = True) -> WorldSnapshot:
    """A ``WorldState`` as a :class:`~platoon.types.WorldSnapshot` (arrays are copies)."""
    if validate:
        validate_world_state(msg)
    i64, f64 = np.int64, np.float64
    return WorldSnapshot(
        step=int(msg.step),
        stamp_s=time_from_msg(msg.header.stamp),
        collisions=int(msg.collisions),
        vehicle_id=_unpack(msg.vehicle_id, i64),
        vehicle_class=_unpack(msg.vehicle_class, i64),
        lane=_unpack(msg.lane, i64),
        position_m=_unpack(msg.position_m, f64),
        speed_mps=_unpack(msg.speed_mps, f64),
        accel_mps2=_unpack(msg.accel_mps2, f64),
        length_m=_unpack(msg.length_m, f64),
        platoon_id=_unpack(msg.platoon_id, i64),
        role=_unpack(msg.role, i64),
        fuel_rate_lps=_unpack(msg.fuel_rate_lps, f64),
    )


def peek_beacon_vehicle_id(raw: bytes) -> int:
    """The sender id of a serialized ``V2VBeacon`` without deserializing it (a cheap filter).

    CDR layout: 4-byte encapsulation header, then Header (int32 sec, uint32 nanosec, string
    frame_id as uint32 length + bytes), then uint32 vehicle_id at the next 4-byte boundary.
    """
    if len(raw) < 20:
        raise InvalidMessageError(f"V2VBeacon: {len(raw)} bytes is too short")
    order: Literal["little", "big"] = "little" if raw[1] & 1 else "big"
    n = int.from_bytes(raw[12:16], order)
    offset = 16 + ((n + 3) & ~3)  # the string's bytes start at 16; align to 4 within the body
    if offset + 4 > len(raw):
        raise InvalidMessageError("V2VBeacon: truncated before vehicle_id")
    return int.from_bytes(raw[offset : offset + 4], order)
