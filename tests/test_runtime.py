"""The distributed runtime end to end: nodes in processes over DDS (on loopback), recorded."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from runtime_helpers import canonical, messages, platoon, run_dir_of

from platoon.engine import SimConfig, Simulation
from platoon.metrics import moe
from platoon.scenario import load
from platoon.types import EventKind

pytestmark = pytest.mark.ros

SHORT = "scenarios/short.yaml"


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs")
    proc = platoon(["run", SHORT, "--out", str(out), "--no-render"])
    return run_dir_of(proc.stdout)


def embedded(config: SimConfig) -> Simulation:
    sim = Simulation(replace(config, record_trajectories=True))
    sim.run()
    return sim


def test_lockstep_run_equals_embedded_run(lockstep_run: Path) -> None:
    config = load(lockstep_run / "scenario.yaml")
    reference = embedded(config).result()
    traj = reference.trajectories
    worst, steps = 0.0, 0
    for _, _, msg, _ in messages(lockstep_run, "/world/state"):
        rows = traj[np.isclose(traj["time_s"], msg.step * config.model.step_s, atol=1e-9, rtol=0)]
        assert list(msg.vehicle_id) == rows["vehicle_id"].tolist(), msg.step
        worst = max(
            worst,
            float(np.max(np.abs(np.asarray(msg.position_m) - rows["position_m"]), initial=0)),
        )
        steps += 1
    # every step of the embedded run (which ends once everyone has left), no more, no less
    assert steps == reference.steps > 400
    assert reference.on_road_at_end == 0 or steps == config.steps
    assert worst < 1e-6
    summary = json.loads((lockstep_run / "summary.json").read_text())
    assert summary["collisions"] == 0 and summary["takeovers"] == []
    expected = moe(reference.trips)
    for group in ("all", "cav", "non_cav"):
        for key, value in expected[group].items():
            assert summary["moe"][group][key] == pytest.approx(value, rel=1e-12, abs=1e-12), (
                group,
                key,
            )


def test_embedded_recording_has_the_same_world_states_byte_for_byte(
    lockstep_run: Path, tmp_path: Path
) -> None:
    embedded_run = run_dir_of(
        platoon(["run", SHORT, "--mode", "embedded", "--out", str(tmp_path), "--no-render"]).stdout
    )
    distributed = [raw for _, _, _, raw in messages(lockstep_run, "/world/state")]
    local = [raw for _, _, _, raw in messages(embedded_run, "/world/state")]
    assert len(local) > 400
    assert local == distributed


def test_a_run_under_the_discovery_server_records_what_simple_discovery_records(
    lockstep_run: Path, tmp_path: Path
) -> None:
    """`--discovery-server`, what a run beyond 28 processes gets (the server, a participant
    profile with more port tries, UDP alone: tools/discovery.py), changes how the nodes find
    each other, not what they say: the recording equals the simple-discovery run's. And the
    world saw everyone up, as it does without the server, rather than waiting out its bound."""
    run_dir = run_dir_of(
        platoon(["run", SHORT, "--out", str(tmp_path), "--no-render", "--discovery-server"]).stdout
    )
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["discovery"] == "server"
    assert summary["fleet_up_s"] is not None and summary["fleet_up_s"] < 60, summary["fleet_up_s"]
    assert "<mutation_tries>" in (run_dir / "logs" / "fastdds_profile.xml").read_text()
    got = sorted((topic, raw) for topic, _, _, raw in messages(run_dir))
    want = sorted((topic, raw) for topic, _, _, raw in messages(lockstep_run))
    assert len(want) > 3_000
    assert got == want


def test_recording_opens_everywhere_and_every_message_decodes(lockstep_run: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts: Counter[str] = Counter()
    with (lockstep_run / "run.mcap").open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            counts[channel.topic] += 1
        summary = reader.get_summary()
        assert summary is not None
        for channel in summary.channels.values():
            assert "offered_qos_profiles" in channel.metadata
    rosbags_counts = Counter(topic for topic, *_ in messages(lockstep_run))
    assert rosbags_counts == counts
    for topic in (
        "/clock",
        "/world/state",
        "/vehicle_1/beacon",
        "/platoon/formation_step",
        "/platoon/status",
        "/vehicle_1/sensing",
        "/vehicle_1/command",
    ):
        assert counts[topic] > 0, topic


def test_two_lockstep_runs_record_the_same_content(lockstep_run: Path, tmp_path: Path) -> None:
    again = run_dir_of(platoon(["run", SHORT, "--out", str(tmp_path), "--no-render"]).stdout)

    def content(run: Path) -> list[tuple[str, bytes]]:
        # Messages of one step may arrive in any order from different publishers: compare
        # the sorted multiset of (topic, bytes).
        return sorted((topic, raw) for topic, _, _, raw in messages(run))

    first, second = content(lockstep_run), content(again)
    assert len(first) > 5_000
    assert first == second


def test_killed_cav_is_taken_over_and_the_run_finishes(tmp_path: Path) -> None:
    import subprocess
    import sys
    import time

    from runtime_helpers import ROOT, ros_env

    from platoon.engine import planned_cav_ids

    target = planned_cav_ids(load(SHORT))[1]  # the second CAV: it enters a few seconds in

    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tools.cli",
            "run",
            SHORT,
            "--out",
            str(tmp_path),
            "--no-render",
            "--timeout-s",
            "3",
        ],
        cwd=ROOT,
        env=ros_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        victim = None
        deadline = time.monotonic() + 60
        while victim is None and time.monotonic() < deadline:
            time.sleep(0.5)
            partial = next(tmp_path.glob(".*.partial"), None)
            if partial is None:
                continue
            events = list(partial.glob("logs/world.log"))
            if events and (partial / "logs" / f"cav_{target}.log").exists():
                ps = subprocess.run(
                    [
                        "pgrep",
                        "-f",
                        f"tools.cli cav --scenario {partial}/scenario.yaml --id {target} ",
                    ],
                    capture_output=True,
                    text=True,
                )
                pids = [int(p) for p in ps.stdout.split()]
                if pids:
                    time.sleep(4.0)  # let the vehicle enter and drive a while
                    subprocess.run(["kill", "-9", *map(str, pids)], check=False)
                    victim = target
        assert victim is not None, f"vehicle {target}'s process never showed up"
        out, err = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 0, err
    run_dir = run_dir_of(out)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["collisions"] == 0
    assert summary["takeovers"] == [target]
    events = [(m.kind, m.vehicle_id) for _, _, m, _ in messages(run_dir, "/world/events")]
    assert (EventKind.TAKEOVER, target) in events


@pytest.mark.slow  # test_runtime_v2x runs hil.yaml in real time with delay and loss by default
def test_hardware_in_the_loop_real_time_with_delayed_v2v_is_safe(tmp_path: Path) -> None:
    """CAV nodes in their own processes on wall-clock timers, every V2V beacon they receive
    delayed by 100 ms, a platoon formed, and the front vehicle brakes to a stop at its limit."""
    proc = platoon(
        [
            "run",
            "scenarios/hil.yaml",
            "--mode",
            "realtime",
            "--v2v-delay-s",
            "0.1",
            "--out",
            str(tmp_path),
            "--no-render",
        ]
    )
    run_dir = run_dir_of(proc.stdout)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["mode"] == "realtime"
    assert summary["collisions"] == 0
    assert summary["min_gap_m"] > 0.0
    assert summary["takeovers"] == []
    assert summary["real_time_factor"] == pytest.approx(1.0, abs=0.05)
    roles = Counter()
    for _, _, msg, _ in messages(run_dir, "/world/state"):
        roles.update(int(r) for r in msg.role)
    assert roles[2] > 0  # followers: the platoon formed


@pytest.mark.parametrize(
    "discovery",
    [[], pytest.param(["--discovery-server"], marks=pytest.mark.slow)],  # strace: +80 s
    ids=["simple", "server"],
)
def test_no_datagram_leaves_loopback(tmp_path: Path, discovery: list[str]) -> None:
    """strace every process of a run: every address anything is sent to is on loopback, with
    Fast DDS's simple discovery and with its discovery server (`tools.discovery`), through
    which the recorder still finds every vehicle's topics."""
    import re
    import shutil
    import subprocess
    import sys

    from runtime_helpers import ROOT, ros_env

    if shutil.which("strace") is None:
        pytest.skip("strace is not installed")
    import yaml

    doc = yaml.safe_load(Path(ROOT, SHORT).read_text())
    doc.pop("incidents")  # 15 s of the short run (its slowdown comes later)
    doc["duration_s"] = 15
    scenario = tmp_path / "short15.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    trace = tmp_path / "trace"
    proc = subprocess.run(
        [
            "strace",
            "-f",
            "-qq",
            "-e",
            "trace=sendto,sendmsg,sendmmsg,connect",
            "-o",
            str(trace),
            sys.executable,
            "-m",
            "tools.cli",
            "run",
            str(scenario),
            "--out",
            str(tmp_path / "runs"),
            "--no-render",
            *discovery,
        ],
        cwd=ROOT,
        env=ros_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = trace.read_text()
    v4 = re.findall(r'inet_addr\("([0-9.]+)"\)', text)
    v6 = re.findall(r'inet_pton\(AF_INET6, "([0-9a-f:.]+)"', text)
    assert v4, "no IPv4 traffic seen at all: the trace is not what this test thinks"
    outside = {a for a in v4 if not a.startswith("127.")} | {a for a in v6 if a != "::1"}
    assert not outside, f"traffic to {sorted(outside)}"
    from mcap.reader import make_reader

    (recording,) = (tmp_path / "runs").glob("*/run.mcap")
    with recording.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    counts: dict[str, int] = {}
    topics: dict[str, int] = {}
    for channel_id, n in summary.statistics.channel_message_counts.items():
        kind = summary.channels[channel_id].topic.rsplit("/", 1)[-1]
        counts[kind] = counts.get(kind, 0) + n
        topics[kind] = topics.get(kind, 0) + 1
    # every CAV's parameters, and its beacon and sensing at every step it drove
    assert topics["beacon"] == topics["sensing"] == topics["params"] >= 2, topics
    assert counts["beacon"] == counts["sensing"] > counts["state"] > 0, counts


def test_replayed_recording_drives_a_fresh_cav_node_to_the_same_outputs(
    lockstep_run: Path,
) -> None:
    """Hardware-in-the-loop replay: a recorded vehicle's inputs (its sensing and commands),
    replayed to a fresh CAV node, make it send exactly the beacons the vehicle recorded."""
    import subprocess
    import sys
    import time

    import rclpy
    from platoon_msgs.msg import V2VBeacon  # type: ignore[attr-defined]
    from rclpy.node import Node
    from runtime_helpers import ROOT, ros_env

    from platoon_msgs_py.channels import BEACONS

    commands = Counter(topic for topic, *_ in messages(lockstep_run, "/vehicle_"))
    vid = max(
        (int(t.split("_")[1].split("/")[0]) for t in commands if t.endswith("/command")),
        key=lambda v: commands[f"/vehicle_{v}/command"],
    )
    recorded = [
        raw for _, _, msg, raw in messages(lockstep_run, f"/vehicle_{vid}/beacon") if msg.seq > 0
    ]
    assert commands[f"/vehicle_{vid}/command"] >= 1 and len(recorded) > 100
    # Its inputs: sensing, commands, and the V2V of the vehicles it had ahead (it waits for
    # them in lockstep, and its channel decides which it received).
    ahead = {
        int(m.ahead_id)
        for _, _, m, _ in messages(lockstep_run, f"/vehicle_{vid}/sensing")
        if m.ahead_connected
    }
    ahead_beacons = [f"/vehicle_{a}/beacon" for a in sorted(ahead)]

    env = ros_env()
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    got: list[bytes] = []
    cav = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tools.cli",
            "cav",
            "--scenario",
            str(lockstep_run / "scenario.yaml"),
            "--id",
            str(vid),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        node = Node("replay_probe", context=context)
        node.create_subscription(
            V2VBeacon, BEACONS.topic_for(vid), got.append, BEACONS.profile(), raw=True
        )
        for topic in ahead_beacons:  # so that replay finds a subscriber on every topic
            node.create_subscription(V2VBeacon, topic, lambda _: None, BEACONS.profile(), raw=True)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        # Replay waits for its subscribers (the CAV); the CAV's first beacons must also find
        # this probe, so wait until the probe has matched the CAV's beacon publisher.
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not node.count_publishers(BEACONS.topic_for(vid)):
            executor.spin_once(timeout_sec=0.1)
        for _ in range(10):
            executor.spin_once(timeout_sec=0.1)
        replay = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tools.cli",
                "replay",
                str(lockstep_run),
                "--rate",
                "5",  # as fast as possible would outrun the beacons' keep-last history
                "--topics",
                f"/vehicle_{vid}/sensing",
                f"/vehicle_{vid}/command",
                *ahead_beacons,
                "--wait-for-subscribers",
                "1",
                "--wait-timeout-s",
                "30",
            ],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and (replay.poll() is None or len(got) < len(recorded)):
            executor.spin_once(timeout_sec=0.1)
        end = time.monotonic() + 1
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        assert replay.wait(timeout=10) == 0
    finally:
        cav.terminate()
        cav.wait(timeout=10)
        rclpy.shutdown(context=context)
    from platoon_msgs_py import decode

    beacon = "platoon_msgs/msg/V2VBeacon"
    replies = [canonical(b, beacon) for b in got if decode.deserialize(b, beacon).seq > 0]
    assert replies == recorded


