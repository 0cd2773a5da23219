"""platoon_msgs_py: dataclass <-> message round trips, validation, rosbags decoding, topics, QoS.

Tests marked ``ros`` build rclpy messages of the generated ``platoon_msgs`` (the environment
``./dev test`` exports); the others run on plain Python objects and rosbags alone.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from dataclasses import fields, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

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
from platoon_msgs_py import convert, decode, qos, topics
from platoon_msgs_py.convert import InvalidMessageError

ROOT = Path(__file__).resolve().parent.parent

# --- the ROS environment ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def ros() -> SimpleNamespace:
    """rclpy serialization and the generated messages; skipped only outside ./dev."""
    try:
        import platoon_msgs.msg as msgs
        from rclpy.serialization import deserialize_message, serialize_message
    except ImportError as exc:
        if os.environ.get("PLATOON_ROOT"):  # set by ./dev: the ROS env must be there
            raise
        pytest.skip(f"ROS environment not available (run through ./dev test): {exc}")
    return SimpleNamespace(msgs=msgs, ser=serialize_message, deser=deserialize_message)


# --- strategies --------------------------------------------------------------------------------

u8 = st.integers(0, 2**8 - 1)
i8 = st.integers(-(2**7), 2**7 - 1)  # lanes: negative ones are on-ramps
u16 = st.integers(0, 2**16 - 1)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
f64 = st.floats(allow_nan=False, allow_infinity=False)
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)  # exact in float32
# Stamps that are whole nanoseconds (what a round trip can preserve exactly), 0 .. ~13 days.
stamps = st.integers(0, 2**50).map(lambda ns: ns / 1_000_000_000)

beacons = st.builds(
    Beacon,
    vehicle_id=u32,
    lane=i8,
    position_m=f64,
    speed_mps=f64,
    accel_mps2=f64,
    length_m=f32,
    platoon_id=u32,
    platoon_index=u16,
    role=st.sampled_from(Role),
    seq=u32,
    stamp_s=stamps,
    step=u64,
)
sensings = st.builds(
    Sensing,
    vehicle_id=u32,
    valid=st.booleans(),
    ahead_id=u32,
    gap_m=f64,
    spacing_m=f64,
    ahead_speed_mps=f64,
    ahead_accel_mps2=f64,
    stamp_s=stamps,
    step=u64,
    own_position_m=f64,
    own_speed_mps=f64,
    hold=st.booleans(),
    hold_speed_mps=f64,
    command_seq=u32,
    on_road=st.booleans(),
    own_lane=i8,
    speed_cap_mps=st.one_of(st.just(float("inf")), f64),
)
commands = st.builds(
    Command,
    vehicle_id=u32,
    kind=st.sampled_from(CommandKind),
    platoon_id=u32,
    target_vehicle_id=u32,
    target_lane=u8,
    catchup_speed_mps=f64,
    catchup_timeout_s=f64,
    seq=u32,
    stamp_s=stamps,
    platoon_index=u16,
)
statuses = st.builds(
    PlatoonStatus,
    platoon_id=u32,
    leader_id=u32,
    member_ids=st.lists(u32, max_size=20).map(tuple),
    lane=u8,
    speed_mps=f64,
    max_size=u16,
    stamp_s=stamps,
)

formation_steps = st.integers(0, 20).flatmap(
    lambda n: st.builds(
        FormationStep,
        step=u64,
        stamp_s=stamps,
        vehicle_ids=st.lists(u32, min_size=n, max_size=n).map(tuple),
        command_seqs=st.lists(u32, min_size=n, max_size=n).map(tuple),
    )
)
events = st.builds(
    WorldEvent,
    step=u64,
    stamp_s=stamps,
    kind=st.sampled_from(EventKind),
    vehicle_id=u32,
    detail=st.text(st.characters(exclude_categories=("Cs",), exclude_characters="\x00")),
)


@st.composite
def worlds(draw: st.DrawFn) -> WorldSnapshot:
    n = draw(st.integers(0, 30))

    def ints(elems: st.SearchStrategy[int]) -> np.ndarray[Any, Any]:
        return np.array(draw(st.lists(elems, min_size=n, max_size=n)), dtype=np.int64)

    def floats(elems: st.SearchStrategy[float]) -> np.ndarray[Any, Any]:
        return np.array(draw(st.lists(elems, min_size=n, max_size=n)), dtype=np.float64)

    return WorldSnapshot(
        step=draw(u64),
        stamp_s=draw(stamps),
        collisions=draw(u32),
        vehicle_id=ints(u32),
        vehicle_class=ints(st.sampled_from([int(c) for c in VehicleClass])),
        lane=ints(i8),
        position_m=floats(f64),
        speed_mps=floats(f64),
        accel_mps2=floats(f64),
        length_m=floats(f32),
        platoon_id=ints(u32),
        role=ints(st.sampled_from([int(r) for r in Role])),
        fuel_rate_lps=floats(f64),
    )


WORLD_ARRAYS = [
    f.name for f in fields(WorldSnapshot) if f.name not in ("step", "stamp_s", "collisions")
]


def assert_world_equal(a: WorldSnapshot, b: WorldSnapshot) -> None:
    assert (a.step, a.stamp_s, a.collisions) == (b.step, b.stamp_s, b.collisions)
    for name in WORLD_ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert y.dtype == x.dtype, name
        np.testing.assert_array_equal(y, x, err_msg=name)


def sample_world(n: int = 4) -> WorldSnapshot:
    return WorldSnapshot(
        step=42,
        stamp_s=4.2,
        collisions=1,
        vehicle_id=np.arange(1, n + 1, dtype=np.int64),
        vehicle_class=np.arange(n, dtype=np.int64) % 2,
        lane=np.zeros(n, dtype=np.int64),
        position_m=np.linspace(100.0, 10.0, n),
        speed_mps=np.full(n, 25.0),
        accel_mps2=np.linspace(-1.0, 1.0, n),
        length_m=np.full(n, 4.5),
        platoon_id=np.array([0, 1, 1, 0][:n], dtype=np.int64),
        role=np.array([0, 1, 2, 0][:n], dtype=np.int64),
        fuel_rate_lps=np.full(n, 0.002),
    )


BEACON = Beacon(
    vehicle_id=7,
    lane=1,
    position_m=1234.5,
    speed_mps=27.75,
    accel_mps2=-0.5,
    length_m=4.5,
    platoon_id=3,
    platoon_index=2,
    role=Role.FOLLOWER,
    seq=99,
    stamp_s=12.3,
    step=123,
)
SENSING = Sensing(
    vehicle_id=7,
    valid=True,
    ahead_id=6,
    gap_m=14.0,
    spacing_m=18.5,
    ahead_speed_mps=27.0,
    ahead_accel_mps2=0.25,
    stamp_s=12.3,
    step=123,
    own_position_m=1234.5,
    own_speed_mps=27.75,
    hold=True,
    hold_speed_mps=10.0,
    command_seq=4,
    on_road=True,
)
COMMAND = Command(
    vehicle_id=7,
    kind=CommandKind.JOIN,
    platoon_id=3,
    target_vehicle_id=6,
    target_lane=0,
    catchup_speed_mps=30.0,
    catchup_timeout_s=60.0,
    seq=5,
    stamp_s=12.3,
    platoon_index=2,
)
STATUS = PlatoonStatus(
    platoon_id=3,
    leader_id=4,
    member_ids=(4, 6, 7),
    lane=1,
    speed_mps=27.0,
    max_size=8,
    stamp_s=12.3,
)

FORMATION_STEP = FormationStep(step=123, stamp_s=12.3, vehicle_ids=(4, 7), command_seqs=(3, 5))
EVENT = WorldEvent(
    step=123, stamp_s=12.3, kind=EventKind.TAKEOVER, vehicle_id=7, detail="no beacon"
)


def fake_msg(obj: Any) -> SimpleNamespace:
    """A ROS-free stand-in for a message: the dataclass's fields plus a header."""
    ns = SimpleNamespace(
        **{f.name: getattr(obj, f.name) for f in fields(obj) if f.name != "stamp_s"}
    )
    sec, nanosec = divmod(convert.seconds_to_ns(obj.stamp_s), 1_000_000_000)
    ns.header = SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id="road")
    if isinstance(obj, Beacon):
        ns.role = int(obj.role)
    if isinstance(obj, (Command, WorldEvent)):
        ns.kind = int(obj.kind)
    if isinstance(obj, Sensing):  # the wire's form of "no cap" (inf)
        ns.speed_capped = obj.speed_cap_mps != math.inf
        ns.speed_cap_mps = obj.speed_cap_mps if ns.speed_capped else 0.0
    return ns


