"""Replay (a process, to a subscriber in this process) and render (Rerun), on recordings made here.

The recordings are written with :class:`tools.runfile.RunWriter` from rosbags-serialized
messages (exact CDR), with the system's QoS in the channel metadata.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_helpers import ROOT, new_domain_id, process, python, require_ros, ros_env

from platoon_msgs_py import decode
from platoon_msgs_py.channels import BEACONS, CLOCK, STATUS, WORLD_EVENTS, WORLD_STATE, of_topic
from tools.runfile import RunWriter

BEACON_TOPIC = BEACONS.topic_for(1)

STEP_NS = 50_000_000
STEPS = 40  # 1.95 s of log time


def _ns(ns: int) -> Any:
    t = decode.typestore().types["builtin_interfaces/msg/Time"]
    return t(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(ns: int) -> Any:
    h = decode.typestore().types["std_msgs/msg/Header"]
    return h(stamp=_ns(ns), frame_id="road")


def _world(step: int, ns: int, vehicles: dict[str, np.ndarray[Any, Any]]) -> bytes:
    ws = decode.typestore().types["platoon_msgs/msg/WorldState"]
    msg = ws(header=_header(ns), signature=decode.unsigned(), step=step, collisions=0, **vehicles)
    return decode.serialize(msg, "platoon_msgs/msg/WorldState")


def _event(step: int, ns: int, kind: int, vehicle: int, detail: str) -> bytes:
    ev = decode.typestore().types["platoon_msgs/msg/WorldEvent"]
    msg = ev(header=_header(ns), step=step, kind=kind, vehicle_id=vehicle, detail=detail)
    return decode.serialize(msg, "platoon_msgs/msg/WorldEvent")


def _vehicles(n: int, offset: float) -> dict[str, np.ndarray[Any, Any]]:
    k = np.arange(n)
    return {
        "vehicle_id": (k + 1).astype(np.uint32),
        "vehicle_class": (k % 2).astype(np.uint8),
        "lane": (k % 2).astype(np.uint8),
        "position_m": 1000.0 - 25.0 * k + offset,
        "speed_mps": np.full(n, 25.0),
        "accel_mps2": np.zeros(n),
        "length_m": np.full(n, 4.5, dtype=np.float32),
        "platoon_id": np.where(k % 2 == 1, 1 + k // 6, 0).astype(np.uint32),
        "role": np.where(k % 2 == 1, np.where(k < 2, 1, 2), 0).astype(np.uint8),
        "fuel_rate_lps": np.full(n, 0.002),
        "link_mode": np.zeros(n, np.uint8),
    }


def _qos_yaml(topic: str) -> str:
    from nodes.recorder import offered_profile
    from platoon_msgs_py import qos

    profile = offered_profile(topic, lockstep=True)
    assert profile is not None
    return qos.offered_qos_yaml(profile)


def make_replay_run(run_dir: Path) -> dict[str, list[tuple[int, bytes]]]:
    """A small recording of several topics (and /clock); returns (log time, bytes) per topic."""
    store = decode.typestore()
    clock_t = store.types["rosgraph_msgs/msg/Clock"]
    beacon_t = store.types["platoon_msgs/msg/V2VBeacon"]
    status_t = store.types["platoon_msgs/msg/PlatoonStatus"]
    run_dir.mkdir(parents=True)
    written: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    plan = {
        CLOCK.topic: "rosgraph_msgs/msg/Clock",
        WORLD_STATE.topic: "platoon_msgs/msg/WorldState",
        BEACON_TOPIC: "platoon_msgs/msg/V2VBeacon",
        STATUS.topic: "platoon_msgs/msg/PlatoonStatus",
        WORLD_EVENTS.topic: "platoon_msgs/msg/WorldEvent",
    }
    with RunWriter(run_dir / "run.mcap") as w:
        ids = {t: w.add_channel(t, m, offered_qos_yaml=_qos_yaml(t)) for t, m in plan.items()}

        def put(topic: str, ns: int, data: bytes) -> None:
            w.write(ids[topic], ns, data)
            written[topic].append((ns, data))

        for step in range(STEPS):
            ns = step * STEP_NS
            put(
                CLOCK.topic,
                ns,
                decode.serialize(clock_t(clock=_ns(ns)), plan[CLOCK.topic]),
            )
            put(WORLD_STATE.topic, ns, _world(step, ns, _vehicles(1 + step % 5, step)))
            for v in range(3):
                beacon = beacon_t(
                    header=_header(ns),
                    signature=decode.unsigned(),
                    vehicle_id=v,
                    lane=0,
                    position_m=float(step),
                    speed_mps=20.0,
                    accel_mps2=0.0,
                    length_m=4.5,
                    platoon_id=1,
                    platoon_index=v,
                    role=2 if v else 1,
                    seq=step + 1,
                    step=step,
                    link_mode=0,
                    distrusted_id=0,
                )
                put(BEACON_TOPIC, ns, decode.serialize(beacon, plan[BEACON_TOPIC]))
            if step % 10 == 5:
                status = status_t(
                    header=_header(ns),
                    platoon_id=1,
                    leader_id=0,
                    member_ids=np.array([0, 1, 2], np.uint32),
                    lane=0,
                    speed_mps=20.0,
                    max_size=22,
                )
                put(
                    STATUS.topic,
                    ns,
                    decode.serialize(status, plan[STATUS.topic]),
                )
            if step == 20:
                put(WORLD_EVENTS.topic, ns, _event(step, ns, 1, 3, "took over"))
    return dict(written)


# --- replay ----------------------------------------------------------------------------------


@pytest.fixture
def subscriber() -> Iterator[Any]:
    """(env, subscribe(topics) -> received dict, spin(seconds)) in a private domain."""
    require_ros()
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor

    from nodes.recorder import _message_class  # the generated class of a type name
    from platoon_msgs_py import qos

    domain_id = new_domain_id()
    with ros_env(domain_id) as env:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain_id)
        node = rclpy.create_node("replay_test_subscriber", context=ctx)
        executor = EventsExecutor(context=ctx)
        executor.add_node(node)
        received: dict[str, list[tuple[float, bytes]]] = defaultdict(list)

        def subscribe(types: dict[str, str]) -> None:
            for topic, msgtype in types.items():

                def cb(data: bytes, topic: str = topic) -> None:
                    received[topic].append((time.monotonic(), data))

                node.create_subscription(
                    _message_class(msgtype), topic, cb, qos.Qos(10000).profile(), raw=True
                )

        try:
            yield env, subscribe, received, executor
        finally:
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)


def _replay(
    env: dict[str, str],
    executor: Any,
    received: dict[str, Any],
    run_dir: Path,
    log: Path,
    want: dict[str, int],
    *args: str,
) -> int:
    cmd = python("nodes.replay", str(run_dir), "--wait-for-subscribers", "1", *args)
    with process(cmd, env, log) as proc:
        deadline = time.monotonic() + 25.0
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            done = all(len(received[t]) >= n for t, n in want.items())
            if done and proc.popen.poll() is not None:
                break
        code = proc.popen.poll()
        assert code is not None, f"replay still running:\n{proc.stderr()}"
        assert code == 0, proc.stderr()
        return code


def _types(written: dict[str, Any]) -> dict[str, str]:
    channels = {t: of_topic(t) for t in written}
    return {t: c.type_name for t, c in channels.items() if c is not None}


def _as_sent(received: list[tuple[float, bytes]], sent: list[tuple[int, bytes]]) -> list[bytes]:
    """The received bytes, less the padding DDS adds to make a payload a multiple of 4 bytes
    (rosbags writes the message's exact length; what travels on the wire is padded)."""
    out = []
    for (_, got), (_, data) in zip(received, sent, strict=True):
        pad = len(got) - len(data)
        assert 0 <= pad < 4 and got[len(data) :] == b"\0" * pad, (got, data)
        out.append(got[: len(data)])
    return out


def _clock_ns(data: bytes) -> int:
    msg: Any = decode.deserialize(data, "rosgraph_msgs/msg/Clock")
    return int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)


