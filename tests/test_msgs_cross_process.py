"""Cross-process: a publisher process sends every platoon_msgs message; this process receives them.

The publisher is this file run as a script (``python test_msgs_cross_process.py --publish``),
started with the test's environment, loopback-only discovery and a ROS_DOMAIN_ID private to
this test session. It publishes every message type (and an empty WorldState on a test topic)
every 50 ms until its stdin closes or 30 s pass, so no orphan outlives the test even if pytest
is killed. The test receives each type (all of platoon_msgs_py.decode.MSG_NAMES) through typed
subscriptions, and the world state and beacons also raw (the CDR bytes on the wire), decoded
with rosbags.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from platoon.types import (
    Beacon,
    Command,
    CommandKind,
    EventKind,
    FormationStep,
    PlatoonStatus,
    Role,
    Sensing,
    VehicleParams,
    WorldEvent,
    WorldSnapshot,
)
from platoon_msgs_py import decode
from platoon_msgs_py.channels import (
    BEACONS,
    COMMAND,
    FORMATION_STEP,
    SENSING,
    STATUS,
    VEHICLE_PARAMS,
    WORLD_EVENTS,
    WORLD_STATE,
)

pytestmark = pytest.mark.ros

VEHICLE = 7
EMPTY_WORLD_TOPIC = "/platoon_msgs_test/empty_world"
RECEIVE_TIMEOUT_S = 15.0
PUBLISHER_LIFETIME_S = 30.0

# Not inherited by the two processes: anything that could widen discovery beyond loopback.
_DISCOVERY_VARS = (
    "ROS_STATIC_PEERS",
    "FASTRTPS_DEFAULT_PROFILES_FILE",
    "FASTDDS_DEFAULT_PROFILES_FILE",
)


def expected() -> dict[str, Any]:
    """What the publisher sends, as core dataclasses."""
    n = 3
    return {
        "beacon": Beacon(
            vehicle_id=VEHICLE,
            lane=2,
            position_m=1500.25,
            speed_mps=26.5,
            accel_mps2=-0.75,
            length_m=4.5,
            platoon_id=3,
            platoon_index=1,
            role=Role.FOLLOWER,
            seq=41,
            stamp_s=12.3,
            step=123,
        ),
        "sensing": Sensing(
            vehicle_id=VEHICLE,
            valid=True,
            ahead_id=6,
            gap_m=15.5,
            spacing_m=20.0,
            ahead_speed_mps=26.0,
            ahead_accel_mps2=0.125,
            stamp_s=12.3,
            step=123,
            own_position_m=1500.25,
            own_speed_mps=26.5,
            hold=True,
            hold_speed_mps=12.5,
            command_seq=2,
            on_road=True,
        ),
        "command": Command(
            vehicle_id=VEHICLE,
            kind=CommandKind.JOIN,
            platoon_id=3,
            target_vehicle_id=6,
            target_lane=1,
            catchup_speed_mps=30.0,
            catchup_timeout_s=45.0,
            seq=2,
            stamp_s=12.3,
            platoon_index=1,
        ),
        "status": PlatoonStatus(
            platoon_id=3,
            leader_id=5,
            member_ids=(5, 6, VEHICLE),
            lane=2,
            speed_mps=26.5,
            max_size=8,
            stamp_s=12.3,
        ),
        "world": WorldSnapshot(
            step=123,
            stamp_s=12.3,
            collisions=2,
            vehicle_id=np.array([5, 6, VEHICLE], dtype=np.int64),
            vehicle_class=np.array([1, 0, 1], dtype=np.int64),
            lane=np.array([2, 2, 2], dtype=np.int64),
            position_m=np.array([1540.0, 1520.5, 1500.25]),
            speed_mps=np.full(n, 26.5),
            accel_mps2=np.array([0.0, 0.125, -0.75]),
            length_m=np.array([4.5, 12.0, 4.5]),
            platoon_id=np.array([3, 0, 3], dtype=np.int64),
            role=np.array([1, 0, 2], dtype=np.int64),
            fuel_rate_lps=np.array([0.0021, 0.0055, 0.0019]),
            link_mode=np.array([0, 0, 1], dtype=np.int64),
        ),
        "empty_world": WorldSnapshot(step=123, stamp_s=12.3, collisions=0),
        "formation_step": FormationStep(
            step=123, stamp_s=12.3, vehicle_ids=(6, VEHICLE), command_seqs=(4, 2)
        ),
        "event": WorldEvent(
            step=123, stamp_s=12.3, kind=EventKind.COLLISION, vehicle_id=VEHICLE, detail="é → ok"
        ),
        "params": VehicleParams(
            vehicle_id=VEHICLE,
            mass_kg=1495.0,
            power_kw=151.0,
            time_gap_s=0.6,
            gain_per_s=0.5,
            stamp_s=12.3,
        ),
    }


def plan() -> list[tuple[str, Any, str, str, bool]]:
    """(key, channel, topic, expected key, raw) of every subscription the test makes; the
    publisher sends each key's expected value once per topic."""
    return [
        ("beacon", BEACONS, BEACONS.topic_for(VEHICLE), "beacon", False),
        ("sensing", SENSING, SENSING.topic_for(VEHICLE), "sensing", False),
        ("command", COMMAND, COMMAND.topic_for(VEHICLE), "command", False),
        ("status", STATUS, STATUS.topic, "status", False),
        ("world", WORLD_STATE, WORLD_STATE.topic, "world", False),
        ("empty_world", WORLD_STATE, EMPTY_WORLD_TOPIC, "empty_world", False),
        ("formation_step", FORMATION_STEP, FORMATION_STEP.topic, "formation_step", False),
        ("event", WORLD_EVENTS, WORLD_EVENTS.topic, "event", False),
        ("params", VEHICLE_PARAMS, VEHICLE_PARAMS.topic_for(VEHICLE), "params", False),
    ]