# --- round trips through rclpy messages ------------------------------------------------------

CASES = [
    ("V2VBeacon", beacons, convert.beacon_to_msg, convert.beacon_from_msg),
    ("Sensing", sensings, convert.sensing_to_msg, convert.sensing_from_msg),
    ("PlatoonCommand", commands, convert.command_to_msg, convert.command_from_msg),
    ("PlatoonStatus", statuses, convert.status_to_msg, convert.status_from_msg),
    (
        "FormationStep",
        formation_steps,
        convert.formation_step_to_msg,
        convert.formation_step_from_msg,
    ),
    ("WorldEvent", events, convert.event_to_msg, convert.event_from_msg),
]

# message type -> the dataclass it carries
CARRIES = {
    "V2VBeacon": Beacon,
    "Sensing": Sensing,
    "PlatoonCommand": Command,
    "PlatoonStatus": PlatoonStatus,
    "WorldState": WorldSnapshot,
    "FormationStep": FormationStep,
    "WorldEvent": WorldEvent,
}


#: Message fields with no dataclass field of their own: Sensing.speed_capped carries whether
#: speed_cap_mps is finite (the core's "no cap" is inf; floats on the wire are finite).
WIRE_ONLY = {"Sensing": {"speed_capped"}}


def test_every_dataclass_field_has_a_message_field() -> None:
    """Drift check against platoon.types: no dataclass field is dropped on the wire."""
    assert set(CARRIES) == set(decode.MSG_NAMES)
    store = decode.typestore()
    for name, cls in CARRIES.items():
        msg_fields = {f for f, _ in store.fielddefs[decode.type_name(name)][1]}
        data_fields = {f.name for f in fields(cls)} - {"stamp_s"}
        assert data_fields <= msg_fields, f"{name} lacks {sorted(data_fields - msg_fields)}"
        wire_only = {"header"} | WIRE_ONLY.get(name, set())
        assert msg_fields - data_fields == wire_only, f"{name}: {msg_fields - data_fields}"


