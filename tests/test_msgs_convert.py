"""platoon_msgs_py conversions: dataclass <-> message round trips, CDR bytes, validation, time.

Tests marked ``ros`` build rclpy messages of the generated ``platoon_msgs`` (the environment
``./dev test`` exports); the others run on plain Python objects and rosbags alone. The channel
table, the field specs against the ``.msg`` files, QoS and decoding: ``test_msgs_channels.py``.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from msgs_samples import (
    BEACON,
    COMMAND,
    EVENT,
    FORMATION_STEP,
    PARAMS,
    SENSING,
    STATUS,
    WORLD_ARRAYS,
    assert_world_equal,
    beacons,
    commands,
    events,
    fake_msg,
    formation_steps,
    ros_or_skip,
    sample_world,
    sensings,
    statuses,
    vehicle_params,
    worlds,
)

from platoon.types import WorldSnapshot
from platoon_msgs_py import channels, convert, decode
from platoon_msgs_py.channels import (
    BEACONS,
    VEHICLE_PARAMS,
    WORLD_EVENTS,
    WORLD_STATE,
)
from platoon_msgs_py.channels import COMMAND as COMMANDS
from platoon_msgs_py.channels import FORMATION_STEP as FORMATION_STEPS
from platoon_msgs_py.channels import SENSING as SENSINGS
from platoon_msgs_py.channels import STATUS as STATUSES
from platoon_msgs_py.convert import InvalidMessageError


@pytest.fixture(scope="module")
def ros() -> SimpleNamespace:
    """rclpy serialization and the generated messages; skipped only outside ./dev."""
    return ros_or_skip()


# --- round trips through rclpy messages ------------------------------------------------------

CASES = [
    (BEACONS, beacons),
    (SENSINGS, sensings),
    (COMMANDS, commands),
    (STATUSES, statuses),
    (FORMATION_STEPS, formation_steps),
    (WORLD_EVENTS, events),
    (VEHICLE_PARAMS, vehicle_params),
]
SAMPLES = [
    (BEACONS, BEACON),
    (SENSINGS, SENSING),
    (COMMANDS, COMMAND),
    (STATUSES, STATUS),
    (WORLD_STATE, sample_world()),
    (FORMATION_STEPS, FORMATION_STEP),
    (WORLD_EVENTS, EVENT),
    (VEHICLE_PARAMS, PARAMS),
]

#: sha256 of the canonical CDR (zero padding) of each sample, as the hand-written converters
#: made it before the field specifications replaced them (VehicleParams: from its first spec).
#: Lockstep recordings are compared with embedded ones, so these bytes must not change.
#: V2VBeacon, Sensing and WorldState changed once, on purpose, when their messages gained
#: link_mode / ahead_connected and fallback / the link_mode column (issue 9, "V2V in every
#: mode"; the samples carry non-default values of them); the others are the original pins.
#: The six messages that carry authority changed once more when they gained `signature` (and
#: V2VBeacon `distrusted_id`; issue 10, trusted V2V): unsigned here, as the engine records them.
GOLDEN_SHA256 = {
    "V2VBeacon": "4b295bfeafbb658c7806da6d56b6dfcc9173a79149d7453abf41b87e14544f7e",
    "Sensing": "a99273f7498e8c545e06c7ce6f88c1e5c462cf013260f66ca38e8a49101b4a2a",
    "PlatoonCommand": "76ae18ae2c4c934297bf1784063f9a8da10f5bec697f2d690e8e874db9ddfa12",
    "PlatoonStatus": "a34bd48c35801d59323be63bf8cd229cd783aab3db4fc3d710e81fa5a4a15c75",
    "WorldState": "700cfd24d284072aece5206fa0e294b50c074e2dd3ac352f024023a0224bab51",
    "FormationStep": "897a94ec1f996993c5a9aabaac11b69f9860dc08f3f94937bdef821052e132fc",
    "WorldEvent": "fee6b8f42c10dec09d51e2a0a5ad27cc97a30a83d74182ca125f147c37d5294a",
    "VehicleParams": "d0668ee5569ccdf2a08bb06f9e37f7655c272f68a7b45b3e4ae6c6c01cf9c1d7",
}


def _canonical(data: bytes, type_name: str) -> bytes:
    """CDR with zero padding (rclpy leaves padding bytes unspecified)."""
    return decode.serialize(decode.deserialize(data, type_name, strict=False), type_name)


@pytest.mark.ros
@pytest.mark.parametrize(("channel", "strategy"), CASES, ids=[c[0].message.name for c in CASES])
def test_round_trip(ros: SimpleNamespace, channel: channels.Channel[Any], strategy: Any) -> None:
    """dataclass -> msg -> dataclass, -> CDR -> rclpy and rosbags, and back: all equal; and the
    ROS-free encoding gives the same bytes."""
    msg_type = getattr(ros.msgs, channel.message.name)
    type_name = channel.type_name

    @settings(max_examples=60, deadline=None)
    @given(strategy)
    def check(obj: Any) -> None:
        msg = channel.to_msg(obj)
        assert isinstance(msg, msg_type)
        assert msg.header.frame_id == "road"
        assert channel.from_msg(msg) == obj
        data = ros.ser(msg)
        assert channel.from_msg(ros.deser(data, msg_type)) == obj
        decoded = decode.deserialize(data, type_name, strict=False)
        assert channel.from_msg(decoded) == obj
        # and rosbags' serialization reads back in rclpy (not byte-compared: rclpy leaves CDR
        # alignment padding uninitialized, rosbags writes zeros)
        assert ros.deser(decode.serialize(decoded, type_name), msg_type) == msg
        assert channel.encode(obj) == decode.serialize(decoded, type_name)
        assert channel.decode(channel.encode(obj)) == obj

    check()


@pytest.mark.ros
@settings(max_examples=40, deadline=None)
@given(worlds())
def test_world_round_trip(ros: SimpleNamespace, world: WorldSnapshot) -> None:
    msg = WORLD_STATE.to_msg(world)
    assert isinstance(msg, ros.msgs.WorldState)
    assert_world_equal(WORLD_STATE.from_msg(msg), world)
    data = ros.ser(msg)
    assert_world_equal(WORLD_STATE.from_msg(ros.deser(data, ros.msgs.WorldState)), world)
    decoded = decode.deserialize(data, "platoon_msgs/msg/WorldState", strict=False)
    assert_world_equal(WORLD_STATE.from_msg(decoded), world)
    again = ros.deser(
        decode.serialize(decoded, "platoon_msgs/msg/WorldState"), ros.msgs.WorldState
    )
    assert again == msg
    assert WORLD_STATE.encode(world) == decode.serialize(decoded, "platoon_msgs/msg/WorldState")


@pytest.mark.ros
@pytest.mark.parametrize(("channel", "obj"), SAMPLES, ids=[c[0].message.name for c in SAMPLES])
def test_cdr_bytes_are_what_they_were(
    ros: SimpleNamespace, channel: channels.Channel[Any], obj: Any
) -> None:
    """The bytes of each sample, through rclpy and ROS-free, equal the recorded digests."""
    want = GOLDEN_SHA256[channel.message.name]
    assert (
        hashlib.sha256(_canonical(ros.ser(channel.to_msg(obj)), channel.type_name)).hexdigest()
        == want
    )
    assert hashlib.sha256(channel.encode(obj)).hexdigest() == want


@pytest.mark.ros
def test_decoded_fields_equal_rclpy_fields(ros: SimpleNamespace) -> None:
    """Field by field, the rosbags-decoded message equals the rclpy one it was serialized from."""
    for channel, obj in SAMPLES:
        msg = channel.to_msg(obj)
        type_name = decode.type_name(type(msg).__name__)
        decoded = decode.deserialize(ros.ser(msg), type_name, strict=False)
        assert decoded.header.stamp.sec == msg.header.stamp.sec
        assert decoded.header.stamp.nanosec == msg.header.stamp.nanosec
        assert decoded.header.frame_id == "road"
        for field in msg.get_fields_and_field_types():
            if field == "header":
                continue
            want, got = getattr(msg, field), getattr(decoded, field)
            if field == "signature":  # nested: field by field
                for part in want.get_fields_and_field_types():
                    np.testing.assert_array_equal(
                        np.asarray(getattr(got, part)),
                        np.asarray(getattr(want, part)),
                        err_msg=f"{type_name}.signature.{part}",
                    )
            elif isinstance(got, np.ndarray):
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
    data = ros.ser(WORLD_STATE.to_msg(empty))
    exact = _canonical(data, "platoon_msgs/msg/WorldState")
    assert len(data) >= len(exact)
    if len(data) > len(exact) + 3:  # the wheel defect; fine if a fixed rclpy stops doing it
        with pytest.raises(SerdeError):
            decode.deserialize(data, "platoon_msgs/msg/WorldState")
    assert_world_equal(WORLD_STATE.decode(data, strict=False), empty)
    assert_world_equal(WORLD_STATE.decode(exact), empty)
    assert exact == WORLD_STATE.encode(empty)


@pytest.mark.ros
def test_msg_constants_match_core_enums(ros: SimpleNamespace) -> None:
    from platoon.types import CommandKind, EventKind, LinkMode, Role, VehicleClass

    for role in Role:
        assert getattr(ros.msgs.V2VBeacon, f"ROLE_{role.name}") == role.value
    for mode in LinkMode:
        assert getattr(ros.msgs.V2VBeacon, f"LINK_{mode.name}") == mode.value
        assert getattr(ros.msgs.WorldState, f"LINK_{mode.name}") == mode.value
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
    back = SENSINGS.from_msg(ros.deser(ros.ser(SENSINGS.to_msg(s)), ros.msgs.Sensing))
    assert back.valid is False
    assert back.gap_m == math.inf and back.ahead_speed_mps == -math.inf
    assert math.isnan(back.spacing_m)


@pytest.mark.ros
def test_world_arrays_are_typed_for_rclpy(ros: SimpleNamespace) -> None:
    """The packed arrays are array.array with rclpy's type codes (so no per-element checks)."""
    msg = WORLD_STATE.to_msg(sample_world())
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
        "link_mode": "B",
    }
    assert STATUSES.to_msg(STATUS).member_ids.typecode == "I"
    empty = FORMATION_STEPS.to_msg(replace(FORMATION_STEP, vehicle_ids=(), command_seqs=()))
    assert (empty.vehicle_ids.typecode, len(empty.vehicle_ids), len(empty.command_seqs)) == (
        "I",
        0,
        0,
    )
    # and the result is a copy, not a view on the message's buffers
    back = WORLD_STATE.from_msg(msg)
    msg.position_m[0] = -1.0
    assert back.position_m[0] == 100.0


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
    # a message's header stamp is the same
    assert BEACONS.to_msg(replace(BEACON, stamp_s=stamp_s)).header.stamp == t


