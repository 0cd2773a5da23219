"""The channel table: every topic of the system with its message type, QoS and converter.

One row (a :class:`Channel`) per topic, fleet-wide or per vehicle (``/vehicle_{id}/<name>``):
the topic, the message and its field specification (:mod:`platoon_msgs_py.fields`, in ``.msg``
order, carrying a dataclass of :mod:`platoon.types`), and the QoS (:mod:`platoon_msgs_py.qos`;
a second one where real time differs from lockstep). Everything else derives from it: the
nodes convert with ``BEACONS.to_msg(beacon)`` / ``BEACONS.from_msg(msg)`` and publish with
``BEACONS.profile(lockstep)``; the recorder records every row with its offered QoS; replay,
decoding (the types to register) and render take their types and topics from here.

Adding a message: its ``.msg`` and CMakeLists line (``ros_ws/src/platoon_msgs``), its dataclass
in :mod:`platoon.types`, one row here, and the node that publishes it.

Importing this module imports no ROS (rclpy, the generated messages and rosbags load on use).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final, Generic, TypeVar

import numpy as np

from platoon.types import (
    Beacon,
    Command,
    CommandKind,
    EventKind,
    FormationStep,
    LinkMode,
    PlatoonStatus,
    Role,
    Sensing,
    VehicleClass,
    VehicleParams,
    WorldEvent,
    WorldSnapshot,
)
from platoon_msgs_py import qos
from platoon_msgs_py.fields import (
    BOOL,
    F32,
    F64,
    I8,
    U8,
    U16,
    U32,
    U64,
    Array,
    Enum,
    Float,
    Int,
    Message,
    OptionalFloat,
    String,
)
from platoon_msgs_py.qos import Qos
from platoon_msgs_py.topics import VEHICLE_PREFIX, vehicle_id_of_topic, vehicle_namespace

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

__all__ = [
    "BEACONS",
    "CHANNELS",
    "CLOCK",
    "COMMAND",
    "FIXED",
    "FORMATION_STEP",
    "MESSAGES",
    "PER_VEHICLE",
    "SENSING",
    "STATUS",
    "VEHICLE_PARAMS",
    "WORLD_EVENTS",
    "WORLD_STATE",
    "Channel",
    "of_topic",
]

T = TypeVar("T")

PER_VEHICLE_PATTERN: Final = VEHICLE_PREFIX + "{id}/"
"""How a per-vehicle topic starts in the table: ``/vehicle_{id}/sensing``."""


@dataclass(frozen=True)
class Channel(Generic[T]):
    """One topic: its name (or per-vehicle pattern), message, QoS, and the conversions."""

    topic: str
    msg: Message[T] | str  #: the message spec, or a foreign type's name (``/clock``)
    qos: Qos  #: what publishers offer in lockstep (and in real time unless realtime_qos)
    realtime_qos: Qos | None = None

    def __post_init__(self) -> None:
        bad_pattern = "{" in self.relative or (self.per_vehicle and "/" in self.relative)
        if bad_pattern or not self.topic.startswith("/"):
            raise ValueError(f"bad topic {self.topic!r} (absolute, or /vehicle_{{id}}/<name>)")

    @property
    def per_vehicle(self) -> bool:
        """One topic per vehicle (``/vehicle_<id>/...``) rather than one for the fleet."""
        return self.topic.startswith(PER_VEHICLE_PATTERN)

    @property
    def relative(self) -> str:
        """The name inside the vehicle's namespace (``sensing``); a fixed topic's own name."""
        return self.topic[len(PER_VEHICLE_PATTERN) :] if self.per_vehicle else self.topic

    def topic_for(self, vehicle_id: int) -> str:
        """The absolute topic of one vehicle, ``/vehicle_<id>/<relative>``."""
        if not self.per_vehicle:
            raise TypeError(f"{self.topic} is not a per-vehicle topic")
        return f"{vehicle_namespace(vehicle_id)}/{self.relative}"

    @property
    def type_name(self) -> str:
        """The message type, ``pkg/msg/Type``."""
        return self.msg if isinstance(self.msg, str) else self.msg.type_name

    @property
    def message(self) -> Message[T]:
        """The message spec (a ``TypeError`` for a foreign type, which has no converter)."""
        if isinstance(self.msg, str):
            raise TypeError(f"{self.topic}: {self.msg} has no converter here")
        return self.msg

    def qos_for(self, lockstep: bool = True) -> Qos:
        """The QoS publishers of this topic offer in lockstep or in real time."""
        return self.qos if lockstep or self.realtime_qos is None else self.realtime_qos

    def profile(self, lockstep: bool = True) -> QoSProfile:
        """:meth:`qos_for` as an ``rclpy.qos.QoSProfile`` (shared: do not modify it)."""
        return self.qos_for(lockstep).profile()

    def to_msg(self, obj: T) -> Any:
        """``obj`` as an rclpy message, checked (see :meth:`.fields.Message.to_msg`)."""
        return self.message.to_msg(obj)

    def from_msg(self, msg: Any, *, validate: bool = True) -> T:
        """A message (rclpy, rosbags or any object with the fields) as the dataclass."""
        return self.message.from_msg(msg, validate=validate)

    def validate(self, msg: Any) -> None:
        """Raise :class:`~platoon_msgs_py.convert.InvalidMessageError` on a bad field."""
        self.message.validate(msg)

    def encode(self, obj: T) -> bytes:
        """``obj`` as CDR bytes without rclpy (rosbags): the values ``to_msg`` gives."""
        from platoon_msgs_py import decode as cdr

        return cdr.encode(self.message, obj)

    def decode(self, data: bytes | memoryview, *, strict: bool = True) -> T:
        """CDR bytes (a raw subscription, a recording) as the dataclass, validated."""
        from platoon_msgs_py import decode as cdr

        return self.from_msg(cdr.deserialize(data, self.type_name, strict=strict))


def _column(of: Int | Float | Enum) -> Array:
    """A WorldState vehicle array: numpy in the core, parallel to the others."""
    return Array(of, np.float64 if isinstance(of, Float) else np.int64, parallel=True)


ROLE: Final = Enum(Role, prefix="ROLE_")
LINK_MODE: Final = Enum(LinkMode, prefix="LINK_")

# --- the table ------------------------------------------------------------------------------

BEACONS: Final = Channel(
    "/vehicle_{id}/beacon",
    Message.define(
        "V2VBeacon",
        Beacon,
        vehicle_id=U32,
        lane=I8,
        position_m=F64,
        speed_mps=F64,
        accel_mps2=F64,
        length_m=F32,
        platoon_id=U32,
        platoon_index=U16,
        role=ROLE,
        seq=U32,
        step=U64,
        link_mode=LINK_MODE,
        distrusted_id=U32,
    ),
    qos.BEACON_LOCKSTEP,
    realtime_qos=qos.V2V,
)
"""A CAV's V2V state, on its own topic: a receiver subscribes to the vehicles it needs (the
world and the recorder to all), so no CAV reads the fleet's beacons (N^2)."""

