"""Signed messages on the wire (issue 10 points 2, 3, 5): what a sender signs is what a receiver
checks after DDS serialization, every field is covered, the authority of each role holds, and
the world's intake refuses lies instead of taking an honest vehicle over."""

from __future__ import annotations

import struct
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from msgs_samples import ros_or_skip
from test_msgs_convert import SAMPLES

from platoon.agents.intake import BeaconIntake, Taken
from platoon.agents.screening import Refusal
from platoon.agents.suspicion import SuspicionBooks
from platoon.model.params import Model
from platoon.security import (
    COORDINATOR,
    WORLD,
    MessageKind,
    Rejection,
    create_authority,
    vehicle_principal,
)
from platoon.types import Beacon, Role, VehicleClass, WorldSnapshot
from platoon_msgs_py.channels import BEACONS, COMMAND, SENSING
from platoon_msgs_py.trust import Trust, content_bytes, signed_of

T_S = 10.0
KIND = {
    "V2VBeacon": MessageKind.BEACON,
    "Sensing": MessageKind.SENSING,
    "PlatoonCommand": MessageKind.COMMAND,
    "FormationStep": MessageKind.FORMATION_STEP,
    "WorldState": MessageKind.WORLD_STATE,
    "VehicleParams": MessageKind.VEHICLE_PARAMS,
}


@pytest.fixture(scope="module")
def ros() -> SimpleNamespace:
    return ros_or_skip()


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    names = [vehicle_principal(v) for v in (3, 4)] + [WORLD, COORDINATOR]
    return create_authority(tmp_path_factory.mktemp("keys") / "run", names)


def _beacon(x: float = 100.0, v: float = 20.0, step: int = 5, seq: int = 5) -> Beacon:
    return Beacon(4, 0, x, v, 0.0, 4.5, 0, 0, Role.NONE, seq, step * 0.1, step)


def test_every_signed_message_verifies_after_dds_serialization(
    ros: SimpleNamespace, keys: Path
) -> None:
    """Signed by its principal, serialized and read back as a receiver gets it: accepted; the
    certificate rides on the first message; with security off nothing is signed or checked."""
    signer, receiver = Trust.load(keys, WORLD), Trust.load(keys, vehicle_principal(3))
    for channel, obj in SAMPLES:
        if channel.message.name not in KIND:
            continue
        kind = KIND[channel.message.name]
        msg = signer.sign(channel.to_msg(obj), kind, T_S)
        back = ros.deser(ros.ser(msg), type(msg))
        assert content_bytes(back) == content_bytes(msg)
        assert receiver.check(back, kind, WORLD, T_S, latched=True) is None, channel.message.name
    assert receiver.counts() == {}
    off = Trust.load(None, WORLD)
    msg = off.sign(BEACONS.to_msg(_beacon()), MessageKind.BEACON, T_S)
    assert (
        signed_of(msg) == (None, None) and off.check(msg, MessageKind.BEACON, WORLD, T_S) is None
    )


_FORMATS = {"boolean": "?", "octet": "B", "uint8": "B", "int8": "b", "uint16": "H",
            "int16": "h", "uint32": "I", "int32": "i", "uint64": "Q", "int64": "q",
            "float": "f", "double": "d"}  # fmt: skip


def _reference_bytes(msg: Any, skip: str = "signature") -> bytes:
    """The signed content as the module docstring states it, one field at a time: numbers
    little-endian at their wire width, strings and sequences with a uint32 length."""
    out = b""
    for name, kind in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if name == skip:
            continue
        if kind in _FORMATS:
            out += struct.pack("<" + _FORMATS[kind], value)
        elif kind.startswith("string"):
            out += struct.pack("<I", len(value.encode())) + value.encode()
        elif kind.startswith("sequence<") or "[" in kind:
            inner = (
                kind[9:-1].split(",")[0] if kind.startswith("sequence<") else kind.split("[")[0]
            )
            out += struct.pack("<I", len(value))
            for item in value:
                out += (
                    struct.pack("<" + _FORMATS[inner], item)
                    if inner in _FORMATS
                    else _reference_bytes(item, skip="")
                )
        else:
            out += _reference_bytes(value, skip="")
    return out


def test_the_signed_content_is_every_field_packed_in_order(
    ros: SimpleNamespace, keys: Path
) -> None:
    """The packer (runs of scalars in one `struct` call) gives the bytes of packing each field
    on its own, for every message of the table, signed (certificate and all) or not."""
    signer = Trust.load(keys, WORLD)
    for channel, obj in SAMPLES:
        msg = channel.to_msg(obj)
        assert content_bytes(msg) == _reference_bytes(msg), channel.message.name
        if channel.message.name in KIND:
            signed = signer.sign(msg, KIND[channel.message.name], T_S)
            assert content_bytes(signed) == _reference_bytes(signed), channel.message.name