@pytest.mark.ros
def test_time_out_of_range(ros: SimpleNamespace) -> None:
    with pytest.raises(InvalidMessageError, match="stamp_s"):
        convert.time_to_msg(2.0**31)
    with pytest.raises(InvalidMessageError, match="stamp_s: not finite"):
        convert.time_to_msg(math.nan)
    with pytest.raises(InvalidMessageError, match=r"^Beacon\.stamp_s: out of builtin_"):
        BEACONS.to_msg(replace(BEACON, stamp_s=2.0**31))
    with pytest.raises(InvalidMessageError, match=r"^VehicleParams\.stamp_s: not finite"):
        VEHICLE_PARAMS.to_msg(replace(PARAMS, stamp_s=math.nan))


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
        BEACONS.to_msg(replace(BEACON, **{field: bad}))
    assert _one_line(exc).startswith(f"Beacon.{field}: ")


@pytest.mark.ros
@pytest.mark.parametrize("encode", ["to_msg", "encode"])
@pytest.mark.parametrize(
    ("obj", "channel", "where"),
    [
        (replace(BEACON, lane=128), BEACONS, "Beacon.lane"),
        (replace(BEACON, vehicle_id=-1), BEACONS, "Beacon.vehicle_id"),
        (replace(BEACON, platoon_index=2**16), BEACONS, "Beacon.platoon_index"),
        (replace(BEACON, role=9), BEACONS, "Beacon.role"),
        (replace(BEACON, link_mode=4), BEACONS, "Beacon.link_mode"),
        (replace(BEACON, length_m=1e39), BEACONS, "Beacon.length_m"),
        (replace(BEACON, seq=1.5), BEACONS, "Beacon.seq"),
        (replace(SENSING, gap_m=math.nan), SENSINGS, "Sensing.gap_m"),
        (replace(SENSING, speed_cap_mps=math.nan), SENSINGS, "Sensing.speed_cap_mps"),
        (replace(SENSING, speed_cap_mps=-math.inf), SENSINGS, "Sensing.speed_cap_mps"),
        (replace(COMMAND, kind=0), COMMANDS, "Command.kind"),
        (replace(COMMAND, catchup_timeout_s=math.inf), COMMANDS, "Command.catchup_timeout_s"),
        (replace(STATUS, member_ids=(4, -6)), STATUSES, "PlatoonStatus.member_ids[1]"),
        (replace(STATUS, speed_mps=math.nan), STATUSES, "PlatoonStatus.speed_mps"),
        (
            replace(SENSING, valid=False, own_speed_mps=math.nan),
            SENSINGS,
            "Sensing.own_speed_mps",
        ),
        (replace(SENSING, command_seq=-1), SENSINGS, "Sensing.command_seq"),
        (replace(COMMAND, platoon_index=-1), COMMANDS, "Command.platoon_index"),
        (
            replace(FORMATION_STEP, command_seqs=(1,)),
            FORMATION_STEPS,
            "FormationStep.command_seqs",
        ),
        (
            replace(FORMATION_STEP, vehicle_ids=(1, 2**32)),
            FORMATION_STEPS,
            "FormationStep.vehicle_ids[1]",
        ),
        (replace(EVENT, kind=0), WORLD_EVENTS, "WorldEvent.kind"),
        (replace(EVENT, detail=b"x"), WORLD_EVENTS, "WorldEvent.detail"),
        (replace(PARAMS, vehicle_id=2**32), VEHICLE_PARAMS, "VehicleParams.vehicle_id"),
        (replace(PARAMS, mass_kg=math.nan), VEHICLE_PARAMS, "VehicleParams.mass_kg"),
        (replace(PARAMS, power_kw=math.inf), VEHICLE_PARAMS, "VehicleParams.power_kw"),
        (replace(PARAMS, time_gap_s="0.6"), VEHICLE_PARAMS, "VehicleParams.time_gap_s"),
        (replace(PARAMS, gain_per_s=-math.inf), VEHICLE_PARAMS, "VehicleParams.gain_per_s"),
    ],
)
def test_to_msg_rejects(
    ros: SimpleNamespace, obj: Any, channel: channels.Channel[Any], where: str, encode: str
) -> None:
    """Both ways of building a message, rclpy and ROS-free, check the same."""
    with pytest.raises(InvalidMessageError) as exc:
        getattr(channel, encode)(obj)
    assert _one_line(exc).startswith(f"{where}: ")