# --- the publisher process -------------------------------------------------------------------


def publisher_main() -> int:
    """Publish every message type until stdin closes (the test ends) or the lifetime is over."""
    import rclpy

    exp = expected()
    rclpy.init()
    node = rclpy.create_node("platoon_msgs_test_publisher")
    pubs = []
    for _, channel, topic, key, _ in plan():
        msg = channel.to_msg(exp[key])
        pubs.append((node.create_publisher(type(msg), topic, channel.profile()), msg))
    stop = threading.Event()

    def watch_stdin() -> None:
        sys.stdin.read()  # returns at EOF: the test closed the pipe or died
        stop.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    deadline = time.monotonic() + PUBLISHER_LIFETIME_S
    try:
        while not stop.is_set() and time.monotonic() < deadline:
            for pub, msg in pubs:
                pub.publish(msg)
            stop.wait(0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# --- the test --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def domain_id() -> int:
    """A ROS domain private to this pytest session (101..200; ./dev's own range is 1..100)."""
    return 101 + os.getpid() % 100


@pytest.fixture(scope="module")
def ros_env(domain_id: int) -> Iterator[dict[str, str]]:
    """Loopback-only discovery in this process and the child, in the private domain."""
    try:
        import platoon_msgs.msg  # noqa: F401
        import rclpy  # noqa: F401
    except ImportError as exc:
        if os.environ.get("PLATOON_ROOT"):  # set by ./dev: the ROS env must be there
            raise
        pytest.skip(f"ROS environment not available (run through ./dev test): {exc}")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        mp.setenv("ROS_DOMAIN_ID", str(domain_id))
        for var in _DISCOVERY_VARS:
            mp.delenv(var, raising=False)
        yield dict(os.environ)


@pytest.fixture(scope="module")
def publisher(ros_env: dict[str, str], tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    log = tmp_path_factory.mktemp("publisher") / "stderr.txt"
    with log.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--publish"],
            env=ros_env,
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=err,
        )
    proc.log = log  # type: ignore[attr-defined]
    try:
        yield proc
    finally:
        try:
            if proc.stdin:
                proc.stdin.close()  # the publisher's cue to exit cleanly
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=3)


def _stderr(proc: Any) -> str:
    text: str = proc.log.read_text(errors="replace")
    return text[-3000:]


