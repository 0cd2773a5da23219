"""The recorder as a process: a clean stop (SIGINT) and a SIGKILL followed by ``repair``.

The test process publishes (rclpy, a private context, the recorder's private domain, loopback
only) a few hundred messages of every platoon_msgs type and /clock on the system's topic names,
with the system's QoS; ``/vehicle_3/sensing`` only appears after the recorder has started, and
the latched ``/vehicle_7/params`` is published once, before the recorder can know the topic. The
recording is then read back with mcap + mcap_ros2 and with rosbags' AnyReader, message by
message against what was sent.
"""

from __future__ import annotations

import signal
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from mcap.records import Channel, Message
from ros_helpers import assert_same, new_domain_id, process, python, require_ros, ros_env

from platoon_msgs_py import qos, topics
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
    of_topic,
)
from tools.runfile import RunReader, iter_unfinished, repair

pytestmark = pytest.mark.ros

READY = "recorder: ready"
ROUNDS = 300
LATE_FROM = 100  # /vehicle_3/sensing is created at this round
MATCH_TIMEOUT_S = 10.0
PARAMS_TOPIC = VEHICLE_PARAMS.topic_for(7)
BEACON_TOPIC = BEACONS.topic_for(7)


@pytest.fixture
def domain() -> Iterator[tuple[int, dict[str, str]]]:
    require_ros()
    domain_id = new_domain_id()
    with ros_env(domain_id) as env:
        yield domain_id, env