_AHEAD: Final = Float(finite_if="valid")  # meaningless (and carried as is) when not valid

SENSING: Final = Channel(
    "/vehicle_{id}/sensing",
    Message.define(
        "Sensing",
        Sensing,
        vehicle_id=U32,
        valid=BOOL,
        ahead_id=U32,
        gap_m=_AHEAD,
        spacing_m=_AHEAD,
        ahead_speed_mps=_AHEAD,
        ahead_accel_mps2=_AHEAD,
        step=U64,
        own_position_m=F64,
        own_speed_mps=F64,
        own_lane=I8,
        speed_cap_mps=OptionalFloat(flag="speed_capped"),
        hold=BOOL,
        hold_speed_mps=F64,
        command_seq=U32,
        on_road=BOOL,
        ahead_connected=BOOL,
        fallback=BOOL,
    ),
    qos.LOCKSTEP,
    realtime_qos=qos.V2V,
)
"""The world's radar-like sensing for one CAV (and its localisation, hold, speed cap)."""

COMMAND: Final = Channel(
    "/vehicle_{id}/command",
    Message.define(
        "PlatoonCommand",
        Command,
        vehicle_id=U32,
        kind=Enum(CommandKind, prefix="KIND_"),
        platoon_id=U32,
        target_vehicle_id=U32,
        target_lane=U8,
        catchup_speed_mps=F64,
        catchup_timeout_s=F64,
        seq=U32,
        platoon_index=U16,
    ),
    qos.COMMAND,
)
"""The coordinator's commands to one CAV."""