def test_a_change_to_any_field_breaks_the_signature(ros: SimpleNamespace, keys: Path) -> None:
    """The content covers every field but the signature: change one, and it is refused."""
    car, world = Trust.load(keys, vehicle_principal(4)), Trust.load(keys, WORLD)
    msg = car.sign(BEACONS.to_msg(_beacon()), MessageKind.BEACON, T_S)
    fields = [f for f in msg.get_fields_and_field_types() if f not in ("header", "signature")]
    for name in fields:
        forged = ros.deser(ros.ser(msg), type(msg))
        value = getattr(forged, name)
        setattr(forged, name, value + 1 if not isinstance(value, float) else value + 0.5)
        assert world.check(forged, MessageKind.BEACON, vehicle_principal(4), T_S) == (
            Rejection.BAD_SIGNATURE
        ), name
    forged = ros.deser(ros.ser(msg), type(msg))
    forged.header.stamp.sec += 1
    assert world.check(forged, MessageKind.BEACON, vehicle_principal(4), T_S) == (
        Rejection.BAD_SIGNATURE
    )


def test_authority_by_role(ros: SimpleNamespace, keys: Path) -> None:
    """Only the coordinator signs commands and only the world sensing; a vehicle's key signs
    only its own beacons; an outsider's key (another authority) is nobody's."""
    car = Trust.load(keys, vehicle_principal(3))
    cav = Trust.load(keys, vehicle_principal(4))
    command = COMMAND.to_msg(SAMPLES_BY_NAME()["PlatoonCommand"])
    sensing = SENSING.to_msg(SAMPLES_BY_NAME()["Sensing"])
    car.sign(command, MessageKind.COMMAND, T_S)
    car.sign(sensing, MessageKind.SENSING, T_S + 0.01)
    assert cav.check(command, MessageKind.COMMAND, COORDINATOR, T_S) == Rejection.WRONG_SIGNER
    assert cav.check(sensing, MessageKind.SENSING, WORLD, T_S) == Rejection.WRONG_SIGNER
    beacon = car.sign(BEACONS.to_msg(_beacon()), MessageKind.BEACON, T_S + 0.02)
    assert cav.check(beacon, MessageKind.BEACON, vehicle_principal(4), T_S) == (
        Rejection.WRONG_SIGNER
    )
    # a signature for one kind of message never passes as another's
    beacon = car.sign(BEACONS.to_msg(_beacon()), MessageKind.SENSING, T_S + 0.03)
    assert cav.check(beacon, MessageKind.BEACON, vehicle_principal(3), T_S) == (
        Rejection.BAD_SIGNATURE
    )


def test_outsider_unsigned_stale_future_and_replayed_messages_are_refused(
    ros: SimpleNamespace, keys: Path, tmp_path: Path
) -> None:
    outsider_dir = create_authority(tmp_path / "rogue", [vehicle_principal(4)])
    outsider = Trust.load(outsider_dir, vehicle_principal(4))
    car, world = Trust.load(keys, vehicle_principal(4)), Trust.load(keys, WORLD)
    who = vehicle_principal(4)
    unsigned = BEACONS.to_msg(_beacon())
    assert world.check(unsigned, MessageKind.BEACON, who, T_S) == Rejection.UNSIGNED
    forged = outsider.sign(BEACONS.to_msg(_beacon()), MessageKind.BEACON, T_S)
    assert world.check(forged, MessageKind.BEACON, who, T_S) == Rejection.BAD_CERTIFICATE
    genuine = car.sign(BEACONS.to_msg(_beacon(seq=6)), MessageKind.BEACON, T_S)
    assert world.check(genuine, MessageKind.BEACON, who, T_S) is None
    assert world.check(genuine, MessageKind.BEACON, who, T_S + 0.5) == Rejection.REPLAY
    late = car.sign(BEACONS.to_msg(_beacon(seq=7)), MessageKind.BEACON, T_S - 2.5)
    assert world.check(late, MessageKind.BEACON, who, T_S) == Rejection.STALE
    early = car.sign(BEACONS.to_msg(_beacon(seq=8)), MessageKind.BEACON, T_S + 0.1)
    assert world.check(early, MessageKind.BEACON, who, T_S) == Rejection.FUTURE
    counts = world.counts()
    assert counts == {"unsigned": 1, "bad_certificate": 1, "replay": 1, "stale": 1, "future": 1}


