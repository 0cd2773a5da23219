"""ROS-free decoding of ``platoon_msgs`` CDR bytes, and the ``.msg`` texts.

A rosbags typestore for ROS 2 Jazzy gets the ``platoon_msgs`` types registered from the
interface package's own ``.msg`` files (the one source of the definitions), so recordings can
be read, written and checked without rclpy or a built workspace.

The ``.msg`` directory is found, in this order, at ``$PLATOON_MSGS_DIR``, at
``ros_ws/src/platoon_msgs/msg`` of the repository this package lives in, and at
``share/platoon_msgs/msg`` of each prefix on ``$AMENT_PREFIX_PATH`` (an installed package).
"""

from __future__ import annotations

import functools
import os
import struct
from pathlib import Path
from typing import Any, Final, TypeVar

import numpy as np
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from platoon_msgs_py import MSG_PACKAGE, ROAD_FRAME, channels
from platoon_msgs_py.fields import Message, WireStamp

__all__ = [
    "MSG_NAMES",
    "MSG_TYPES",
    "deserialize",
    "encode",
    "encode_clock",
    "msg_dir",
    "msg_texts",
    "ros2msg_schema",
    "serialize",
    "type_hash",
    "type_name",
    "typestore",
]

T = TypeVar("T")

MSG_NAMES: Final = tuple(m.name for m in channels.MESSAGES if m.package == MSG_PACKAGE)
"""Short names of the platoon_msgs messages (those of the channel table, in its order)."""


def type_name(short: str) -> str:
    """Full type name of a message: ``V2VBeacon`` -> ``platoon_msgs/msg/V2VBeacon``."""
    if short not in MSG_NAMES:
        raise KeyError(f"not a platoon_msgs message: {short!r} (known: {', '.join(MSG_NAMES)})")
    return f"{MSG_PACKAGE}/msg/{short}"


MSG_TYPES: Final = tuple(type_name(n) for n in MSG_NAMES)
"""Full type names (``platoon_msgs/msg/<Name>``), in :data:`MSG_NAMES` order."""

SIGNATURE_TYPE: Final = f"{MSG_PACKAGE}/msg/Signature"
"""The nested type every message that carries authority ends with (``platoon.security``)."""

_REPO_MSG_DIR: Final = Path(__file__).resolve().parent.parent / "ros_ws/src/platoon_msgs/msg"


def _candidates() -> list[Path]:
    found = []
    env = os.environ.get("PLATOON_MSGS_DIR")
    if env:
        found.append(Path(env))
    found.append(_REPO_MSG_DIR)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            found.append(Path(prefix) / "share" / MSG_PACKAGE / "msg")
    return found


def msg_dir() -> Path:
    """The directory holding the ``platoon_msgs`` ``.msg`` files."""
    candidates = _candidates()
    for path in candidates:
        if all((path / f"{name}.msg").is_file() for name in (*MSG_NAMES, "Signature")):
            return path
    tried = ", ".join(str(p) for p in candidates)
    raise FileNotFoundError(f"platoon_msgs .msg files not found (tried: {tried})")


@functools.cache
def msg_texts() -> dict[str, str]:
    """The ``.msg`` text of every platoon_msgs message, keyed by full type name."""
    directory = msg_dir()
    texts = {type_name(n): (directory / f"{n}.msg").read_text(encoding="utf-8") for n in MSG_NAMES}
    texts[SIGNATURE_TYPE] = (directory / "Signature.msg").read_text(encoding="utf-8")
    return texts


@functools.cache
def typestore() -> Typestore:
    """A ROS 2 Jazzy rosbags typestore with the platoon_msgs types registered (shared)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in msg_texts().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def deserialize(data: bytes | memoryview, msgtype: str, *, strict: bool = True) -> object:
    """CDR bytes (from a raw subscription or a recording) to a rosbags message.

    ``msgtype`` is a full type name (``platoon_msgs/msg/V2VBeacon``, ``rosgraph_msgs/msg/Clock``,
    ...). The result has the message's fields as attributes; arrays are numpy arrays. A
    channel's ``from_msg`` (:mod:`platoon_msgs_py.channels`) accepts it.

    ``strict`` (rosbags' own check) rejects data with more than 3 bytes left over after the
    message. Pass ``strict=False`` for the bytes of ``rclpy.serialization.serialize_message``:
    with these wheels it returns its size *estimate*, so a message with empty sequences of
    8-byte elements (an empty ``WorldState``) comes with up to 4 bytes of junk per such
    sequence at the end. What travels on the wire (raw subscriptions) is exact.
    """
    store = typestore()
    if strict:
        return store.deserialize_cdr(data, msgtype)
    if len(data) < 4 or bytes(data[:2]) not in {b"\x00\x00", b"\x00\x01"}:
        raise SerdeError("Invalid or unsupported CDR encapsulation.")
    msgdef = store.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
    try:
        message, _ = func(memoryview(data)[4:], 0, msgdef.cls, store)
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        raise SerdeError(f"Could not deserialize {msgtype!r}: {exc}") from exc
    return message


def serialize(message: object, msgtype: str) -> bytes:
    """A rosbags message object to CDR bytes (little endian, as rclpy writes)."""
    return bytes(typestore().serialize_cdr(message, msgtype))


def ros2msg_schema(msgtype: str) -> str:
    """The ``ros2msg`` schema text of a type for MCAP: its definition, then its dependencies.

    Dependencies follow under separator lines (80 ``=`` then ``MSG: pkg/Type``), as the MCAP
    ``ros2`` profile requires; this is the text the rosbags writer stores.
    """
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return text


def type_hash(msgtype: str) -> str:
    """The type's ``RIHS01_...`` hash (the same as rosidl generates for the built package)."""
    return typestore().hash_rihs01(msgtype)


def _stamp(store: Typestore, stamp_ns: int) -> Any:
    return store.types["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
    )


def encode(message: Message[T], obj: T) -> bytes:
    """A core dataclass as CDR bytes of its message, without rclpy (what the embedded engine
    records): checked as ``to_msg`` checks it, and the same values, so the same bytes up to
    padding (rosbags writes zeros) as a node's message."""
    store = typestore()
    types = store.types
    values = message.wire(obj)
    for name, value in values.items():
        if isinstance(value, WireStamp):
            stamp = types["builtin_interfaces/msg/Time"](sec=value.sec, nanosec=value.nanosec)
            values[name] = types["std_msgs/msg/Header"](stamp=stamp, frame_id=ROAD_FRAME)
    if any(field == "signature" for field, _ in store.fielddefs[message.type_name][1]):
        values["signature"] = unsigned()  # the engine speaks for nobody: an unsigned message
    return serialize(types[message.type_name](**values), message.type_name)


def unsigned() -> Any:
    """A rosbags ``Signature`` of an unsigned message (all zero, no certificate)."""
    return typestore().types[SIGNATURE_TYPE](
        signer=np.zeros(8, np.uint8),
        generation_time_ns=0,
        value=np.zeros(64, np.uint8),
        certificate=np.zeros(0, np.uint8),
    )


def encode_clock(stamp_ns: int) -> bytes:
    """A ``rosgraph_msgs/Clock`` as CDR bytes, without rclpy."""
    store = typestore()
    return serialize(
        store.types["rosgraph_msgs/msg/Clock"](clock=_stamp(store, stamp_ns)),
        "rosgraph_msgs/msg/Clock",
    )