@pytest.mark.ros
@pytest.mark.parametrize(
    ("field", "value", "where"),
    [
        ("position_m", np.array([1.0, np.nan, 3.0, 4.0]), "position_m[1]"),
        ("length_m", np.array([4.5, 4.5, 4.5, np.inf]), "length_m[3]"),
        ("length_m", np.array([4.5, 1e39, 4.5, 4.5]), "length_m[1]"),
        ("vehicle_id", np.array([1, 2, 2**32, 4]), "vehicle_id[2]"),
        ("lane", np.array([0, 128, 0, 0]), "lane[1]"),
        ("role", np.array([0, 1, 7, 0]), "role[2]"),
        ("link_mode", np.array([0, 4, 0, 0]), "link_mode[1]"),
        ("vehicle_class", np.array([0, 1, 2, 0]), "vehicle_class[2]"),
        ("speed_mps", np.array([1.0, 2.0]), "speed_mps"),
        ("link_mode", np.array([0, 1]), "link_mode"),
        ("platoon_id", np.array([0.5, 1.0, 1.0, 0.0]), "platoon_id"),
        ("platoon_id", np.zeros(0), "platoon_id"),
        ("accel_mps2", np.zeros((4, 1)), "accel_mps2"),
        ("fuel_rate_lps", np.array(["a"] * 4), "fuel_rate_lps"),
    ],
)
def test_world_to_msg_rejects(ros: SimpleNamespace, field: str, value: Any, where: str) -> None:
    world = sample_world()
    setattr(world, field, value)
    with pytest.raises(InvalidMessageError) as exc:
        WORLD_STATE.to_msg(world)
    assert _one_line(exc).startswith(f"WorldSnapshot.{where}: ")