@pytest.mark.ros
@pytest.mark.parametrize(
    ("name", "strategy", "to_msg", "from_msg"), CASES, ids=[c[0] for c in CASES]
)
def test_round_trip(
    ros: SimpleNamespace, name: str, strategy: Any, to_msg: Any, from_msg: Any
) -> None:
    """dataclass -> msg -> dataclass, -> CDR -> rclpy and rosbags, and back: all equal."""
    msg_type = getattr(ros.msgs, name)
    type_name = decode.type_name(name)

    @settings(max_examples=60, deadline=None)
    @given(strategy)
    def check(obj: Any) -> None:
        msg = to_msg(obj)
        assert isinstance(msg, msg_type)
        assert msg.header.frame_id == "road"
        assert from_msg(msg) == obj
        data = ros.ser(msg)
        assert from_msg(ros.deser(data, msg_type)) == obj
        decoded = decode.deserialize(data, type_name, strict=False)
        assert from_msg(decoded) == obj
        # and rosbags' serialization reads back in rclpy (not byte-compared: rclpy leaves CDR
        # alignment padding uninitialized, rosbags writes zeros)
        assert ros.deser(decode.serialize(decoded, type_name), msg_type) == msg

    check()


@pytest.mark.ros
@settings(max_examples=40, deadline=None)
@given(worlds())
def test_world_round_trip(ros: SimpleNamespace, world: WorldSnapshot) -> None:
    msg = convert.world_to_msg(world)
    assert isinstance(msg, ros.msgs.WorldState)
    assert_world_equal(convert.world_from_msg(msg), world)
    data = ros.ser(msg)
    assert_world_equal(convert.world_from_msg(ros.deser(data, ros.msgs.WorldState)), world)
    decoded = decode.deserialize(data, "platoon_msgs/msg/WorldState", strict=False)
    assert_world_equal(convert.world_from_msg(decoded), world)
    again = ros.deser(
        decode.serialize(decoded, "platoon_msgs/msg/WorldState"), ros.msgs.WorldState
    )
    assert again == msg