# ---- multi-lane corridors -----------------------------------------------------------------------


def tiny_corridor(directory: Path) -> Path:
    """corridor_small.yaml cut down to 2 km (4 links, the on-ramp on link 1, the off-ramp at the
    end of link 2) and 30 s of demand: lanes, a ramp merge, an exit, lane changes and per-link
    platoons on two lanes, in about 30 s of wall time distributed."""
    import yaml

    doc = yaml.safe_load(Path("scenarios/corridor_small.yaml").read_text())
    doc["name"] = "corridor_tiny"
    doc["duration_s"] = 100
    doc["demand"]["until_s"] = 30
    doc["corridor"]["links"] = 4
    doc["corridor"]["off_ramps"] = [{"name": "off2", "link": 2}]
    for od in doc["demand"]["od"]:
        od["to"] = "off2" if od["to"] == "off3" else od["to"]
    path = directory / "corridor_tiny.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def corridor_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(lockstep, embedded) runs of the tiny corridor; 14 CAVs in two CAV processes."""
    out = tmp_path_factory.mktemp("corridor")
    scenario = str(tiny_corridor(out))
    args = ["run", scenario, "--out", str(out), "--no-render"]
    lockstep = run_dir_of(platoon([*args, "--cavs-per-process", "7"]).stdout)
    local = run_dir_of(platoon([*args, "--mode", "embedded"]).stdout)
    return lockstep, local


