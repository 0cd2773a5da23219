"""The radio and the platform end to end (issue 9): lossy V2V in lockstep and real time, graceful
degradation, the watchdog under a stalled and a killed CAV process; nodes over DDS on loopback."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from runtime_helpers import ROOT, messages, platoon, ros_env, run_dir_of

from platoon.engine import Simulation, planned_cav_ids
from platoon.scenario import load
from platoon.types import EventKind

pytestmark = pytest.mark.ros

HIL = "scenarios/hil.yaml"


def events_of(run_dir: Path) -> list[tuple[EventKind, int]]:
    """(kind, vehicle) of every /world/events message, in order."""
    return [(EventKind(m.kind), m.vehicle_id) for _, _, m, _ in messages(run_dir, "/world/events")]


@pytest.fixture(scope="module")
def lossy_lockstep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs")
    args = ["run", HIL, "--mode", "lockstep", "--v2v-loss", "0.9", "--out", str(out)]
    return run_dir_of(platoon([*args, "--keys", str(hil_keys(out)), "--no-render"]).stdout)


def hil_keys(out: Path) -> Path:
    """One key directory for the HIL runs of this module (made once)."""
    keys = out.parent / "hil_keys"
    if not keys.exists():
        platoon(["keys", "--out", str(keys), "--scenario", HIL])
    return keys


def test_lockstep_with_90_percent_loss_degrades_safely_and_equals_embedded(
    lossy_lockstep: Path,
) -> None:
    """Each CAV draws its channel as the engine does: the world states equal the embedded run's
    bit for bit, the CAVs fall back to radar and recover (recorded), and nobody collides."""
    config = load(lossy_lockstep / "scenario.yaml")
    assert config.v2x.channel.loss == 0.9
    sim = Simulation(replace(config, record_trajectories=True))
    reference = sim.run()
    traj = reference.trajectories
    steps = 0
    for _, _, msg, _ in messages(lossy_lockstep, "/world/state"):
        rows = traj[np.isclose(traj["time_s"], msg.step * config.model.step_s, atol=1e-9, rtol=0)]
        assert list(msg.vehicle_id) == rows["vehicle_id"].tolist(), msg.step
        assert np.array_equal(np.asarray(msg.position_m), rows["position_m"]), msg.step
        steps += 1
    assert steps == reference.steps
    summary = json.loads((lossy_lockstep / "summary.json").read_text())
    assert summary["collisions"] == 0 and summary["takeovers"] == []
    assert summary["v2v"] == sim.v2x_summary()["v2v"]
    assert summary["degradations"] == sim.degradations()
    kinds = Counter(kind for kind, _ in events_of(lossy_lockstep))
    assert kinds[EventKind.RADAR] == summary["degradations"]["radar"] > 0
    assert kinds[EventKind.COOPERATIVE] > 0


def test_two_lossy_lockstep_runs_record_the_same_content(
    lossy_lockstep: Path, tmp_path: Path
) -> None:
    """With the same keys, a lockstep run signs the same bytes (RFC 6979, sim-time generation
    times): signatures and certificates included, the two recordings hold the same messages."""
    keys = hil_keys(lossy_lockstep.parent)
    args = ["run", HIL, "--mode", "lockstep", "--v2v-loss", "0.9", "--out", str(tmp_path)]
    again = run_dir_of(platoon([*args, "--keys", str(keys), "--no-render"]).stdout)

    def content(run: Path) -> set[tuple[str, bytes]]:
        """The distinct messages of the run's steps: a hello (seq 0, sent once before the
        run, whenever the node is up) and a transport's re-delivery are not the run's."""
        return {
            (topic, raw)
            for topic, _, msg, raw in messages(run, signed=True)
            if not (topic.endswith("/beacon") and msg.seq == 0)
        }

    first, second = content(lossy_lockstep), content(again)
    only = sorted({(topic, len(raw)) for topic, raw in first ^ second})  # say what differs
    assert len(first) > 3_000 and first == second, only[:20]
    beacons = [m for topic, _, m, _ in messages(again, "/vehicle_") if topic.endswith("/beacon")]
    assert beacons and all(any(m.signature.value) for m in beacons)  # every one signed


def test_real_time_with_half_the_beacons_lost_degrades_safely(tmp_path: Path) -> None:
    """Real-time CAV processes whose radios drop half the beacons and delay the rest by 0.1 s:
    radar-only control where V2V goes stale, recorded, and no collision when the front vehicle
    brakes to a stop, at the wall clock's pace."""
    args = ["run", HIL, "--mode", "realtime", "--v2v-loss", "0.5", "--v2v-delay-s", "0.1"]
    run_dir = run_dir_of(platoon([*args, "--out", str(tmp_path), "--no-render"]).stdout)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["collisions"] == 0 and summary["min_gap_m"] > 0.0
    assert summary["takeovers"] == []
    assert summary["real_time_factor"] == pytest.approx(1.0, abs=0.05)
    books = summary["v2v"]  # the CAV nodes' own radios
    assert books["sent"] == books["delivered"] + books["dropped"] > 500
    assert 0.4 < books["dropped"] / books["sent"] < 0.6
    assert summary["degradations"].get("radar", 0) > 0
    assert EventKind.RADAR in {kind for kind, _ in events_of(run_dir)}