@pytest.mark.ros
def test_decoded_fields_equal_rclpy_fields(ros: SimpleNamespace) -> None:
    """Field by field, the rosbags-decoded message equals the rclpy one it was serialized from."""
    msgs = [
        convert.beacon_to_msg(BEACON),
        convert.sensing_to_msg(SENSING),
        convert.command_to_msg(COMMAND),
        convert.status_to_msg(STATUS),
        convert.world_to_msg(sample_world()),
        convert.formation_step_to_msg(FORMATION_STEP),
        convert.event_to_msg(EVENT),
    ]
    for msg in msgs:
        type_name = decode.type_name(type(msg).__name__)
        decoded = decode.deserialize(ros.ser(msg), type_name, strict=False)
        assert decoded.header.stamp.sec == msg.header.stamp.sec
        assert decoded.header.stamp.nanosec == msg.header.stamp.nanosec
        assert decoded.header.frame_id == "road"
        for field in msg.get_fields_and_field_types():
            if field == "header":
                continue
            want, got = getattr(msg, field), getattr(decoded, field)
            if isinstance(got, np.ndarray):
                np.testing.assert_array_equal(
                    got, np.asarray(want), err_msg=f"{type_name}.{field}"
                )
            else:
                assert got == want, f"{type_name}.{field}"


@pytest.mark.ros
def test_serialize_message_junk_is_tolerated_only_when_asked(ros: SimpleNamespace) -> None:
    """rclpy's serialize_message pads an empty WorldState with junk bytes; strict decoding
    rejects that, strict=False reads it (on-the-wire bytes are exact: see cross-process test)."""
    from rosbags.serde import SerdeError

    empty = WorldSnapshot(step=3, stamp_s=0.5)
    data = ros.ser(convert.world_to_msg(empty))
    exact = decode.serialize(
        decode.deserialize(data, "platoon_msgs/msg/WorldState", strict=False),
        "platoon_msgs/msg/WorldState",
    )
    assert len(data) >= len(exact)
    if len(data) > len(exact) + 3:  # the wheel defect; fine if a fixed rclpy stops doing it
        with pytest.raises(SerdeError):
            decode.deserialize(data, "platoon_msgs/msg/WorldState")
    back = convert.world_from_msg(
        decode.deserialize(data, "platoon_msgs/msg/WorldState", strict=False)
    )
    assert_world_equal(back, empty)
    assert_world_equal(
        convert.world_from_msg(decode.deserialize(exact, "platoon_msgs/msg/WorldState")), empty
    )


@pytest.mark.ros
def test_msg_constants_match_core_enums(ros: SimpleNamespace) -> None:
    for role in Role:
        assert getattr(ros.msgs.V2VBeacon, f"ROLE_{role.name}") == role.value
    for kind in CommandKind:
        assert getattr(ros.msgs.PlatoonCommand, f"KIND_{kind.name}") == kind.value
    for cls in VehicleClass:
        assert getattr(ros.msgs.WorldState, f"CLASS_{cls.name}") == cls.value
    for ev in EventKind:
        assert getattr(ros.msgs.WorldEvent, f"KIND_{ev.name}") == ev.value


@pytest.mark.ros
def test_sensing_invalid_carries_non_finite(ros: SimpleNamespace) -> None:
    """With valid=False the measurement fields are meaningless; inf and nan pass unchanged."""
    s = replace(
        SENSING, valid=False, gap_m=math.inf, spacing_m=math.nan, ahead_speed_mps=-math.inf
    )
    back = convert.sensing_from_msg(
        ros.deser(ros.ser(convert.sensing_to_msg(s)), ros.msgs.Sensing)
    )
    assert back.valid is False
    assert back.gap_m == math.inf and back.ahead_speed_mps == -math.inf
    assert math.isnan(back.spacing_m)


@pytest.mark.ros
def test_world_arrays_are_typed_for_rclpy(ros: SimpleNamespace) -> None:
    """The packed arrays are array.array with rclpy's type codes (so no per-element checks)."""
    msg = convert.world_to_msg(sample_world())
    codes = {name: getattr(msg, name).typecode for name in WORLD_ARRAYS}
    assert codes == {
        "vehicle_id": "I",
        "vehicle_class": "B",
        "lane": "b",
        "position_m": "d",
        "speed_mps": "d",
        "accel_mps2": "d",
        "length_m": "f",
        "platoon_id": "I",
        "role": "B",
        "fuel_rate_lps": "d",
    }
    # and the result is a copy, not a view on the message's buffers
    back = convert.world_from_msg(msg)
    msg.position_m[0] = -1.0
    assert back.position_m[0] == 100.0