# --- validation: msg -> dataclass (ROS-free: any object with the fields) -----------------------


def test_from_msg_accepts_any_object_with_the_fields() -> None:
    for channel, obj in SAMPLES:
        if channel is WORLD_STATE:
            assert_world_equal(channel.from_msg(fake_msg(obj)), obj)
        else:
            assert channel.from_msg(fake_msg(obj)) == obj


@pytest.mark.parametrize(
    ("obj", "field", "value", "channel", "where"),
    [
        (BEACON, "speed_mps", math.nan, BEACONS, "V2VBeacon.speed_mps"),
        (BEACON, "position_m", math.inf, BEACONS, "V2VBeacon.position_m"),
        (BEACON, "length_m", -math.inf, BEACONS, "V2VBeacon.length_m"),
        (BEACON, "role", 4, BEACONS, "V2VBeacon.role"),
        (BEACON, "link_mode", 4, BEACONS, "V2VBeacon.link_mode"),
        (SENSING, "spacing_m", math.nan, SENSINGS, "Sensing.spacing_m"),
        (COMMAND, "kind", 9, COMMANDS, "PlatoonCommand.kind"),
        (
            COMMAND,
            "catchup_speed_mps",
            math.nan,
            COMMANDS,
            "PlatoonCommand.catchup_speed_mps",
        ),
        (STATUS, "speed_mps", math.inf, STATUSES, "PlatoonStatus.speed_mps"),
        (SENSING, "own_position_m", math.nan, SENSINGS, "Sensing.own_position_m"),
        (SENSING, "hold_speed_mps", math.inf, SENSINGS, "Sensing.hold_speed_mps"),
        (EVENT, "kind", 0, WORLD_EVENTS, "WorldEvent.kind"),
        (FORMATION_STEP, "vehicle_ids", (1, 2, 3), FORMATION_STEPS, "FormationStep.command_seqs"),
        (PARAMS, "mass_kg", math.nan, VEHICLE_PARAMS, "VehicleParams.mass_kg"),
        (PARAMS, "gain_per_s", math.inf, VEHICLE_PARAMS, "VehicleParams.gain_per_s"),
    ],
)
def test_from_msg_rejects(
    obj: Any, field: str, value: Any, channel: channels.Channel[Any], where: str
) -> None:
    msg = fake_msg(obj)
    setattr(msg, field, value)
    with pytest.raises(InvalidMessageError) as exc:
        channel.from_msg(msg)
    assert _one_line(exc).startswith(f"{where}: ")
    if field not in ("role", "kind", "link_mode", "vehicle_ids"):  # (cannot be a dataclass)
        channel.from_msg(msg, validate=False)  # the caller may opt out