def _run_and_signal(tmp_path: Path, target: int, act: str) -> Path:
    """`platoon run hil.yaml --mode realtime`; once `target`'s CAV process has driven a while,
    stop it for 2 s (act "stop") or kill it (act "kill"); the finished run's directory."""
    run = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "run", HIL, "--mode", "realtime"]
        + ["--out", str(tmp_path), "--no-render"],
        cwd=ROOT,
        env=ros_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        done, deadline = False, time.monotonic() + 90
        while not done and time.monotonic() < deadline:
            time.sleep(0.5)
            partial = next(tmp_path.glob(".*.partial"), None)
            log = None if partial is None else partial / "logs" / "world.log"
            if log is None or not log.exists() or "waiting up to" not in log.read_text():
                continue
            pattern = f"tools.cli cav --scenario {partial}/scenario.yaml --id {target} "
            found = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True)
            pids = [int(p) for p in found.stdout.split()]
            if not pids:
                continue
            time.sleep(12.0)  # the run starts once all are up; the platoon forms by then
            for pid in pids:
                if act == "stop":
                    subprocess.run(["kill", "-STOP", str(pid)], check=False)
                else:
                    subprocess.run(["kill", "-9", str(pid)], check=False)
            if act == "stop":
                time.sleep(2.0)
                for pid in pids:
                    subprocess.run(["kill", "-CONT", str(pid)], check=False)
            done = True
        assert done, f"vehicle {target}'s process never showed up"
        out, err = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.send_signal(signal.SIGKILL)
            run.wait()
    assert run.returncode == 0, out + err
    return run_dir_of(out)


def test_a_cav_process_stalled_for_2_s_gets_the_watchdog_and_hands_back(tmp_path: Path) -> None:
    """SIGSTOP of a CAV process (a GC pause, a loaded HIL computer): the platform's watchdog
    brakes the vehicle at once, its position never jumps, and once the process runs again it
    takes the vehicle back through a recorded hand-back; nobody collides."""
    target = planned_cav_ids(load(HIL))[2]  # a platoon member with CAVs behind it
    run_dir = _run_and_signal(tmp_path, target, "stop")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["collisions"] == 0 and summary["takeovers"] == []
    events = events_of(run_dir)
    assert (EventKind.FALLBACK, target) in events
    assert (EventKind.HANDBACK, target) in events
    assert events.index((EventKind.FALLBACK, target)) < events.index((EventKind.HANDBACK, target))
    positions = [
        float(np.asarray(m.position_m)[list(m.vehicle_id).index(target)])
        for _, _, m, _ in messages(run_dir, "/world/state")
        if target in list(m.vehicle_id)
    ]
    assert np.all(np.diff(positions) >= 0.0)  # never backwards: no snap back


@pytest.mark.slow  # a minute of real time; the lockstep kill is in the default run
def test_a_killed_cav_process_gets_the_watchdog_then_the_driver(tmp_path: Path) -> None:
    """A CAV process that dies: the watchdog brakes its vehicle at once (no blind
    extrapolation), and after the takeover time the driver takes over; nobody collides."""
    target = planned_cav_ids(load(HIL))[2]
    run_dir = _run_and_signal(tmp_path, target, "kill")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["collisions"] == 0
    events = events_of(run_dir)
    assert (EventKind.FALLBACK, target) in events
    assert summary["takeovers"] == [target]
    assert events.index((EventKind.FALLBACK, target)) < events.index((EventKind.TAKEOVER, target))


def test_beacons_on_the_wrong_topic_from_the_future_or_malformed_are_refused_and_counted(
    tmp_path: Path,
) -> None:
    """A rogue node on the run's domain publishes, on a CAV's beacon topic, beacons claiming
    another vehicle, one for step 2^64 - 1 (which used to make the world ignore the real ones),
    NaN positions and unsigned ones 30 m ahead: each is refused and counted (`v2v.rejected`),
    the run is the honest one."""
    import rclpy
    from platoon_msgs.msg import V2VBeacon  # type: ignore[attr-defined]
    from rclpy.node import Node

    from platoon.types import Beacon, Role
    from platoon_msgs_py.channels import BEACONS

    short = "scenarios/short.yaml"
    first, second = planned_cav_ids(load(short))[:2]
    env = ros_env()
    run = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "run", short, "--out", str(tmp_path), "--no-render"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        node = Node("rogue", context=context)
        pub = node.create_publisher(V2VBeacon, BEACONS.topic_for(first), BEACONS.profile())

        def forged(vehicle_id: int, step: int, x: float) -> Any:
            beacon = Beacon(vehicle_id, 0, 100.0, 20.0, 0.0, 4.88, 0, 0, Role.NONE, 5, 1.0, step)
            msg = BEACONS.to_msg(beacon)
            msg.position_m = x  # a NaN past the converter, as a rogue would send it
            return msg

        deadline = time.monotonic() + 25
        while time.monotonic() < deadline and run.poll() is None:
            pub.publish(forged(second, 3, 100.0))  # another vehicle on this topic
            pub.publish(forged(first, 2**64 - 1, 100.0))  # from the future
            pub.publish(forged(first, 3, float("nan")))  # malformed
            pub.publish(forged(first, 3, 130.0))  # well formed, unsigned: an outsider's
            time.sleep(0.05)
        out, err = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
        rclpy.shutdown(context=context)
    assert run.returncode == 0, out + err
    run_dir = run_dir_of(out)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["collisions"] == 0 and summary["takeovers"] == []
    rejected = summary["v2v"]["rejected"]
    assert rejected.get("wrong_topic", 0) > 10, rejected
    assert rejected.get("future_step", 0) > 10, rejected
    assert rejected.get("malformed", 0) > 10, rejected
    assert rejected.get("unsigned", 0) > 10, rejected
    honest = Simulation(replace(load(short), record_trajectories=True)).run().trajectories
    config = load(short)
    for _, _, msg, _ in messages(run_dir, "/world/state"):
        rows = honest[np.isclose(honest["time_s"], msg.step * config.model.step_s, atol=1e-9)]
        assert np.array_equal(np.asarray(msg.position_m), rows["position_m"]), msg.step