@pytest.mark.ros
def test_replay_as_fast_as_possible_delivers_every_message_in_order(
    subscriber: Any, tmp_path: Path
) -> None:
    env, subscribe, received, executor = subscriber
    run_dir = tmp_path / "run"
    written = make_replay_run(run_dir)
    subscribe(_types(written))
    want = {t: len(m) for t, m in written.items()}
    _replay(env, executor, received, run_dir, tmp_path / "replay.log", want, "--rate", "0")
    assert {t: len(m) for t, m in received.items()} == want
    for topic, messages in written.items():
        assert _as_sent(received[topic], messages) == [d for _, d in messages], topic
    clocks = [_clock_ns(d) for _, d in received[CLOCK.topic]]  # the recorded /clock
    assert clocks == [ns for ns, _ in written[CLOCK.topic]]


@pytest.mark.ros
def test_replay_at_rate_two_takes_half_the_time_with_its_own_clock(
    subscriber: Any, tmp_path: Path
) -> None:
    env, subscribe, received, executor = subscriber
    run_dir = tmp_path / "run"
    written = make_replay_run(run_dir)
    replayed = {t: m for t, m in written.items() if t != CLOCK.topic}
    subscribe(_types(written))
    want = {t: len(m) for t, m in replayed.items()}
    log_times = sorted({ns for m in replayed.values() for ns, _ in m})
    want[CLOCK.topic] = len(log_times)
    _replay(
        env,
        executor,
        received,
        run_dir,
        tmp_path / "replay.log",
        want,
        "--rate",
        "2",
        "--exclude",
        CLOCK.topic,
    )
    for topic, messages in replayed.items():
        assert _as_sent(received[topic], messages) == [d for _, d in messages], topic
    clocks = [_clock_ns(d) for _, d in received[CLOCK.topic]]
    assert clocks == log_times  # one /clock per new log time, advancing
    arrivals = sorted(t for topic in replayed for t, _ in received[topic])
    span_s = (log_times[-1] - log_times[0]) / 1e9
    took_s = arrivals[-1] - arrivals[0]
    assert 0.3 * span_s <= took_s <= 0.9 * span_s, (took_s, span_s)