@pytest.fixture
def ros_node(domain: tuple[int, dict[str, str]]) -> Iterator[Any]:
    """An rclpy node in a private context (this test's domain)."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain[0])
    node = rclpy.create_node("recorder_test_publisher", context=ctx)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _wait(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out ({timeout_s} s) waiting for {what}")
        time.sleep(0.02)


def _wait_matched(pubs: list[Any], timeout_s: float = MATCH_TIMEOUT_S) -> None:
    _wait(lambda: all(p.get_subscription_count() >= 1 for p in pubs), timeout_s, "the recorder")


def _streamed_counts(path: Path) -> Counter[str]:
    """Messages per topic readable from a (possibly unfinished) file."""
    channels: dict[int, str] = {}
    counts: Counter[str] = Counter()
    if not path.exists():
        return counts
    for record in iter_unfinished(path):
        if isinstance(record, Channel):
            channels[record.id] = record.topic
        elif isinstance(record, Message):
            counts[channels[record.channel_id]] += 1
    return counts


class Traffic:
    """Publishers of every type on the real topics, and every message they sent, per topic."""

    def __init__(self, node: Any) -> None:
        from builtin_interfaces.msg import Time
        from platoon_msgs.msg import (
            FormationStep,
            PlatoonCommand,
            PlatoonStatus,
            Sensing,
            V2VBeacon,
            VehicleParams,
            WorldEvent,
            WorldState,
        )
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Header

        self.node = node
        self.Time, self.Header = Time, Header
        self.types = {
            CLOCK.topic: (Clock, CLOCK.profile()),
            BEACON_TOPIC: (V2VBeacon, BEACONS.profile()),
            SENSING.topic_for(7): (Sensing, SENSING.profile()),
            COMMAND.topic_for(7): (PlatoonCommand, COMMAND.profile()),
            STATUS.topic: (PlatoonStatus, STATUS.profile()),
            WORLD_STATE.topic: (WorldState, WORLD_STATE.profile()),
            FORMATION_STEP.topic: (FormationStep, FORMATION_STEP.profile()),
            WORLD_EVENTS.topic: (WorldEvent, WORLD_EVENTS.profile()),
            PARAMS_TOPIC: (VehicleParams, VEHICLE_PARAMS.profile()),
        }
        self.pubs = {t: node.create_publisher(c, t, p) for t, (c, p) in self.types.items()}
        self.sent: dict[str, list[Any]] = defaultdict(list)
        # Latched (depth 1): published once, before the recorder can have found the topic (it
        # looks for per-vehicle topics every 0.5 s), so only transient local gets it recorded.
        self.publish(PARAMS_TOPIC, 0)

    def add_late_topic(self) -> Any:
        from platoon_msgs.msg import Sensing

        topic = SENSING.topic_for(3)
        self.types[topic] = (Sensing, SENSING.profile())
        self.pubs[topic] = self.node.create_publisher(Sensing, topic, SENSING.profile())
        return self.pubs[topic]

    def header(self, i: int) -> Any:
        sec, nanosec = divmod(i * 100_000_000, 1_000_000_000)
        return self.Header(stamp=self.Time(sec=sec, nanosec=nanosec), frame_id="road")

    def message(self, topic: str, i: int) -> Any:
        cls, _ = self.types[topic]
        h = self.header(i)
        n = i % 4  # 0 .. 3 vehicles: empty sequences too
        if topic == CLOCK.topic:
            return cls(clock=h.stamp)
        if topic == BEACON_TOPIC:
            return cls(
                header=h,
                vehicle_id=7,
                lane=1,
                position_m=10.0 + i,
                speed_mps=25.5,
                accel_mps2=-0.25,
                length_m=4.5,
                platoon_id=2,
                platoon_index=1,
                role=2,
                seq=i + 1,
                step=i,
            )
        if topic.endswith("/sensing"):
            return cls(
                header=h,
                vehicle_id=topics.vehicle_id_of_topic(topic),
                valid=i % 2 == 0,
                ahead_id=6,
                gap_m=12.5 + i,
                spacing_m=17.0 + i,
                ahead_speed_mps=26.0,
                ahead_accel_mps2=0.125,
                step=i,
                own_position_m=100.0 + i,
                own_speed_mps=25.0,
                hold=i % 7 == 0,
                hold_speed_mps=0.0,
                command_seq=i // 10,
                on_road=True,
            )
        if topic.endswith("/command"):
            return cls(
                header=h,
                vehicle_id=7,
                kind=1 + i % 5,
                platoon_id=2,
                target_vehicle_id=6,
                target_lane=1,
                catchup_speed_mps=29.5,
                catchup_timeout_s=6.5,
                seq=i + 1,
                platoon_index=i % 3,
            )
        if topic == STATUS.topic:
            return cls(
                header=h,
                platoon_id=2,
                leader_id=5,
                member_ids=[5, 6, 7][:n],
                lane=1,
                speed_mps=25.0 + i / 8,
                max_size=22,
            )
        if topic == WORLD_STATE.topic:
            return cls(
                header=h,
                step=i,
                collisions=i // 100,
                vehicle_id=list(range(1, n + 1)),
                vehicle_class=[k % 2 for k in range(n)],
                lane=[k % 3 for k in range(n)],
                position_m=[1000.0 - 20.0 * k + i for k in range(n)],
                speed_mps=[25.0 + k for k in range(n)],
                accel_mps2=[0.5] * n,
                length_m=[4.5] * n,
                platoon_id=[k // 2 for k in range(n)],
                role=[k % 4 for k in range(n)],
                fuel_rate_lps=[0.002 + k / 1000 for k in range(n)],
            )
        if topic == FORMATION_STEP.topic:
            return cls(header=h, step=i, vehicle_ids=list(range(n)), command_seqs=[i] * n)
        if topic == WORLD_EVENTS.topic:
            return cls(header=h, step=i, kind=1 + i % 4, vehicle_id=i % 9, detail=f"é → {i}")
        if topic == PARAMS_TOPIC:
            return cls(
                header=h,
                vehicle_id=7,
                mass_kg=1495.0 + i,
                power_kw=151.0,
                time_gap_s=0.6,
                gain_per_s=0.5,
            )
        raise AssertionError(topic)

    def publish(self, topic: str, i: int) -> None:
        msg = self.message(topic, i)
        self.pubs[topic].publish(msg)
        self.sent[topic].append(msg)

    def publish_round(self, i: int) -> None:
        # /clock first, as the world node does; every other topic then carries the same step
        for topic in self.pubs:
            if topic != PARAMS_TOPIC:
                self.publish(topic, i)


def _type_of(topic: str) -> str:
    known = of_topic(topic)
    assert known is not None
    return known.type_name


def test_recorder_records_everything_and_stops_cleanly(
    domain: tuple[int, dict[str, str]], ros_node: Any, tmp_path: Path
) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import ConnectionExtRosbag2

    _, env = domain
    run_dir = tmp_path / "run"
    mcap_path = run_dir / "run.mcap"
    with process(
        python("nodes.recorder", "--out", str(run_dir)), env, tmp_path / "rec.log"
    ) as rec:
        rec.wait_line(READY, 20.0)
        traffic = Traffic(ros_node)
        _wait_matched(list(traffic.pubs.values()))
        late = None
        for i in range(ROUNDS):
            if i == LATE_FROM:
                late = traffic.add_late_topic()
                _wait_matched([late])
            traffic.publish_round(i)
            time.sleep(0.001)
        assert late is not None
        expected = {t: len(m) for t, m in traffic.sent.items()}
        _wait(lambda: _streamed_counts(mcap_path) == expected, 10.0, "the recorder to write all")
        assert rec.stop(signal.SIGINT) == 0, rec.stderr()
    assert any(line.startswith("recorder: ") and "messages" in line for line in rec.stdout)

    # mcap + mcap_ros2: the schemas alone decode every message, equal to what was sent
    got: dict[str, list[Any]] = defaultdict(list)
    log_times: list[int] = []
    with mcap_path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.chunk_indexes, "not indexed"
        for known in summary.schemas.values():
            assert known.encoding == "ros2msg" and "/msg/" in known.name
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
            offered = yaml.safe_load(channel.metadata["offered_qos_profiles"])
            assert isinstance(offered, list) and offered and "reliability" in offered[0]
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            log_time_order=False
        ):
            known = of_topic(channel.topic)
            assert schema is not None and known is not None and schema.name == known.type_name
            got[channel.topic].append(decoded)
            log_times.append(message.log_time)
            if channel.topic == CLOCK.topic:
                stamp = decoded.clock
                assert message.log_time == stamp.sec * 1_000_000_000 + stamp.nanosec
            assert message.publish_time == message.log_time
    assert log_times == sorted(log_times), "log times go back"
    assert log_times[-1] == (ROUNDS - 1) * 100_000_000
    assert {t: len(m) for t, m in got.items()} == expected
    for topic, sent in traffic.sent.items():
        for k, (a, b) in enumerate(zip(sent, got[topic], strict=True)):
            assert_same(a, b, f"{topic}[{k}]")

    # rosbags on the directory (metadata.yaml + run.mcap), types from the file's own schemas
    with AnyReader([run_dir]) as bag:
        by_topic: dict[str, list[Any]] = defaultdict(list)
        for conn, _, raw in bag.messages():
            by_topic[conn.topic].append(bag.deserialize(raw, conn.msgtype))
        assert bag.message_count == sum(expected.values())
        for conn in bag.connections:
            assert isinstance(conn.ext, ConnectionExtRosbag2), conn.topic
            assert conn.ext.offered_qos_profiles, conn.topic
    for topic, sent in traffic.sent.items():
        for k, (a, b) in enumerate(zip(sent, by_topic[topic], strict=True)):
            assert_same(a, b, f"{topic}[{k}]")

    # metadata.yaml: counts, QoS per topic
    meta = yaml.safe_load((run_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["run.mcap"]
    assert meta["message_count"] == sum(expected.values())
    assert meta["starting_time"]["nanoseconds_since_epoch"] == 0
    assert meta["duration"]["nanoseconds"] == (ROUNDS - 1) * 100_000_000
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    }
    assert counts == expected
    qos_of = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
        for t in meta["topics_with_message_count"]
    }
    assert qos_of[STATUS.topic]["durability"] == "transient_local"
    assert qos_of[PARAMS_TOPIC]["durability"] == "transient_local"
    assert qos_of[PARAMS_TOPIC]["depth"] == 1
    assert {q["reliability"] for q in qos_of.values()} == {"reliable"}
    assert qos_of[BEACON_TOPIC]["depth"] == qos.BEACON_LOCKSTEP.depth
    for topic, item in qos_of.items():  # as the channel table has it
        known = of_topic(topic)
        assert known is not None and item == qos.offered_qos_dict(known.qos), topic


def test_sigkill_in_lockstep_loses_at_most_the_step_in_flight_and_repair_mends_it(
    domain: tuple[int, dict[str, str]], ros_node: Any, tmp_path: Path
) -> None:
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader
    from rosbags.highlevel import AnyReader

    from platoon_msgs_py import decode

    _, env = domain
    run_dir = tmp_path / "run"
    mcap_path = run_dir / "run.mcap"
    # The wall-clock flush is off (an hour): only the per-step flush can save anything.
    recorder = python("nodes.recorder", "--out", str(run_dir), "--flush-s", "3600")
    last = 150  # the step in flight when the recorder is killed
    with process(recorder, env, tmp_path / "rec.log") as rec:
        rec.wait_line(READY, 20.0)
        traffic = Traffic(ros_node)
        pubs = [traffic.pubs[t] for t in (CLOCK.topic, WORLD_STATE.topic, BEACON_TOPIC)]
        _wait_matched(pubs)
        # As a lockstep world paces it: a step's clock and state, then its nodes' answers (a
        # beacon), the next step once they are in; after step last - 1, the world waits for
        # the answers (0.3 s), starts step `last`, and the recorder is killed.
        for i in range(last):
            for topic in (CLOCK.topic, WORLD_STATE.topic, BEACON_TOPIC):
                traffic.publish(topic, i)
            time.sleep(0.01)
        time.sleep(0.3)
        traffic.publish(CLOCK.topic, last)
        traffic.publish(WORLD_STATE.topic, last)
        assert rec.stop(signal.SIGKILL) == -signal.SIGKILL

    # No footer: a streaming reader (mcap's own) reads up to where the file breaks off.
    steps: dict[str, list[int]] = defaultdict(list)
    channels: dict[int, Channel] = {}
    try:
        with mcap_path.open("rb") as f:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    topic = channels[record.channel_id].topic
                    if topic in (WORLD_STATE.topic, BEACON_TOPIC):
                        msg: Any = decode.deserialize(record.data, _type_of(topic))
                        steps[topic].append(int(msg.step))
    except Exception:  # the cut: EndOfFile, a short chunk, ...
        pass
    # Every state before the one in flight, and every answer before the last step's.
    assert steps[WORLD_STATE.topic][:last] == list(range(last)), steps[WORLD_STATE.topic][-3:]
    assert steps[BEACON_TOPIC][: last - 1] == list(range(last - 1)), steps[BEACON_TOPIC][-3:]
    assert not RunReader(run_dir).finished  # no footer, no summary
    assert not (run_dir / "metadata.yaml").exists()

    streamed = sum(_streamed_counts(mcap_path).values())
    kept = repair(run_dir)
    assert kept == streamed >= 3 * last - 1
    with AnyReader([run_dir]) as bag:
        assert bag.message_count == kept
        decoded: list[Any] = [
            bag.deserialize(raw, conn.msgtype)
            for conn, _, raw in bag.messages()
            if conn.topic == WORLD_STATE.topic
        ]
    assert [int(m.step) for m in decoded] == steps[WORLD_STATE.topic]
    with mcap_path.open("rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == kept
    assert repair(run_dir) == kept  # a finished file: left alone, metadata rewritten


def test_repair_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tools.runfile import RunWriter, main

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    writer = RunWriter(run_dir / "run.mcap")
    cid = writer.add_channel(CLOCK.topic, CLOCK.type_name, offered_qos_yaml="[]", type_hash="")
    for k in range(10):
        writer.write(cid, k, bytes(12))
    writer.flush()  # a chunk on disk, then the "recorder" dies: no footer, no metadata.yaml
    writer.abort()
    assert main([str(run_dir)]) == 0
    assert "10 messages" in capsys.readouterr().out
    assert (run_dir / "metadata.yaml").is_file()
    for bad in ([], [str(tmp_path / "missing")], [str(tmp_path)]):
        assert main(bad) == 2
        err = capsys.readouterr().err
        assert err.startswith("platoon: error: ") and err.count("\n") == 1, err
