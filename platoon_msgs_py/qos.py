"""QoS profiles as data, the one place for them; rclpy profiles and rosbag2 metadata from them.

The channel table (:mod:`platoon_msgs_py.channels`) names one of these :class:`Qos` per channel
(two where lockstep and real time differ). Importing this module imports no rclpy: a profile
becomes an ``rclpy.qos.QoSProfile`` on :meth:`Qos.profile`, which the nodes call.

The choices:

- V2V beacons and sensing come in two flavours.

  * :data:`V2V` is the sensor-data style of a real radio link: best effort, volatile,
    keep last 10. A lost beacon is superseded by the next one a step later, so retransmitting
    it would only add latency. Use it when vehicles run free against wall or sim time.
  * :data:`LOCKSTEP` is for the lockstep simulation, where every node waits for every
    input of step ``k`` before computing step ``k + 1``: a single lost sample would stall the
    run or, worse, make it depend on timing, so delivery must be reliable. Keep last with
    depth :data:`LOCKSTEP_DEPTH` rather than keep all, so that a stuck subscriber cannot block
    the publishers; the depth covers every beacon of a large fleet (one per CAV per step, all
    on one topic) for a few steps in flight; ``Qos(depth)`` is a deeper one for larger fleets.

  A best-effort publisher cannot serve a reliable subscriber, so a subscriber that must
  accept both (the recorder, a monitor) subscribes with :data:`V2V`; a reliable
  publisher serves a best-effort subscriber.
- Everything a lockstep run records is reliable and **transient local**: a recorder (or any
  late subscriber) that matches a publisher a moment after it started still gets what it has
  published so far, so a recording never misses a run's first steps to a discovery race.
- Commands (:data:`COMMAND`): reliable, keep last 100: a lost JOIN or LEAVE changes the
  platoon, and commands are rare.
- Platoon status (:data:`STATUS`): reliable + transient local, depth 100, i.e. latched:
  a node that starts late still gets the recent statuses (all platoons share the topic).
- Latched per-vehicle state (:data:`LATCHED`): reliable + transient local, depth 1: a late
  subscriber gets the latest value, as membership and announced parameters want.
- Formation steps (:data:`FORMATION_STEP`): the coordinator's lockstep barrier, so reliable;
  keep last LOCKSTEP_DEPTH (one per step).
- World state (:data:`WORLD_STATE`): reliable, keep last LOCKSTEP_DEPTH (ground truth for
  the recorder and the viewer; nothing may be missing in a recording).
- World events (:data:`WORLD_EVENTS`): reliable, keep last LOCKSTEP_DEPTH (bursts of
  vehicles entering or leaving at one step must all reach the record).
- ``/clock`` (:data:`CLOCK`): reliable, keep last LOCKSTEP_DEPTH. rclpy's time source
  subscribes best effort with depth 1, which a reliable publisher serves, and so can a
  reliable recorder.

:func:`offered_qos_yaml` gives the ``offered_qos_profiles`` text rosbag2 (metadata version 9,
Jazzy) writes into ``metadata.yaml`` and into each MCAP channel's metadata, and
:func:`rosbags_qos` the equivalent object for ``rosbags.rosbag2.Writer.add_connection``.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

import yaml

if TYPE_CHECKING:
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile
    from rosbags.interfaces import Qos as RosbagsQos

__all__ = [
    "CLOCK",
    "COMMAND",
    "FORMATION_STEP",
    "LATCHED",
    "LOCKSTEP",
    "LOCKSTEP_DEPTH",
    "STATUS",
    "V2V",
    "WORLD_EVENTS",
    "WORLD_STATE",
    "Qos",
    "offered_qos_dict",
    "offered_qos_yaml",
    "rosbags_qos",
]


@dataclass(frozen=True)
class Qos:
    """A keep-last QoS profile as data: depth, reliable or best effort, transient local or
    volatile (deadline, lifespan and liveliness stay at the middleware's defaults)."""

    depth: int
    reliable: bool = True
    transient_local: bool = True

    def __post_init__(self) -> None:
        if self.depth < 1:
            raise ValueError(f"depth must be >= 1, got {self.depth}")

    def profile(self) -> QoSProfile:
        """The ``rclpy.qos.QoSProfile`` (one shared object per profile: do not modify it)."""
        return _rclpy_profile(self)


@functools.cache
def _rclpy_profile(spec: Qos) -> QoSProfile:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    from rclpy.qos import QoSProfile as RclpyProfile

    profile: QoSProfile = RclpyProfile(  # type: ignore[no-untyped-call]
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local else DurabilityPolicy.VOLATILE
        ),
    )
    return profile


LOCKSTEP_DEPTH: Final = 1000
"""Keep-last depth of :data:`LOCKSTEP`: samples a subscriber may fall behind by."""