def test_replay_profile_is_the_offered_one_else_the_channel_table_s() -> None:
    pytest.importorskip("rclpy")
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from nodes.replay import replay_profile
    from platoon_msgs_py import qos
    from platoon_msgs_py.channels import VEHICLE_PARAMS

    offered = {"offered_qos_profiles": qos.offered_qos_yaml(qos.V2V)}
    got = replay_profile(BEACON_TOPIC, offered)
    assert (got.reliability, got.depth) == (ReliabilityPolicy.BEST_EFFORT, qos.V2V.depth)
    for topic, channel in ((BEACON_TOPIC, BEACONS), ("/vehicle_4/params", VEHICLE_PARAMS)):
        got = replay_profile(topic, {})  # no QoS in the recording: the table's (lockstep)
        assert got.reliability == ReliabilityPolicy.RELIABLE
        assert got.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert got.depth == channel.qos.depth
        assert got is not channel.profile()  # a copy: replay may deepen it
    got = replay_profile("/not/ours", {})
    assert (got.reliability, got.durability, got.depth) == (
        ReliabilityPolicy.RELIABLE,
        DurabilityPolicy.VOLATILE,
        10,
    )


def test_replay_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("rclpy")
    from nodes import replay

    cases = [
        [str(tmp_path / "missing")],
        [str(tmp_path), "--rate", "-1"],
        [str(tmp_path), "--bogus"],
    ]
    (tmp_path / "run.mcap").write_bytes(b"not an mcap file")
    cases.append([str(tmp_path)])
    run_dir = tmp_path / "ok"
    make_replay_run(run_dir)
    cases.append([str(run_dir), "--topics", "/nope"])
    for argv in cases:
        assert replay.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("platoon: error: ") and err.count("\n") == 1, (argv, err)


# --- render ----------------------------------------------------------------------------------


def make_render_run(run_dir: Path, steps: int = 600, vehicles: int = 30) -> None:
    """Mixed traffic on two lanes: CAV platoons (leader + followers) among grey non-CAVs."""
    run_dir.mkdir(parents=True)
    with RunWriter(run_dir / "run.mcap") as w:
        cw = w.add_channel(
            WORLD_STATE.topic,
            "platoon_msgs/msg/WorldState",
            offered_qos_yaml=_qos_yaml(WORLD_STATE.topic),
        )
        ce = w.add_channel(
            WORLD_EVENTS.topic,
            "platoon_msgs/msg/WorldEvent",
            offered_qos_yaml=_qos_yaml(WORLD_EVENTS.topic),
        )
        for step in range(steps):
            ns = step * 100_000_000
            w.write(cw, ns, _world(step, ns, _vehicles(vehicles, 2.5 * step)))
            if step in (100, 400):
                kind = 1 if step == 100 else 2
                w.write(ce, ns, _event(step, ns, kind, 5, "detail"))
            if step == 200:
                w.write(ce, ns, _event(step, ns, 3, 9, "entered"))  # not shown
    shutil.copy(ROOT / "scenarios" / "default.yaml", run_dir / "scenario.yaml")


