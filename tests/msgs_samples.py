"""Samples and hypothesis strategies of every platoon_msgs dataclass, for the message tests."""

from __future__ import annotations

import math
import os
from dataclasses import fields
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import strategies as st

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
from platoon_msgs_py import convert


def ros_or_skip() -> SimpleNamespace:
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
    link_mode=st.sampled_from(LinkMode),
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
    ahead_connected=st.booleans(),
    fallback=st.booleans(),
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
vehicle_params = st.builds(
    VehicleParams,
    vehicle_id=u32,
    mass_kg=f64,
    power_kw=f64,
    time_gap_s=f64,
    gain_per_s=f64,
    stamp_s=stamps,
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
        link_mode=ints(st.sampled_from([int(m) for m in LinkMode])),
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


# --- samples -------------------------------------------------------------------------------------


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
        link_mode=np.array([0, 1, 2, 3][:n], dtype=np.int64),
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
    link_mode=LinkMode.RADAR,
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
    ahead_connected=True,
    fallback=True,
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
PARAMS = VehicleParams(
    vehicle_id=7, mass_kg=1495.0, power_kw=151.0, time_gap_s=0.6, gain_per_s=0.5, stamp_s=12.3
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
        ns.link_mode = int(obj.link_mode)
    if isinstance(obj, (Command, WorldEvent)):
        ns.kind = int(obj.kind)
    if isinstance(obj, Sensing):  # the wire's form of "no cap" (inf)
        ns.speed_capped = obj.speed_cap_mps != math.inf
        ns.speed_cap_mps = obj.speed_cap_mps if ns.speed_capped else 0.0
    return ns
