"""The channel table, its field specs against the ``.msg`` files, QoS, topics and decoding.

All ROS-free (rosbags and the ``.msg`` texts) except those marked ``ros``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from dataclasses import fields, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import yaml
from msgs_samples import BEACON, PARAMS, ros_or_skip

from platoon.types import (
    Beacon,
    Command,
    PlatoonStatus,
    Sensing,
    VehicleParams,
    WorldEvent,
    WorldSnapshot,
)
from platoon.types import FormationStep as FormationStepData
from platoon_msgs_py import channels, decode, qos, topics
from platoon_msgs_py.channels import (
    BEACONS,
    CLOCK,
    COMMAND,
    FORMATION_STEP,
    SENSING,
    STATUS,
    VEHICLE_PARAMS,
    WORLD_EVENTS,
    WORLD_STATE,
)
from platoon_msgs_py.fields import F64, U32, Enum, Message

ROOT = Path(__file__).resolve().parent.parent

# message type -> the dataclass it carries (written out: a check on the table, not from it)
CARRIES = {
    "V2VBeacon": Beacon,
    "Sensing": Sensing,
    "PlatoonCommand": Command,
    "PlatoonStatus": PlatoonStatus,
    "WorldState": WorldSnapshot,
    "FormationStep": FormationStepData,
    "WorldEvent": WorldEvent,
    "VehicleParams": VehicleParams,
}

#: Message fields with no dataclass field of their own: Sensing.speed_capped carries whether
#: speed_cap_mps is finite (the core's "no cap" is inf; floats on the wire are finite).
WIRE_ONLY = {"Sensing": {"speed_capped"}}
#: Messages that carry authority end with their signer's signature (`platoon.security`).
SIGNED = {"V2VBeacon", "Sensing", "PlatoonCommand", "FormationStep", "WorldState", "VehicleParams"}


# --- the field specs against the .msg files ---------------------------------------------------


def _msg_type(desc: Any) -> str:
    """A rosbags field description in ``.msg`` spelling (``uint32``, ``float64[]``, ...)."""
    kind, detail = desc
    if kind.name == "NAME":
        package, _, name = detail.split("/")
        return f"{package}/{name}"
    if kind.name == "BASE":
        base, bound = detail
        return f"{base}<={bound}" if bound else base
    assert kind.name == "SEQUENCE" and detail[1] == 0, desc  # unbounded sequences only
    return f"{_msg_type(detail[0])}[]"


def test_every_dataclass_field_has_a_message_field() -> None:
    """Drift check against platoon.types: no dataclass field is dropped on the wire."""
    assert set(CARRIES) == set(decode.MSG_NAMES)
    store = decode.typestore()
    for name, cls in CARRIES.items():
        msg_fields = {f for f, _ in store.fielddefs[decode.type_name(name)][1]}
        data_fields = {f.name for f in fields(cls)} - {"stamp_s"}
        assert data_fields <= msg_fields, f"{name} lacks {sorted(data_fields - msg_fields)}"
        wire_only = (
            {"header"} | WIRE_ONLY.get(name, set()) | ({"signature"} if name in SIGNED else set())
        )
        assert msg_fields - data_fields == wire_only, f"{name}: {msg_fields - data_fields}"


@pytest.mark.parametrize("message", channels.MESSAGES, ids=lambda m: m.name)
def test_spec_is_the_msg_file(message: Message[Any]) -> None:
    """Each spec lists the ``.msg``'s fields, in order, with their wire types, and carries
    its dataclass; an enum's values are the ``.msg``'s constants of its prefix."""
    assert CARRIES[message.name] is message.carries
    store = decode.typestore()
    constants, msg_fields = store.fielddefs[message.type_name]
    want = [(name, _msg_type(desc)) for name, desc in msg_fields if name != "signature"]
    assert [w for f in message.fields for w in f.kind.wire_fields(f)] == want
    defined = {name: value for name, _, value in constants}
    for f in message.fields:
        kind = getattr(f.kind, "of", f.kind)  # an array's elements
        if isinstance(kind, Enum) and any(n.startswith(kind.prefix) for n in defined):
            n = len(kind.prefix)
            got = {k[n:]: v for k, v in defined.items() if k.startswith(kind.prefix)}
            assert got == {m.name: m.value for m in kind.cls}, f"{message.name}.{f.name}"


def test_enum_prefixes_name_msg_constants() -> None:
    """Every enum prefix of a spec names constants of the .msg that defines them."""
    store = decode.typestore()
    defined = {n for m in channels.MESSAGES for n, _, _ in store.fielddefs[m.type_name][0]}
    for message in channels.MESSAGES:
        for f in message.fields:
            kind = getattr(f.kind, "of", f.kind)
            if isinstance(kind, Enum):
                assert kind.prefix, f"{message.name}.{f.name}: no prefix"
                assert {f"{kind.prefix}{m.name}" for m in kind.cls} <= defined


def test_a_spec_must_cover_its_dataclass() -> None:
    """A spec that misses a dataclass field, or names one twice, fails where it is defined."""
    kinds = {"mass_kg": F64, "power_kw": F64, "time_gap_s": F64, "gain_per_s": F64}
    assert Message.define("VehicleParams", VehicleParams, vehicle_id=U32, **kinds).carries
    with pytest.raises(TypeError, match="VehicleParams"):
        Message.define("VehicleParams", VehicleParams, **kinds)
    with pytest.raises(TypeError, match="VehicleParams"):
        Message.define("VehicleParams", VehicleParams, vehicle_id=U32, extra=U32, **kinds)


# --- the table ---------------------------------------------------------------------------------


def test_topics() -> None:
    assert BEACONS.topic == "/vehicle_{id}/beacon"  # per vehicle since issue 9 (was /v2v/beacons)
    assert STATUS.topic == "/platoon/status"
    assert FORMATION_STEP.topic == "/platoon/formation_step"
    assert WORLD_STATE.topic == "/world/state"
    assert WORLD_EVENTS.topic == "/world/events"
    assert CLOCK.topic == "/clock"
    assert topics.vehicle_namespace(12) == "/vehicle_12"
    assert SENSING.topic_for(12) == "/vehicle_12/sensing"
    assert COMMAND.topic_for(0) == "/vehicle_0/command"
    assert VEHICLE_PARAMS.topic_for(7) == "/vehicle_7/params"
    assert BEACONS.topic_for(3) == "/vehicle_3/beacon"
    assert (BEACONS.relative, SENSING.relative, COMMAND.relative, VEHICLE_PARAMS.relative) == (
        "beacon",
        "sensing",
        "command",
        "params",
    )
    assert BEACONS.per_vehicle
    assert topics.vehicle_id_of_topic("/vehicle_12/sensing") == 12
    assert topics.vehicle_id_of_topic("/vehicle_012/sensing") is None
    assert topics.vehicle_id_of_topic("/vehicle_3/beacon") == 3
    assert topics.vehicle_id_of_topic("/world/state") is None
    with pytest.raises(ValueError):
        SENSING.topic_for(-1)
    with pytest.raises(ValueError):
        BEACONS.topic_for(-1)
    with pytest.raises(TypeError):
        SENSING.topic_for(True)
    with pytest.raises(TypeError):
        WORLD_STATE.topic_for(3)  # a fleet-wide topic


def test_of_topic_and_types() -> None:
    assert channels.of_topic("/vehicle_3/command") is COMMAND
    assert channels.of_topic("/vehicle_3/beacon") is BEACONS
    assert channels.of_topic("/v2v/beacons") is None  # the fleet-wide topic before issue 9
    assert channels.of_topic("/vehicle_3/sensing") is SENSING
    assert channels.of_topic("/vehicle_3/params") is VEHICLE_PARAMS
    assert channels.of_topic("/world/state") is WORLD_STATE
    for bad in ("/vehicle_3/other", "/vehicle_03/params", "/vehicle_3", "/vehicle_x/sensing"):
        assert channels.of_topic(bad) is None, bad
    for c in channels.CHANNELS:
        topic = c.topic_for(41) if c.per_vehicle else c.topic
        assert channels.of_topic(topic) is c
    types = {c.topic: c.type_name for c in channels.CHANNELS}
    assert types == {
        "/vehicle_{id}/beacon": "platoon_msgs/msg/V2VBeacon",
        "/vehicle_{id}/sensing": "platoon_msgs/msg/Sensing",
        "/vehicle_{id}/command": "platoon_msgs/msg/PlatoonCommand",
        "/platoon/status": "platoon_msgs/msg/PlatoonStatus",
        "/world/state": "platoon_msgs/msg/WorldState",
        "/platoon/formation_step": "platoon_msgs/msg/FormationStep",
        "/world/events": "platoon_msgs/msg/WorldEvent",
        "/vehicle_{id}/params": "platoon_msgs/msg/VehicleParams",
        "/clock": "rosgraph_msgs/msg/Clock",
    }
    assert {c.topic for c in channels.FIXED} | {c.topic for c in channels.PER_VEHICLE} == set(
        types
    )
    assert tuple(t for t in types.values() if t.startswith("platoon_msgs/")) == decode.MSG_TYPES
    with pytest.raises(TypeError, match="no converter"):
        CLOCK.to_msg(0.0)


def test_qos_of_the_channels() -> None:
    """What each channel's publishers offer (see qos.py for why)."""
    assert qos.Qos(10, reliable=False, transient_local=False) == qos.V2V
    assert qos.LOCKSTEP.depth >= 1000
    # a CAV that subscribes to a new vehicle ahead late gets its freshness window (<= 60 steps)
    assert qos.Qos(64, reliable=True, transient_local=True) == qos.BEACON_LOCKSTEP == BEACONS.qos
    for c in channels.CHANNELS:
        # a recorder that matches late still gets everything (see qos.py)
        assert c.qos.reliable and c.qos.transient_local, c.topic
        assert c.qos.depth >= 100 or c in (VEHICLE_PARAMS, BEACONS), c.topic
    realtime = {c.topic for c in channels.CHANNELS if c.qos_for(lockstep=False) != c.qos}
    assert realtime == {BEACONS.topic, SENSING.topic}
    assert BEACONS.qos_for(lockstep=False) == SENSING.qos_for(lockstep=False) == qos.V2V
    assert STATUS.qos == qos.Qos(100) and COMMAND.qos == qos.Qos(100)
    assert VEHICLE_PARAMS.qos == qos.Qos(1, reliable=True, transient_local=True)  # latched
    with pytest.raises(ValueError):
        qos.Qos(0)