def test_from_msg_rejects_bad_nanosec() -> None:
    msg = fake_msg(BEACON)
    msg.header.stamp.nanosec = 1_000_000_000
    with pytest.raises(InvalidMessageError, match=r"^V2VBeacon\.header\.stamp\.nanosec: "):
        BEACONS.from_msg(msg)
    msg = fake_msg(PARAMS)
    msg.header.stamp.nanosec = -1
    with pytest.raises(InvalidMessageError, match=r"^VehicleParams\.header\.stamp\.nanosec: "):
        VEHICLE_PARAMS.from_msg(msg)


def test_sensing_from_msg_invalid_skips_checks() -> None:
    msg = fake_msg(replace(SENSING, valid=False))
    msg.gap_m = math.inf
    assert SENSINGS.from_msg(msg).gap_m == math.inf


def test_sensing_speed_cap_is_inf_without_the_flag() -> None:
    """The wire carries the cap as a flag and a finite value; the core as inf for none."""
    msg = fake_msg(SENSING)
    assert msg.speed_capped is False and SENSINGS.from_msg(msg).speed_cap_mps == math.inf
    msg.speed_cap_mps = math.nan  # meaningless without the flag
    assert SENSINGS.from_msg(msg).speed_cap_mps == math.inf
    msg.speed_capped, msg.speed_cap_mps = True, 12.5
    assert SENSINGS.from_msg(msg).speed_cap_mps == 12.5
    msg.speed_cap_mps = math.inf
    with pytest.raises(InvalidMessageError, match=r"^Sensing\.speed_cap_mps: "):
        SENSINGS.from_msg(msg)


@pytest.mark.parametrize(
    ("field", "value", "where"),
    [
        ("speed_mps", np.array([1.0, np.nan, 2.0, 3.0]), "speed_mps[1]"),
        ("fuel_rate_lps", np.array([1.0, 1.0, 1.0, -np.inf]), "fuel_rate_lps[3]"),
        ("length_m", np.array([np.nan, 1.0, 1.0, 1.0], dtype=np.float32), "length_m[0]"),
        ("role", np.array([0, 0, 0, 5]), "role[3]"),
        ("link_mode", np.array([0, 0, 9, 0]), "link_mode[2]"),
        ("vehicle_class", np.array([3, 0, 0, 0]), "vehicle_class[0]"),
        ("lane", np.array([0, 0, 0]), "lane"),
    ],
)
def test_world_from_msg_rejects(field: str, value: Any, where: str) -> None:
    msg = fake_msg(sample_world())
    setattr(msg, field, value)
    with pytest.raises(InvalidMessageError) as exc:
        WORLD_STATE.from_msg(msg)
    assert _one_line(exc).startswith(f"WorldState.{where}: ")
