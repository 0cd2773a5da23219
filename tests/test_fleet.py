"""Heterogeneous fleets: one source of truth for each vehicle's parameters (`SimConfig.model_of`),
used by the engine, the coordinator, the measures and the plots; a CAV node's own overrides
are announced and used by every part of the run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from platoon.engine import Demand, Fleet, Overrides, Simulation, single_lane
from platoon.model.params import Road
from platoon.types import Role, VehicleClass

ROAD = Road()


def steady_follower_gap_s(traj: np.ndarray, vehicle_id: int, since_s: float) -> np.ndarray:
    """(spacing - s_j) / v of one vehicle while it follows, after `since_s`: its time gap."""
    rows = traj[(traj["vehicle_id"] == vehicle_id) & (traj["time_s"] >= since_s)]
    rows = rows[rows["role"] == Role.FOLLOWER]
    assert rows.size > 100, "the vehicle never settled as a follower"
    spacing = rows["gap_m"] + 4.88  # front to front (every vehicle is 4.88 m long)
    return np.asarray((spacing - ROAD.jam_spacing_m) / rows["speed_mps"])


def test_a_vehicle_with_its_own_time_gap_holds_it_and_is_measured_against_it() -> None:
    """Five CAVs in one platoon at 0.6 s; vehicle 3 has its own 0.9 s in the fleet."""
    fleet = Fleet(by_vehicle={3: Overrides(time_gap_s=0.9)})
    config = single_lane(
        road_length_m=1e5,
        duration_s=120.0,
        demand=Demand(flow_vph=0.0),
        fleet=fleet,
        record_trajectories=True,
    )
    assert config.model_of(3, VehicleClass.CAV).controller.time_gap_s == 0.9
    assert config.model_of(2, VehicleClass.CAV).controller.time_gap_s == 0.6
    sim = Simulation(config)
    speed = 25.0
    for i in range(5):
        sim.add_vehicle(5000.0 - i * (ROAD.jam_spacing_m + 0.6 * speed), speed, VehicleClass.CAV)
    result = sim.run()
    traj = result.trajectories
    assert result.collisions == 0
    assert np.allclose(steady_follower_gap_s(traj, 3, 60.0), 0.9, atol=0.01)
    assert np.allclose(steady_follower_gap_s(traj, 2, 60.0), 0.6, atol=0.01)
    assert np.allclose(steady_follower_gap_s(traj, 4, 60.0), 0.6, atol=0.01)
    # the spacing error booked for vehicle 3 is eq 11 against its own 0.9 s: near zero
    rows = traj[(traj["vehicle_id"] == 3) & (traj["time_s"] >= 60.0)]
    assert np.nanmax(np.abs(rows["spacing_error_m"])) < 0.3


def test_per_class_mass_and_power_change_the_fuel_of_that_class_only() -> None:
    def run(fleet: Fleet) -> np.ndarray:
        config = single_lane(
            road_length_m=1500.0,
            duration_s=200.0,
            demand=Demand(flow_vph=1200.0, cav_share=0.5, until_s=60.0),
            fleet=fleet,
        )
        return Simulation(config).run().trips

    base = run(Fleet())
    heavy = run(Fleet(by_class={VehicleClass.HUMAN: Overrides(mass_kg=2500.0)}))
    human = base["vehicle_class"] == VehicleClass.HUMAN
    assert heavy.size == base.size and np.array_equal(base["vehicle_id"], heavy["vehicle_id"])
    assert np.all(heavy["fuel_l"][human] > base["fuel_l"][human])  # heavier: more fuel


@pytest.mark.ros
def test_a_cav_node_started_with_its_own_time_gap_announces_it_and_holds_it(
    tmp_path: Path,
) -> None:
    """`platoon cav --id 3 --ros-args -p time_gap_s:=0.8` in a 0.6 s scenario: it holds 0.8 s,
    and the recording's spacing error for it (render's) is measured against 0.8 s."""
    from runtime_helpers import ROOT, ros_env

    from platoon.engine import planned_cav_ids
    from platoon.scenario import load
    from tools.render import Frames, read_run, time_gap_per_row

    doc = {
        "seed": 1,
        "duration_s": 80,
        "road": {"length_m": 3000},
        "demand": {"flow_vph": 2400, "cav_share": 1.0, "arrivals": "uniform", "until_s": 6},
        "controller": {"time_gap_s": 0.6},
        # a slowdown packs the three CAVs into one platoon (a timed-out join is tried again)
        "platooning": {"join_retry_s": 6.5},
        "incidents": [{"start_s": 8, "duration_s": 12, "speed_kmh": 40, "position_m": 150}],
    }
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    ids = planned_cav_ids(load(scenario))
    assert 3 in ids
    run_dir = tmp_path / "run"
    env = ros_env()

    def start(*args: str) -> subprocess.Popen[str]:
        return subprocess.Popen(
            [sys.executable, "-m", "tools.cli", *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    others = [str(v) for v in ids if v != 3]
    procs = [
        start("record", "--out", str(run_dir)),
        start("coordinator", "--scenario", str(scenario)),
        start("cav", "--scenario", str(scenario), "--id", *others, "--exit-when-done"),
        start(
            "cav",
            "--scenario",
            str(scenario),
            "--id",
            "3",
            "--exit-when-done",
            "--ros-args",
            "-p",
            "time_gap_s:=0.8",
        ),
    ]
    world = start("world", "--scenario", str(scenario), "--recorded")
    try:
        out, _ = world.communicate(timeout=240)
        assert world.returncode == 0, out
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
    frames: Frames
    frames, _ = read_run(run_dir)
    h = time_gap_per_row(run_dir, frames, load(scenario))
    three = frames.vehicle_id == 3
    assert three.any() and np.all(h[three] == 0.8)
    assert np.all(h[frames.vehicle_id == 2] == 0.6)
    # it holds 0.8 s while it follows, late in the run
    late = three & (frames.role == Role.FOLLOWER) & (frames.step_of_row > 500)
    assert np.count_nonzero(late) > 100
    step = frames.step_of_row[late]
    ahead_rows = (frames.vehicle_id == 2)[None, :] & (frames.step_of_row[None, :] == step[:, None])
    lead_x = np.array([frames.position_m[r][0] for r in ahead_rows])
    spacing = lead_x - frames.position_m[late]
    gap_s = (spacing - ROAD.jam_spacing_m) / frames.speed_mps[late]
    assert np.allclose(gap_s, 0.8, atol=0.02)