def test_corridor_lockstep_run_equals_embedded_run(corridor_runs: tuple[Path, Path]) -> None:
    """Every /world/state of the distributed corridor run (world, coordinator and CAV nodes in
    processes) equals the embedded engine's, field by field, and so do the measures."""
    lockstep, local = corridor_runs
    fields = (
        "vehicle_id", "vehicle_class", "lane", "position_m", "speed_mps", "accel_mps2",
        "length_m", "platoon_id", "role", "fuel_rate_lps",
    )  # fmt: skip
    distributed = [m for _, _, m, _ in messages(lockstep, "/world/state")]
    embedded_states = [m for _, _, m, _ in messages(local, "/world/state")]
    assert len(distributed) == len(embedded_states) > 900
    lanes, roles = set(), set()
    for a, b in zip(embedded_states, distributed, strict=True):
        assert (a.step, a.collisions, a.header.stamp.sec, a.header.stamp.nanosec) == (
            b.step,
            b.collisions,
            b.header.stamp.sec,
            b.header.stamp.nanosec,
        )
        for name in fields:
            assert np.array_equal(getattr(a, name), getattr(b, name)), (a.step, name)
        lanes.update(int(v) for v in b.lane)
        roles.update(int(v) for v in b.role)
    assert -1 in lanes and {0, 1, 2} <= lanes  # the ramp and all three lanes were used
    assert 2 in roles  # platoons formed
    ours, theirs = (json.loads((r / "summary.json").read_text()) for r in (lockstep, local))
    assert ours["collisions"] == 0 and ours["takeovers"] == []
    assert ours["vehicles"] == theirs["vehicles"] > 20
    assert ours["lane_changes"] == theirs["lane_changes"] > 0
    for group in ("all", "cav", "non_cav"):
        for key, value in theirs["moe"][group].items():
            assert ours["moe"][group][key] == pytest.approx(value, rel=1e-12, abs=1e-12)


