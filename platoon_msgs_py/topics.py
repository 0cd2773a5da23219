"""Vehicle namespaces: ``/vehicle_<id>`` and the ids in per-vehicle topic names.

The topic names themselves are rows of the channel table (:mod:`platoon_msgs_py.channels`):
one absolute topic per fleet-wide channel, ``/vehicle_{id}/<name>`` per vehicle.
"""

from __future__ import annotations

from typing import Final

__all__ = ["VEHICLE_PREFIX", "vehicle_id_of_topic", "vehicle_namespace"]

VEHICLE_PREFIX: Final = "/vehicle_"
"""What every per-vehicle topic starts with, the id following."""


def _check_id(vehicle_id: int) -> int:
    # bool is an int subclass; a True id is a bug, not vehicle 1.
    if isinstance(vehicle_id, bool) or not isinstance(vehicle_id, int):
        raise TypeError(f"vehicle_id must be an int, got {type(vehicle_id).__name__}")
    if not 0 <= vehicle_id < 2**32:
        raise ValueError(f"vehicle_id must be in [0, 2**32), got {vehicle_id}")
    return vehicle_id


def vehicle_namespace(vehicle_id: int) -> str:
    """The ROS namespace of one vehicle, ``/vehicle_<id>``."""
    return f"{VEHICLE_PREFIX}{_check_id(vehicle_id)}"


def vehicle_id_of_topic(topic: str) -> int | None:
    """The vehicle id in a per-vehicle topic name (``/vehicle_7/sensing`` -> 7), else None."""
    if not topic.startswith(VEHICLE_PREFIX):
        return None
    head, _, _ = topic[len(VEHICLE_PREFIX) :].partition("/")
    if not head.isdigit() or (len(head) > 1 and head[0] == "0"):
        return None
    value = int(head)
    return value if value < 2**32 else None