def _rerun(*args: str) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).with_name("rerun")
    if not exe.exists():
        pytest.skip("rerun CLI not installed")
    env = dict(os.environ, CI="1")  # CI: the CLI's usage analytics stay off
    return subprocess.run([str(exe), *args], capture_output=True, text=True, env=env, timeout=60)


def test_render_writes_a_loadable_rrd(tmp_path: Path) -> None:
    from tools.render import render

    run_dir = tmp_path / "run"
    make_render_run(run_dir)
    started = time.perf_counter()
    out = render(run_dir)
    took = time.perf_counter() - started
    assert out == run_dir / "run.rrd" and out.is_file()
    assert out.stat().st_size > 100_000
    assert not list(run_dir.glob(".*partial"))
    assert took < 10.0
    verify = _rerun("rrd", "verify", str(out))
    assert verify.returncode == 0, verify.stderr
    printed = _rerun("rrd", "print", str(out))
    assert printed.returncode == 0, printed.stderr
    text = printed.stdout + printed.stderr
    # lane 0: vehicles 1, 3, 5, ... (non-CAVs); lane 1: 2 (platoon leader), 4, 6, ... (followers)
    for path in (
        "/road/vehicles",
        "/road/lanes",
        "/events",
        "/vehicles/2/speed_mps",
        "/vehicles/3/gap_m",
        "/vehicles/4/gap_m",
        "/vehicles/4/spacing_error_m",
        "/vehicles/1/fuel_rate_lps",
        "/vehicles/3/accel_mps2",
    ):
        assert f"{path} " in text, path
    for path in (
        "/vehicles/1/gap_m",
        "/vehicles/2/gap_m",  # first in their lanes
        "/vehicles/2/spacing_error_m",  # a leader
        "/vehicles/3/spacing_error_m",
    ):  # a non-CAV
        assert f"{path} " not in text, path