@pytest.mark.ros
def test_type_hashes_match_rosidl(ros: SimpleNamespace) -> None:
    """rosbags' RIHS01 of the registered .msg text equals the one rosidl generated."""
    share = Path(ros.msgs.__file__).resolve().parents[5] / "share" / "platoon_msgs" / "msg"
    for name in decode.MSG_NAMES:
        desc = json.loads((share / f"{name}.json").read_text())
        hashes = {h["type_name"]: h["hash_string"] for h in desc["type_hashes"]}
        type_name = decode.type_name(name)
        assert decode.type_hash(type_name) == hashes[type_name]


# --- time ------------------------------------------------------------------------------------


@given(st.integers(-(2**50), 2**50))
def test_ns_seconds_ns_is_exact(ns: int) -> None:
    assert convert.seconds_to_ns(convert.ns_to_seconds(ns)) == ns


@pytest.mark.ros
@pytest.mark.parametrize(
    ("stamp_s", "sec", "nanosec"),
    [
        (0.0, 0, 0),
        (0.3, 0, 300_000_000),
        (0.1 * 3, 0, 300_000_000),
        (1.5, 1, 500_000_000),
        (-0.25, -1, 750_000_000),
        (3600.000000001, 3600, 1),
    ],
)
def test_time_to_msg(ros: SimpleNamespace, stamp_s: float, sec: int, nanosec: int) -> None:
    t = convert.time_to_msg(stamp_s)
    assert (t.sec, t.nanosec) == (sec, nanosec)
    assert convert.stamp_ns(t) == sec * 1_000_000_000 + nanosec
    assert convert.time_from_msg(t) == pytest.approx(stamp_s, abs=1e-9)


@pytest.mark.ros
def test_time_out_of_range(ros: SimpleNamespace) -> None:
    with pytest.raises(InvalidMessageError, match="stamp_s"):
        convert.time_to_msg(2.0**31)
    with pytest.raises(InvalidMessageError, match="stamp_s: not finite"):
        convert.time_to_msg(math.nan)


# --- validation: dataclass -> msg --------------------------------------------------------------


def _one_line(exc: pytest.ExceptionInfo[BaseException]) -> str:
    text = str(exc.value)
    assert "\n" not in text and isinstance(exc.value, ValueError)
    return text