STATUS: Final = Channel(
    "/platoon/status",
    Message.define(
        "PlatoonStatus",
        PlatoonStatus,
        platoon_id=U32,
        leader_id=U32,
        member_ids=Array(U32),
        lane=U8,
        speed_mps=F64,
        max_size=U16,
    ),
    qos.STATUS,
)
"""One message per platoon, from the coordinator (latched)."""

WORLD_STATE: Final = Channel(
    "/world/state",
    Message.define(
        "WorldState",
        WorldSnapshot,
        step=U64,
        collisions=U32,
        vehicle_id=_column(U32),
        vehicle_class=_column(Enum(VehicleClass, prefix="CLASS_")),
        lane=_column(I8),
        position_m=_column(F64),
        speed_mps=_column(F64),
        accel_mps2=_column(F64),
        length_m=_column(F32),
        platoon_id=_column(U32),
        role=_column(ROLE),
        fuel_rate_lps=_column(F64),
        link_mode=_column(LINK_MODE),
    ),
    qos.WORLD_STATE,
)
"""Ground truth of every vehicle, once per sim step (parallel arrays)."""

FORMATION_STEP: Final = Channel(
    "/platoon/formation_step",
    Message.define(
        "FormationStep",
        FormationStep,
        step=U64,
        vehicle_ids=Array(U32, parallel=True),
        command_seqs=Array(U32, parallel=True),
    ),
    qos.FORMATION_STEP,
)
"""The coordinator's lockstep barrier, once per sim step."""

WORLD_EVENTS: Final = Channel(
    "/world/events",
    Message.define(
        "WorldEvent",
        WorldEvent,
        step=U64,
        kind=Enum(EventKind, prefix="KIND_"),
        vehicle_id=U32,
        detail=String(),
    ),
    qos.WORLD_EVENTS,
)
"""Takeovers, collisions, vehicles entering and leaving."""

VEHICLE_PARAMS: Final = Channel(
    "/vehicle_{id}/params",
    Message.define(
        "VehicleParams",
        VehicleParams,
        vehicle_id=U32,
        mass_kg=F64,
        power_kw=F64,
        time_gap_s=F64,
        gain_per_s=F64,
    ),
    qos.LATCHED,
)
"""A CAV node's announced parameters (latched)."""

CLOCK: Final[Channel[object]] = Channel("/clock", "rosgraph_msgs/msg/Clock", qos.CLOCK)
"""Sim time, published by the world node (``use_sim_time``)."""

CHANNELS: Final[tuple[Channel[Any], ...]] = (
    BEACONS,
    SENSING,
    COMMAND,
    STATUS,
    WORLD_STATE,
    FORMATION_STEP,
    WORLD_EVENTS,
    VEHICLE_PARAMS,
    CLOCK,
)
"""Every channel of the system."""

# --- derived --------------------------------------------------------------------------------

FIXED: Final = tuple(c for c in CHANNELS if not c.per_vehicle)
"""The fleet-wide channels (a recorder subscribes to these from the start)."""
PER_VEHICLE: Final = tuple(c for c in CHANNELS if c.per_vehicle)
"""The per-vehicle channels (``/vehicle_<id>/...``, appearing as the vehicles do)."""
MESSAGES: Final[tuple[Message[Any], ...]] = tuple(
    {c.type_name: c.msg for c in CHANNELS if not isinstance(c.msg, str)}.values()
)
"""The message specs, each once, in table order."""

_BY_TOPIC: Final = {c.topic: c for c in FIXED}
_BY_RELATIVE: Final = {c.relative: c for c in PER_VEHICLE}
if len(_BY_TOPIC) + len(_BY_RELATIVE) != len(CHANNELS):
    raise ValueError("channels: two rows share a topic")


def of_topic(topic: str) -> Channel[Any] | None:
    """The channel of an absolute topic name (``/vehicle_7/sensing`` -> SENSING), or None."""
    fixed = _BY_TOPIC.get(topic)
    if fixed is not None:
        return fixed
    vehicle_id = vehicle_id_of_topic(topic)
    if vehicle_id is None:
        return None
    prefix = f"{vehicle_namespace(vehicle_id)}/"
    return _BY_RELATIVE.get(topic[len(prefix) :]) if topic.startswith(prefix) else None