def test_render_and_replay_of_an_unfinished_recording_say_what_they_read(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tools.render import main, read_run
    from tools.runfile import RunReader

    run_dir = tmp_path / "run"
    make_render_run(run_dir, steps=3000, vehicles=20)
    full, _ = read_run(run_dir)
    data = (run_dir / "run.mcap").read_bytes()
    (run_dir / "run.mcap").write_bytes(data[: len(data) * 2 // 3])  # a recorder killed
    cut, events = read_run(run_dir)
    assert 0 < cut.step_ns.size < full.step_ns.size
    np.testing.assert_array_equal(cut.step_ns, full.step_ns[: cut.step_ns.size])
    assert [e.kind for e in events] == [1, 2]
    assert main([str(run_dir), "--out", str(tmp_path / "x.rrd")]) == 0
    assert (tmp_path / "x.rrd").stat().st_size > 10_000
    steps = cut.step_ns.size
    hint = rf"run.mcap ends mid-chunk \(recorder killed\?\): run `platoon repair {run_dir}` to"
    err = capsys.readouterr().err
    read = rf"render: read {steps} of an unknown number of steps"
    assert re.fullmatch(rf"{read}; {hint} finish it\n", err), err
    pytest.importorskip("rclpy")
    from nodes.replay import _check_usable

    _check_usable(RunReader(run_dir))  # what replay says before it starts
    read = rf"replay: read \d+ messages \({steps} steps\) of an unknown number"
    err = capsys.readouterr().err
    assert re.fullmatch(rf"{read}; {hint} finish it\n", err), err


def test_a_recording_with_nothing_in_it_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tools.render import main as render

    pytest.importorskip("rclpy")
    from nodes.replay import main as replay

    run_dir = tmp_path / "run"
    make_render_run(run_dir, steps=10, vehicles=2)
    data = (run_dir / "run.mcap").read_bytes()
    header_end = 8 + 9 + int.from_bytes(data[9:17], "little")  # magic, then the header record
    for size, ending in ((header_end, "ends after its header"), (0, "is empty")):
        (run_dir / "run.mcap").write_bytes(data[:size])  # a recorder killed before its 1st step
        for main, what in (
            (render, "nothing to render: no /world/state"),
            (replay, "nothing to replay: no messages"),
        ):
            assert main([str(run_dir)]) == 2
            err = capsys.readouterr().err
            assert err == f"platoon: error: {run_dir}/run.mcap: {what} (run.mcap {ending})\n"


def _blueprint_components(rrd: Path) -> dict[str, dict[str, Any]]:
    """The default blueprint stored in an .rrd, read back: entity path -> component -> its
    instances (a pyarrow array, from the last row logged)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(rrd)
    (blueprint,) = reader.blueprints()
    found: dict[str, dict[str, Any]] = defaultdict(dict)
    for chunk in reader.stream(store=blueprint).to_chunks():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:  # Archetype:field columns (not row ids or timelines)
                found[chunk.entity_path][name] = batch.column(name)[-1].values
    return found


def _boundaries(time_ranges: Any) -> list[tuple[str, str]]:
    """(start, end) kinds of TimeRange structs: Infinite, Absolute or CursorRelative (read from
    the union arrays: pyarrow's union scalars lose the type code)."""

    def kinds(union: Any) -> list[str]:
        names = {code: union.type.field(i).name for i, code in enumerate(union.type.type_codes)}
        return [names[code] for code in union.type_codes.to_pylist()]

    starts, ends = kinds(time_ranges.field("start")), kinds(time_ranges.field("end"))
    return list(zip(starts, ends, strict=True))


def test_render_blueprint_shows_the_whole_run_in_every_time_series(tmp_path: Path) -> None:
    from tools.render import SERIES, TIMELINE, render

    run_dir = tmp_path / "run"
    make_render_run(run_dir, steps=1000, vehicles=6)  # 100 s: longer than the viewer's +-30 s
    found = _blueprint_components(render(run_dir))
    plots = [
        path
        for path, components in found.items()
        if "ViewBlueprint:class_identifier" in components
        and components["ViewBlueprint:class_identifier"].to_pylist() == ["TimeSeries"]
    ]
    assert len(plots) == len(SERIES)
    whole = [("Infinite", "Infinite")]
    for plot in plots:
        # unset, the viewer shows 30 s either side of the cursor, which opens at the end
        assert f"{plot}/TimeAxis" in found, "no x-axis range in the blueprint"
        axis = found[f"{plot}/TimeAxis"]["TimeAxis:view_range"]  # what the x axis spans
        assert _boundaries(axis) == whole
        visible = found[f"{plot}/VisibleTimeRanges"]["VisibleTimeRanges:ranges"]  # what it queries
        assert visible.field("timeline").to_pylist() == [TIMELINE]
        assert _boundaries(visible.field("range")) == whole
    assert found["/time_panel"]["TimePanelBlueprint:timeline"].to_pylist() == [TIMELINE]


def test_gap_and_spacing_error() -> None:
    from tools.render import Frames, ahead, spacing_error

    # one step, lane 0: vehicles at 100 (4.5 m) and 80; lane 1: one vehicle at 90
    def a(*v: float) -> np.ndarray[Any, Any]:
        return np.asarray(v)

    frames = Frames(
        step_ns=np.array([0]),
        counts=np.array([3]),
        step_of_row=np.array([0, 0, 0]),
        vehicle_id=np.array([1, 2, 3]),
        vehicle_class=np.array([1, 1, 0]),
        lane=np.array([0, 1, 0]),
        position_m=a(80.0, 90.0, 100.0),
        speed_mps=a(20, 20, 20),
        accel_mps2=a(0, 0, 0),
        length_m=a(4.5, 4.5, 4.5),
        platoon_id=np.array([1, 0, 0]),
        role=np.array([2, 0, 0]),
        fuel_rate_lps=a(0, 0, 0),
    )
    gap, spacing = ahead(frames)
    assert gap[0] == pytest.approx(15.5) and spacing[0] == pytest.approx(20.0)
    assert np.isnan(gap[1]) and np.isnan(gap[2])
    error = spacing_error(frames, spacing, s_j=5.5, h_des=0.6)
    assert error[0] == pytest.approx(20.0 - 5.5 - 0.6 * 20.0)  # the follower
    assert np.isnan(error[1]) and np.isnan(error[2])  # no platoon role, a non-CAV


def test_controller_params_come_from_the_run_scenario(tmp_path: Path) -> None:
    from platoon.model.params import Controller, Road
    from tools.render import controller_params

    assert controller_params(tmp_path) == (None, None)  # render then takes the defaults
    assert Controller().time_gap_s == 0.6
    text = (ROOT / "scenarios" / "default.yaml").read_text()
    (tmp_path / "scenario.yaml").write_text(text.replace("time_gap_s: 0.6", "time_gap_s: 0.9"))
    config, length = controller_params(tmp_path)
    assert config is not None and length == 2000.0
    assert config.model.controller.time_gap_s == 0.9
    assert config.model.road.jam_spacing_m == pytest.approx(Road().jam_spacing_m)