@pytest.mark.ros
@pytest.mark.parametrize("field", ["position_m", "speed_mps", "accel_mps2", "length_m"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_beacon_to_msg_rejects_non_finite(ros: SimpleNamespace, field: str, bad: float) -> None:
    with pytest.raises(InvalidMessageError) as exc:
        convert.beacon_to_msg(replace(BEACON, **{field: bad}))
    assert _one_line(exc).startswith(f"Beacon.{field}: ")


@pytest.mark.ros
@pytest.mark.parametrize(
    ("obj", "to_msg", "where"),
    [
        (replace(BEACON, lane=128), convert.beacon_to_msg, "Beacon.lane"),
        (replace(BEACON, vehicle_id=-1), convert.beacon_to_msg, "Beacon.vehicle_id"),
        (replace(BEACON, platoon_index=2**16), convert.beacon_to_msg, "Beacon.platoon_index"),
        (replace(BEACON, role=9), convert.beacon_to_msg, "Beacon.role"),
        (replace(BEACON, length_m=1e39), convert.beacon_to_msg, "Beacon.length_m"),
        (replace(BEACON, seq=1.5), convert.beacon_to_msg, "Beacon.seq"),
        (replace(SENSING, gap_m=math.nan), convert.sensing_to_msg, "Sensing.gap_m"),
        (replace(COMMAND, kind=0), convert.command_to_msg, "Command.kind"),
        (
            replace(COMMAND, catchup_timeout_s=math.inf),
            convert.command_to_msg,
            "Command.catchup_timeout_s",
        ),
        (
            replace(STATUS, member_ids=(4, -6)),
            convert.status_to_msg,
            "PlatoonStatus.member_ids[1]",
        ),
        (replace(STATUS, speed_mps=math.nan), convert.status_to_msg, "PlatoonStatus.speed_mps"),
        (
            replace(SENSING, valid=False, own_speed_mps=math.nan),
            convert.sensing_to_msg,
            "Sensing.own_speed_mps",
        ),
        (replace(SENSING, command_seq=-1), convert.sensing_to_msg, "Sensing.command_seq"),
        (replace(COMMAND, platoon_index=-1), convert.command_to_msg, "Command.platoon_index"),
        (
            replace(FORMATION_STEP, command_seqs=(1,)),
            convert.formation_step_to_msg,
            "FormationStep.command_seqs",
        ),
        (
            replace(FORMATION_STEP, vehicle_ids=(1, 2**32)),
            convert.formation_step_to_msg,
            "FormationStep.vehicle_ids[1]",
        ),
        (replace(EVENT, kind=0), convert.event_to_msg, "WorldEvent.kind"),
        (replace(EVENT, detail=b"x"), convert.event_to_msg, "WorldEvent.detail"),
    ],
)
def test_to_msg_rejects(ros: SimpleNamespace, obj: Any, to_msg: Any, where: str) -> None:
    with pytest.raises(InvalidMessageError) as exc:
        to_msg(obj)
    assert _one_line(exc).startswith(f"{where}: ")


@pytest.mark.ros
@pytest.mark.parametrize(
    ("field", "value", "where"),
    [
        ("position_m", np.array([1.0, np.nan, 3.0, 4.0]), "position_m[1]"),
        ("length_m", np.array([4.5, 4.5, 4.5, np.inf]), "length_m[3]"),
        ("vehicle_id", np.array([1, 2, 2**32, 4]), "vehicle_id[2]"),
        ("lane", np.array([0, 128, 0, 0]), "lane[1]"),
        ("role", np.array([0, 1, 7, 0]), "role[2]"),
        ("vehicle_class", np.array([0, 1, 2, 0]), "vehicle_class[2]"),
        ("speed_mps", np.array([1.0, 2.0]), "speed_mps"),
        ("platoon_id", np.array([0.5, 1.0, 1.0, 0.0]), "platoon_id"),
    ],
)
def test_world_to_msg_rejects(ros: SimpleNamespace, field: str, value: Any, where: str) -> None:
    world = sample_world()
    setattr(world, field, value)
    with pytest.raises(InvalidMessageError) as exc:
        convert.world_to_msg(world)
    assert _one_line(exc).startswith(f"WorldSnapshot.{where}: ")


# --- validation: msg -> dataclass (ROS-free: any object with the fields) -----------------------


def test_from_msg_accepts_any_object_with_the_fields() -> None:
    assert convert.beacon_from_msg(fake_msg(BEACON)) == BEACON
    assert convert.sensing_from_msg(fake_msg(SENSING)) == SENSING
    assert convert.command_from_msg(fake_msg(COMMAND)) == COMMAND
    assert convert.status_from_msg(fake_msg(STATUS)) == STATUS
    assert convert.formation_step_from_msg(fake_msg(FORMATION_STEP)) == FORMATION_STEP
    assert convert.event_from_msg(fake_msg(EVENT)) == EVENT
    world = sample_world()
    assert_world_equal(convert.world_from_msg(fake_msg(world)), world)


@pytest.mark.parametrize(
    ("obj", "field", "value", "from_msg", "where"),
    [
        (BEACON, "speed_mps", math.nan, convert.beacon_from_msg, "V2VBeacon.speed_mps"),
        (BEACON, "position_m", math.inf, convert.beacon_from_msg, "V2VBeacon.position_m"),
        (BEACON, "length_m", -math.inf, convert.beacon_from_msg, "V2VBeacon.length_m"),
        (BEACON, "role", 4, convert.beacon_from_msg, "V2VBeacon.role"),
        (SENSING, "spacing_m", math.nan, convert.sensing_from_msg, "Sensing.spacing_m"),
        (COMMAND, "kind", 9, convert.command_from_msg, "PlatoonCommand.kind"),
        (
            COMMAND,
            "catchup_speed_mps",
            math.nan,
            convert.command_from_msg,
            "PlatoonCommand.catchup_speed_mps",
        ),
        (STATUS, "speed_mps", math.inf, convert.status_from_msg, "PlatoonStatus.speed_mps"),
        (SENSING, "own_position_m", math.nan, convert.sensing_from_msg, "Sensing.own_position_m"),
        (SENSING, "hold_speed_mps", math.inf, convert.sensing_from_msg, "Sensing.hold_speed_mps"),
        (EVENT, "kind", 0, convert.event_from_msg, "WorldEvent.kind"),
        (
            FORMATION_STEP,
            "vehicle_ids",
            (1, 2, 3),
            convert.formation_step_from_msg,
            "FormationStep.command_seqs",
        ),
    ],
)
def test_from_msg_rejects(obj: Any, field: str, value: Any, from_msg: Any, where: str) -> None:
    msg = fake_msg(obj)
    setattr(msg, field, value)
    with pytest.raises(InvalidMessageError) as exc:
        from_msg(msg)
    assert _one_line(exc).startswith(f"{where}: ")
    if field not in ("role", "kind", "vehicle_ids"):  # (these cannot become a dataclass)
        from_msg(msg, validate=False)  # the caller may opt out


def test_from_msg_rejects_bad_nanosec() -> None:
    msg = fake_msg(BEACON)
    msg.header.stamp.nanosec = 1_000_000_000
    with pytest.raises(InvalidMessageError, match=r"^V2VBeacon\.header\.stamp\.nanosec: "):
        convert.beacon_from_msg(msg)


def test_sensing_from_msg_invalid_skips_checks() -> None:
    msg = fake_msg(replace(SENSING, valid=False))
    msg.gap_m = math.inf
    assert convert.sensing_from_msg(msg).gap_m == math.inf


@pytest.mark.parametrize(
    ("field", "value", "where"),
    [
        ("speed_mps", np.array([1.0, np.nan, 2.0, 3.0]), "speed_mps[1]"),
        ("fuel_rate_lps", np.array([1.0, 1.0, 1.0, -np.inf]), "fuel_rate_lps[3]"),
        ("role", np.array([0, 0, 0, 5]), "role[3]"),
        ("vehicle_class", np.array([3, 0, 0, 0]), "vehicle_class[0]"),
        ("lane", np.array([0, 0, 0]), "lane"),
    ],
)
def test_world_from_msg_rejects(field: str, value: Any, where: str) -> None:
    msg = fake_msg(sample_world())
    setattr(msg, field, value)
    with pytest.raises(InvalidMessageError) as exc:
        convert.world_from_msg(msg)
    assert _one_line(exc).startswith(f"WorldState.{where}: ")


# --- decode (ROS-free) -----------------------------------------------------------------------


def test_msg_texts_are_the_package_files() -> None:
    texts = decode.msg_texts()
    assert tuple(texts) == decode.MSG_TYPES
    msg_dir = ROOT / "ros_ws" / "src" / "platoon_msgs" / "msg"
    assert decode.msg_dir() == msg_dir
    for name in decode.MSG_NAMES:
        assert texts[decode.type_name(name)] == (msg_dir / f"{name}.msg").read_text()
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


def test_rosbags_mcap_round_trip(tmp_path: Path) -> None:
    """Write beacons to an MCAP bag with rosbags (typestore + QoS), read them back, convert."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    store = decode.typestore()
    type_name = "platoon_msgs/msg/V2VBeacon"
    beacon_cls = store.types[type_name]
    header_cls = store.types["std_msgs/msg/Header"]
    time_cls = store.types["builtin_interfaces/msg/Time"]
    sent = [replace(BEACON, seq=i, step=100 + i, stamp_s=(100 + i) / 10) for i in range(5)]
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(
            topics.BEACONS_TOPIC,
            type_name,
            typestore=store,
            offered_qos_profiles=[qos.rosbags_qos(qos.LOCKSTEP_QOS)],
        )
        for b in sent:
            ns = convert.seconds_to_ns(b.stamp_s)
            sec, nanosec = divmod(ns, 1_000_000_000)
            fields_ = {f.name: getattr(b, f.name) for f in fields(b) if f.name != "stamp_s"}
            fields_["role"] = int(b.role)
            msg = beacon_cls(
                header=header_cls(stamp=time_cls(sec=sec, nanosec=nanosec), frame_id="road"),
                **fields_,
            )
            writer.write(conn, ns, store.serialize_cdr(msg, type_name))
    with Reader(bag) as reader:
        (conn,) = reader.connections
        assert conn.ext.offered_qos_profiles == [qos.rosbags_qos(qos.LOCKSTEP_QOS)]
        got = [
            convert.beacon_from_msg(decode.deserialize(raw, conn.msgtype))
            for conn, _, raw in reader.messages()
        ]
    assert got == sent


def test_decode_and_convert_need_no_ros() -> None:
    """decode, convert's *_from_msg, topics: without rclpy or the built messages on the path."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = textwrap.dedent(
        """
        import sys
        import numpy as np
        from platoon_msgs_py import convert, decode, topics
        T = decode.typestore().types
        t = T["builtin_interfaces/msg/Time"](sec=1, nanosec=5)
        h = T["std_msgs/msg/Header"](stamp=t, frame_id="road")
        m = T["platoon_msgs/msg/PlatoonStatus"](
            header=h, platoon_id=1, leader_id=2, member_ids=np.array([2, 3], dtype="uint32"),
            lane=0, speed_mps=20.0, max_size=4,
        )
        name = "platoon_msgs/msg/PlatoonStatus"
        s = convert.status_from_msg(decode.deserialize(decode.serialize(m, name), name))
        assert s.member_ids == (2, 3) and s.stamp_s == 1.000000005, s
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


# --- topics ----------------------------------------------------------------------------------


def test_topic_names() -> None:
    assert topics.BEACONS_TOPIC == "/v2v/beacons"
    assert topics.PLATOON_STATUS_TOPIC == "/platoon/status"
    assert topics.WORLD_STATE_TOPIC == "/world/state"
    assert topics.CLOCK_TOPIC == "/clock"
    assert topics.vehicle_namespace(12) == "/vehicle_12"
    assert topics.sensing_topic(12) == "/vehicle_12/sensing"
    assert topics.command_topic(0) == "/vehicle_0/command"
    assert topics.vehicle_id_of_topic("/vehicle_12/sensing") == 12
    assert topics.vehicle_id_of_topic("/vehicle_012/sensing") is None
    assert topics.vehicle_id_of_topic("/v2v/beacons") is None
    assert topics.topic_type("/vehicle_3/command") == "platoon_msgs/msg/PlatoonCommand"
    assert topics.topic_type("/vehicle_3/sensing") == "platoon_msgs/msg/Sensing"
    assert topics.topic_type("/world/state") == "platoon_msgs/msg/WorldState"
    assert topics.topic_type("/vehicle_3/other") is None
    with pytest.raises(ValueError):
        topics.sensing_topic(-1)
    with pytest.raises(TypeError):
        topics.sensing_topic(True)


# --- QoS -------------------------------------------------------------------------------------


def test_qos_profiles() -> None:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    assert qos.V2V_QOS.reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos.LOCKSTEP_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert qos.LOCKSTEP_QOS.history == HistoryPolicy.KEEP_LAST
    assert qos.LOCKSTEP_QOS.depth >= 1000
    assert qos.COMMAND_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert qos.STATUS_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert qos.STATUS_QOS.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.STATUS_QOS.depth == 100
    for recorded in (
        qos.LOCKSTEP_QOS,
        qos.COMMAND_QOS,
        qos.FORMATION_STEP_QOS,
        qos.WORLD_EVENTS_QOS,
        qos.WORLD_STATE_QOS,
        qos.CLOCK_QOS,
    ):
        # a recorder that matches late still gets everything (see qos.py)
        assert recorded.reliability == ReliabilityPolicy.RELIABLE
        assert recorded.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert recorded.depth >= 100
    assert qos.v2v_qos() is qos.LOCKSTEP_QOS and qos.v2v_qos(lockstep=False) is qos.V2V_QOS
    assert qos.lockstep_qos(5000).depth == 5000
    with pytest.raises(ValueError):
        qos.lockstep_qos(0)


@pytest.mark.parametrize(
    "profile",
    ["V2V_QOS", "LOCKSTEP_QOS", "COMMAND_QOS", "STATUS_QOS", "WORLD_STATE_QOS", "CLOCK_QOS"],
)
def test_offered_qos_yaml_reads_back_in_rosbags(profile: str) -> None:
    from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

    p = getattr(qos, profile)
    text = qos.offered_qos_yaml(p)
    assert parse_qos(text) == [qos.rosbags_qos(p)]
    assert yaml.safe_load(text) == dump_qos_v9([qos.rosbags_qos(p)])
    item = yaml.safe_load(text)[0]
    assert item["depth"] == p.depth
    assert item["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert qos.offered_qos_yaml([p, p]).count("- history:") == 2