def test_corridor_recording_replays_and_renders(corridor_runs: tuple[Path, Path]) -> None:
    """Beacons carry the lane; the world's sensing tells a ramp CAV its lane; render draws it."""
    lockstep, _ = corridor_runs
    beacon_lanes = {
        int(m.lane) for t, _, m, _ in messages(lockstep, "/vehicle_") if t.endswith("/beacon")
    }
    assert -1 in beacon_lanes and 2 in beacon_lanes
    walls = [
        m
        for _, _, m, _ in messages(lockstep, "/vehicle_")
        if hasattr(m, "own_lane") and m.valid and m.ahead_id == 0
    ]
    assert walls and all(m.own_lane < 0 for m in walls)  # the acceleration lane's end
    proc = platoon(["render", str(lockstep)])
    assert (lockstep / "run.rrd").stat().st_size > 10_000, proc.stdout


@pytest.mark.slow
def test_study_sample_check_agrees(tmp_path: Path) -> None:
    """`platoon study check`: a study's samples give the same measures distributed."""
    scenario = tiny_corridor(tmp_path)
    report = tmp_path / "check.json"
    proc = platoon(
        ["study", "check", "--scenario", str(scenario), "--samples", "E:1", "none:2",
         "--cavs-per-process", "7", "--json", str(report)],
        timeout_s=600,
    )  # fmt: skip
    rows = json.loads(report.read_text())
    assert [r["agree"] for r in rows] == [True, True], proc.stdout
    for row in rows:
        for pair in row["measures"].values():
            assert pair["distributed"] == pytest.approx(pair["embedded"], rel=1e-9)