@settings(max_examples=60, deadline=None)
@given(garbage=st.binary(max_size=80), when=st.integers(-(2**63), 2**63 - 1))
def test_hostile_signature_fields_are_refused_and_never_raise(
    garbage: bytes, when: int, keys: Path
) -> None:
    ros_or_skip()
    world = Trust.load(keys, WORLD)
    msg = BEACONS.to_msg(_beacon())
    msg.signature.signer = np.frombuffer(garbage[:8].ljust(8, b"\1"), np.uint8)
    msg.signature.generation_time_ns = when
    msg.signature.value = np.frombuffer(garbage[:64].ljust(64, b"\1"), np.uint8)
    msg.signature.certificate = garbage
    assert world.check(msg, MessageKind.BEACON, vehicle_principal(4), T_S) is not None


def SAMPLES_BY_NAME() -> dict[str, Any]:  # noqa: N802 - a constant, built lazily
    return {channel.message.name: obj for channel, obj in SAMPLES}


# --- the world's intake (ROS-free) -----------------------------------------------------------


def _world(x: float, v: float, step: int = 5) -> WorldSnapshot:
    one = lambda value, dtype: np.array([value], dtype)  # noqa: E731
    return WorldSnapshot(
        step=step,
        stamp_s=step * 0.1,
        vehicle_id=one(4, np.int64),
        vehicle_class=one(VehicleClass.CAV, np.int64),
        lane=one(0, np.int64),
        position_m=one(x, np.float64),
        speed_mps=one(v, np.float64),
        accel_mps2=one(0.0, np.float64),
        length_m=one(4.5, np.float64),
        platoon_id=one(0, np.int64),
        role=one(0, np.int64),
        fuel_rate_lps=one(0.0, np.float64),
        link_mode=one(0, np.int64),
    )


def test_lockstep_intake_refuses_lies_and_equivocation_without_a_takeover() -> None:
    """A forged +30 m, +10 m/s or next-but-one-step state is refused (counted), the genuine
    state for the step still taken; a second, different signed state for the step is
    equivocation; the genuine one again is a duplicate."""
    model = Model()
    intake = BeaconIntake(lockstep=True, step_s=0.1)
    intake.world_at(_world(100.0, 20.0))
    honest = _beacon(x=102.0, v=20.0, step=6)
    for lie in (
        replace(honest, position_m=132.0),
        replace(honest, speed_mps=30.0),
        replace(honest, step=7),
    ):
        assert intake.take(4, lie, model, 0.0) is Taken.REFUSED
        assert intake.refusal is not None and intake.refusal[0] is Refusal.IMPLAUSIBLE
    assert intake.take(4, honest, model, 0.0) is Taken.STATE
    assert intake.take(4, honest, model, 0.0) is Taken.DUPLICATE
    assert intake.take(4, replace(honest, position_m=102.01), model, 0.0) is Taken.REFUSED
    assert intake.refusal is not None and intake.refusal[0] is Refusal.EQUIVOCATION
    assert intake.beacons[4] == honest and intake.reported_step(4) == 6


def test_real_time_intake_refuses_a_jump_and_keeps_the_last_good_state() -> None:
    model = Model()
    intake = BeaconIntake(lockstep=False, step_s=0.1)
    intake.world_at(_world(100.0, 20.0))
    good = replace(_beacon(x=100.0, v=20.0, step=6), stamp_s=0.5)
    assert intake.take(4, good, model, 1.0) is Taken.STATE
    jump = replace(good, position_m=130.0, step=7, stamp_s=0.6)
    assert intake.take(4, jump, model, 1.1) is Taken.REFUSED
    assert intake.beacons[4] == good and intake.seen_s[4] == 1.0
    assert intake.take(4, jump, model, 1.1, watched=True) is Taken.STATE  # the watchdog judges


def test_suspicion_books_tell_refusals_at_a_bounded_rate_and_each_detection_once() -> None:
    books = SuspicionBooks()
    assert books.refusals_to_tell({}, 0.0) is None
    assert books.refusals_to_tell({"replay": 3}, 1.0) == "messages refused: replay 3"
    assert books.refusals_to_tell({"replay": 9}, 1.5) is None  # within the second
    assert books.refusals_to_tell({"replay": 9, "stale": 1}, 2.1) == (
        "messages refused: replay 6, stale 1"
    )
    assert books.suspect(5, 4, "radar", 10.0) == "vehicle 5: radar"
    assert books.suspect(5, 4, "radar", 12.0) is None
    assert books.suspect(0, 4, "equivocation", 12.0) == "the world: equivocation"
    assert books.suspect(5, 4, "radar", 16.0) is not None
    assert [m["reporter"] for m in books.misbehaviour] == [5, 0, 5]