def test_every_message_type_crosses_processes(
    ros_env: dict[str, str], domain_id: int, publisher: Any
) -> None:
    import rclpy
    from platoon_msgs.msg import PlatoonCommand, V2VBeacon, WorldEvent, WorldState
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    exp = expected()
    sent_types = {type(v).__name__ for v in exp.values()}
    assert len(sent_types) == len(decode.MSG_NAMES), sent_types  # one of each message type
    assert {c.message.name for _, c, *_ in plan()} == set(decode.MSG_NAMES)
    got: dict[str, Any] = {}

    def keep(key: str) -> Any:
        return lambda msg: got.setdefault(key, msg)

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        node = rclpy.create_node("platoon_msgs_test_receiver", context=ctx)
        subs = [(_msg_class(c), t, c.profile(), k, r) for k, c, t, _, r in plan()]
        subs += [
            # raw CDR as a recorder gets it; best effort accepts reliable publishers too
            (
                V2VBeacon,
                BEACONS.topic_for(VEHICLE),
                BEACONS.profile(lockstep=False),
                "beacon_raw",
                True,
            ),
            (WorldState, WORLD_STATE.topic, WORLD_STATE.profile(), "world_raw", True),
            (WorldState, EMPTY_WORLD_TOPIC, WORLD_STATE.profile(), "empty_world_raw", True),
            (
                _msg_class(VEHICLE_PARAMS),
                VEHICLE_PARAMS.topic_for(VEHICLE),
                VEHICLE_PARAMS.profile(),
                "params_raw",
                True,
            ),
        ]
        for msg_type, topic, profile, key, raw in subs:
            node.create_subscription(msg_type, topic, keep(key), profile, raw=raw)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        wanted = {s[3] for s in subs}
        deadline = time.monotonic() + RECEIVE_TIMEOUT_S
        while wanted - got.keys() and time.monotonic() < deadline:
            if publisher.poll() is not None:
                pytest.fail(f"publisher exited with {publisher.returncode}:\n{_stderr(publisher)}")
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)

    missing = sorted(wanted - got.keys())
    assert not missing, (
        f"not received within {RECEIVE_TIMEOUT_S} s: {missing}\n{_stderr(publisher)}"
    )

    # typed: every field, through the converters and directly
    for key, channel, _, want, _ in plan():
        if channel is WORLD_STATE:
            _assert_world(channel.from_msg(got[key]), exp[want])
        else:
            assert channel.from_msg(got[key]) == exp[want], key
    assert got["event"].detail == "é → ok" and got["event"].kind == WorldEvent.KIND_COLLISION
    b = got["beacon"]
    assert (b.header.frame_id, b.header.stamp.sec, b.header.stamp.nanosec) == (
        "road",
        12,
        300_000_000,
    )
    assert (b.vehicle_id, b.role, b.platoon_index, b.step) == (
        VEHICLE,
        V2VBeacon.ROLE_FOLLOWER,
        1,
        123,
    )
    assert got["command"].kind == PlatoonCommand.KIND_JOIN
    assert list(got["status"].member_ids) == [5, 6, VEHICLE]
    assert list(got["world"].position_m) == [1540.0, 1520.5, 1500.25]

    # raw: the bytes on the wire decode with rosbags, strictly (no junk, even when empty)
    raw_beacon = decode.deserialize(got["beacon_raw"], "platoon_msgs/msg/V2VBeacon")
    assert BEACONS.from_msg(raw_beacon) == exp["beacon"]
    assert BEACONS.decode(got["beacon_raw"]) == exp["beacon"]
    assert VEHICLE_PARAMS.decode(got["params_raw"]) == exp["params"]
    for key in ("world", "empty_world"):
        raw_world = decode.deserialize(got[f"{key}_raw"], "platoon_msgs/msg/WorldState")
        _assert_world(WORLD_STATE.from_msg(raw_world), exp[key])
    # the bytes on the wire are the ROS-free encoding's, up to padding
    assert decode.serialize(raw_beacon, BEACONS.type_name) == BEACONS.encode(exp["beacon"])


def _msg_class(channel: Any) -> Any:
    """The generated rclpy class of a channel's message."""
    import platoon_msgs.msg

    return getattr(platoon_msgs.msg, channel.message.name)


def _assert_world(a: WorldSnapshot, b: WorldSnapshot) -> None:
    assert (a.step, a.stamp_s, a.collisions) == (b.step, b.stamp_s, b.collisions)
    for name in (
        "vehicle_id",
        "vehicle_class",
        "lane",
        "position_m",
        "speed_mps",
        "accel_mps2",
        "length_m",
        "platoon_id",
        "role",
        "fuel_rate_lps",
    ):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)


if __name__ == "__main__":
    if sys.argv[1:] != ["--publish"]:
        sys.exit(f"usage: {sys.argv[0]} --publish")
    sys.exit(publisher_main())