def test_rclpy_profiles() -> None:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    assert BEACONS.profile(lockstep=False).reliability == ReliabilityPolicy.BEST_EFFORT
    assert BEACONS.profile(lockstep=False).durability == DurabilityPolicy.VOLATILE
    beacons = BEACONS.profile()
    assert beacons.reliability == ReliabilityPolicy.RELIABLE
    assert beacons.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert beacons.history == HistoryPolicy.KEEP_LAST
    assert beacons.depth == 64
    lockstep = SENSING.profile()
    assert lockstep.reliability == ReliabilityPolicy.RELIABLE
    assert lockstep.history == HistoryPolicy.KEEP_LAST
    assert lockstep.depth == qos.LOCKSTEP_DEPTH
    params = VEHICLE_PARAMS.profile()
    assert params.reliability == ReliabilityPolicy.RELIABLE
    assert params.durability == DurabilityPolicy.TRANSIENT_LOCAL and params.depth == 1
    assert SENSING.profile() is qos.LOCKSTEP.profile()  # shared
    assert BEACONS.profile() is qos.BEACON_LOCKSTEP.profile()
    assert BEACONS.profile(False) is SENSING.profile(False) is qos.V2V.profile()
    assert qos.Qos(5000).profile().depth == 5000


@pytest.mark.parametrize("channel", channels.CHANNELS, ids=lambda c: c.topic)
@pytest.mark.parametrize("lockstep", [True, False])
def test_offered_qos_yaml_reads_back_in_rosbags(channel: Any, lockstep: bool) -> None:
    from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

    spec = channel.qos_for(lockstep)
    text = qos.offered_qos_yaml(spec)
    assert text == qos.offered_qos_yaml(spec.profile())
    assert parse_qos(text) == [qos.rosbags_qos(spec)]
    assert yaml.safe_load(text) == dump_qos_v9([qos.rosbags_qos(spec)])
    item = yaml.safe_load(text)[0]
    assert item["depth"] == spec.depth
    assert item["reliability"] == ("reliable" if spec.reliable else "best_effort")
    assert item["durability"] == ("transient_local" if spec.transient_local else "volatile")
    assert item["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert qos.offered_qos_yaml([spec, spec.profile()]).count("- history:") == 2


# --- decode (ROS-free) -----------------------------------------------------------------------


def test_msg_texts_are_the_package_files() -> None:
    texts = decode.msg_texts()
    assert tuple(texts) == (*decode.MSG_TYPES, decode.SIGNATURE_TYPE)  # a channel's or nested
    msg_dir = ROOT / "ros_ws" / "src" / "platoon_msgs" / "msg"
    assert decode.msg_dir() == msg_dir
    for name in decode.MSG_NAMES:
        assert texts[decode.type_name(name)] == (msg_dir / f"{name}.msg").read_text()
    assert {p.stem for p in msg_dir.glob("*.msg")} == {*decode.MSG_NAMES, "Signature"}
    cmake = (ROOT / "ros_ws" / "src" / "platoon_msgs" / "CMakeLists.txt").read_text()
    for name in (*decode.MSG_NAMES, "Signature"):
        assert f'"msg/{name}.msg"' in cmake, name
    with pytest.raises(KeyError):
        decode.type_name("Nope")


def test_every_field_is_documented() -> None:
    """Every field line of every .msg carries a comment (units, frame)."""
    for type_name, text in decode.msg_texts().items():
        for line in text.splitlines():
            code = line.split("#", 1)[0].strip()
            if code and "=" not in code and not code.startswith("std_msgs/Header"):
                assert "#" in line, f"{type_name}: undocumented field: {line!r}"


def test_ros2msg_schema_has_dependencies() -> None:
    schema = decode.ros2msg_schema("platoon_msgs/msg/V2VBeacon")
    sep = "=" * 80
    assert f"{sep}\nMSG: std_msgs/Header\n" in schema
    assert f"{sep}\nMSG: builtin_interfaces/Time\n" in schema
    assert schema.startswith("uint8 ROLE_NONE=0\n")


@pytest.mark.parametrize(("channel", "sample"), [(BEACONS, BEACON), (VEHICLE_PARAMS, PARAMS)])
def test_rosbags_mcap_round_trip(channel: Any, sample: Any, tmp_path: Path) -> None:
    """Write messages to an MCAP bag with rosbags (typestore + the channel's QoS), read them
    back, convert."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    store = decode.typestore()
    sent = [replace(sample, vehicle_id=i, stamp_s=(100 + i) / 10) for i in range(5)]
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(
            channel.topic_for(7) if channel.per_vehicle else channel.topic,
            channel.type_name,
            typestore=store,
            offered_qos_profiles=[qos.rosbags_qos(channel.qos)],
        )
        for b in sent:
            writer.write(conn, round(b.stamp_s * 1e9), channel.encode(b))
    with Reader(bag) as reader:
        (conn,) = reader.connections
        assert conn.ext.offered_qos_profiles == [qos.rosbags_qos(channel.qos)]
        got = [channel.decode(raw) for conn, _, raw in reader.messages()]
    assert got == sent


def test_decode_and_convert_need_no_ros() -> None:
    """decode, channels (convert, fields, qos, topics): without rclpy or the built messages."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = textwrap.dedent(
        """
        import sys
        import numpy as np
        from platoon_msgs_py import channels, decode
        T = decode.typestore().types
        t = T["builtin_interfaces/msg/Time"](sec=1, nanosec=5)
        h = T["std_msgs/msg/Header"](stamp=t, frame_id="road")
        m = T["platoon_msgs/msg/PlatoonStatus"](
            header=h, platoon_id=1, leader_id=2, member_ids=np.array([2, 3], dtype="uint32"),
            lane=0, speed_mps=20.0, max_size=4,
        )
        name = "platoon_msgs/msg/PlatoonStatus"
        s = channels.STATUS.decode(decode.serialize(m, name))
        assert s.member_ids == (2, 3) and s.stamp_s == 1.000000005, s
        assert channels.STATUS.decode(channels.STATUS.encode(s)) == s
        assert channels.BEACONS.qos_for(lockstep=False).reliable is False
        bad = [m for m in ("rclpy", "platoon_msgs", "std_msgs") if m in sys.modules]
        assert not bad, bad
        print("ok")
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


@pytest.mark.ros
def test_type_hashes_match_rosidl() -> None:
    """rosbags' RIHS01 of the registered .msg text equals the one rosidl generated."""
    ros: SimpleNamespace = ros_or_skip()
    share = Path(ros.msgs.__file__).resolve().parents[5] / "share" / "platoon_msgs" / "msg"
    for name in decode.MSG_NAMES:
        desc = json.loads((share / f"{name}.json").read_text())
        hashes = {h["type_name"]: h["hash_string"] for h in desc["type_hashes"]}
        type_name = decode.type_name(name)
        assert decode.type_hash(type_name) == hashes[type_name]