V2V: Final = Qos(10, reliable=False, transient_local=False)
"""V2V beacons / sensing over a lossy link: best effort, volatile, keep last 10."""
LOCKSTEP: Final = Qos(LOCKSTEP_DEPTH)
"""V2V beacons / sensing in the lockstep simulation: reliable, transient local, keep last 1000."""
BEACON_LOCKSTEP: Final = Qos(64)
"""A CAV's beacons in lockstep: reliable, transient local, keep last 64, so a CAV that
subscribes to a new vehicle ahead gets the beacons of its freshness window (at most 60 steps)."""
COMMAND: Final = Qos(100)
"""Coordinator commands: reliable, transient local, keep last 100."""
STATUS: Final = Qos(100)
"""Platoon status, latched: reliable, transient local, keep last 100 (a late joiner gets the
recent statuses of every platoon, which share the topic)."""
LATCHED: Final = Qos(1)
"""One latched value per topic: reliable, transient local, keep last 1."""
FORMATION_STEP: Final = Qos(LOCKSTEP_DEPTH)
"""Lockstep barrier of the coordinator: reliable, transient local, keep last LOCKSTEP_DEPTH."""
WORLD_EVENTS: Final = Qos(LOCKSTEP_DEPTH)
"""World events: reliable, transient local, keep last LOCKSTEP_DEPTH."""
WORLD_STATE: Final = Qos(LOCKSTEP_DEPTH)
"""World ground truth: reliable, transient local, keep last LOCKSTEP_DEPTH (a recorder that falls
behind for a while still gets every step)."""
CLOCK: Final = Qos(LOCKSTEP_DEPTH)
"""``/clock`` publisher: reliable, keep last LOCKSTEP_DEPTH (serves rclpy's best-effort time
source, and a recorder gets every tick)."""


# --- rosbag2 offered_qos_profiles ---------------------------------------------------------

_INFINITE_NS = 0x7FFF_FFFF_FFFF_FFFF  # RMW_DURATION_INFINITE
"""What an endpoint reports for an unspecified (0) duration: DDS's default is infinite."""


def _offered_ns(duration: Duration) -> int:
    ns: int = duration.nanoseconds
    return _INFINITE_NS if ns == 0 else ns


def _time_dict(ns: int) -> dict[str, int]:
    sec, nsec = divmod(ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def offered_qos_dict(profile: QoSProfile | Qos) -> dict[str, object]:
    """One profile as rosbag2 (metadata version 9) describes an offering publisher.

    Durations left at 0 ("unspecified") and ``SYSTEM_DEFAULT`` liveliness are written as what
    the publisher's endpoint then reports, i.e. infinite and ``automatic``, like a recording
    made by ``ros2 bag record``.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, ReliabilityPolicy

    p = profile.profile() if isinstance(profile, Qos) else profile
    liveliness = LivelinessPolicy(p.liveliness)
    if liveliness == LivelinessPolicy.SYSTEM_DEFAULT:  # what the endpoint reports: DDS's default
        liveliness = LivelinessPolicy.AUTOMATIC
    return {
        "history": HistoryPolicy(p.history).name.lower(),
        "depth": int(p.depth),
        "reliability": ReliabilityPolicy(p.reliability).name.lower(),
        "durability": DurabilityPolicy(p.durability).name.lower(),
        "deadline": _time_dict(_offered_ns(p.deadline)),
        "lifespan": _time_dict(_offered_ns(p.lifespan)),
        "liveliness": liveliness.name.lower(),
        "liveliness_lease_duration": _time_dict(_offered_ns(p.liveliness_lease_duration)),
        "avoid_ros_namespace_conventions": bool(p.avoid_ros_namespace_conventions),
    }


def offered_qos_yaml(profiles: QoSProfile | Qos | Iterable[QoSProfile | Qos]) -> str:
    """The ``offered_qos_profiles`` YAML string rosbag2 writes for a topic's publishers.

    It is a YAML sequence with one mapping per offering publisher; pass one profile for a topic
    with one publisher (or several publishers of the same QoS, as rosbag2 then lists each).
    """
    items: list[Any] = list(profiles) if isinstance(profiles, Iterable) else [profiles]
    dumped: str = yaml.safe_dump(
        [offered_qos_dict(p) for p in items], sort_keys=False, default_flow_style=False
    )
    return dumped.strip()


def rosbags_qos(profile: QoSProfile | Qos) -> RosbagsQos:
    """The profile as a ``rosbags.interfaces.Qos`` (for ``Writer.add_connection``)."""
    from rosbags.interfaces import (
        Qos as RosbagsQos,
    )
    from rosbags.interfaces import (
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    d = offered_qos_dict(profile)

    def t(key: str) -> QosTime:
        value = d[key]
        assert isinstance(value, dict)
        return QosTime(int(value["sec"]), int(value["nsec"]))

    return RosbagsQos(
        history=QosHistory[str(d["history"]).upper()],
        depth=int(str(d["depth"])),
        reliability=QosReliability[str(d["reliability"]).upper()],
        durability=QosDurability[str(d["durability"]).upper()],
        deadline=t("deadline"),
        lifespan=t("lifespan"),
        liveliness=QosLiveliness[str(d["liveliness"]).upper()],
        liveliness_lease_duration=t("liveliness_lease_duration"),
        avoid_ros_namespace_conventions=bool(d["avoid_ros_namespace_conventions"]),
    )
