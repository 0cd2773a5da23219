"""The distributed protocol without ROS: world + coordinator + one agent per CAV, in lockstep,
must reproduce the embedded engine bit for bit (the nodes only add transport)."""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np

from platoon.agents.cav import CavAgent
from platoon.agents.coordinator import Coordinator
from platoon.agents.world import finish, sensings, snapshot
from platoon.behaviour.degradation import Degradation
from platoon.comms import Channel, Radar
from platoon.engine import (
    Demand,
    Incident,
    ReportedState,
    SimConfig,
    Simulation,
    V2x,
    single_lane,
)
from platoon.scenario import load
from platoon.types import Beacon, VehicleClass


def run_protocol(config: SimConfig) -> Simulation:
    """World + coordinator + one agent per CAV in lockstep, as the nodes run them (no ROS)."""
    sim = Simulation(config)
    coordinator = Coordinator.for_config(config)
    agents: dict[int, CavAgent] = {}
    recent: deque[Beacon] = deque(maxlen=2000)
    while not sim.done:
        view = sim.begin_step()
        snap = snapshot(sim)
        snap.stamp_s = round(snap.stamp_s * 1e9) / 1e9  # as it travels: integer nanoseconds
        commands, _ = coordinator.decide(snap)
        for vid in snap.vehicle_id[snap.vehicle_class == VehicleClass.CAV].tolist():
            if vid not in agents:
                model = config.model_of(vid, VehicleClass.CAV)
                agents[vid] = CavAgent.create(vid, model, config.v2x, config.seed)
                for beacon in recent:  # as a new subscription's transient-local history
                    agents[vid].receive(beacon)
        for command in commands:
            agents[command.vehicle_id].apply(command)
        reported, beacons = {}, []
        for sensing in sensings(sim, view, coordinator.command_seq):
            agent = agents[sensing.vehicle_id]
            assert agent.ready_for(sensing)
            beacon = agent.step(sensing)
            assert beacon.lane == sensing.own_lane
            beacons.append(beacon)
            reported[sensing.vehicle_id] = ReportedState(
                beacon.position_m,
                beacon.speed_mps,
                beacon.accel_mps2,
                beacon.role,
                beacon.platoon_id,
                beacon.link_mode,
            )
        finish(sim, view, reported)
        for beacon in beacons:  # V2V: every CAV hears every beacon; its channel decides
            for agent in agents.values():
                agent.receive(beacon)
        recent.extend(beacons)
    return sim


def test_protocol_reproduces_the_embedded_engine_exactly() -> None:
    config = single_lane(
        duration_s=240.0,
        road_length_m=1500.0,
        record_trajectories=True,
        demand=Demand(flow_vph=2200.0, cav_share=0.6),
        incidents=(Incident(80.0, 15.0, 10.0 / 3.6, 900.0),),
    )
    embedded = Simulation(config).run()
    distributed = run_protocol(config).result()
    a, b = embedded.trajectories, distributed.trajectories
    assert a.size > 10_000 and a.size == b.size
    for name in ("vehicle_id", "role", "platoon_id"):
        assert np.array_equal(a[name], b[name]), name
    for name in ("position_m", "speed_mps", "accel_mps2", "fuel_rate_lps"):
        assert np.array_equal(a[name], b[name]), name
    assert embedded.trips.size > 0 and embedded.trips.tobytes() == distributed.trips.tobytes()
    assert np.any(a["role"] == 2)  # platoons did form


def test_protocol_reproduces_the_corridor_engine_exactly() -> None:
    """Lanes, ramps, MOBIL, exits, per-link platoons on two lanes: the same trips bit for bit."""
    base = load("scenarios/corridor_small.yaml")
    config = replace(base, duration_s=150.0, demand_until_s=60.0, record_trajectories=True)
    embedded = Simulation(config).run()
    distributed = run_protocol(config).result()
    a, b = embedded.trajectories, distributed.trajectories
    assert a.size > 10_000 and a.size == b.size
    for name in a.dtype.names or ():
        assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind == "f"), name
    assert embedded.trips.size > 0 and embedded.trips.tobytes() == distributed.trips.tobytes()
    assert embedded.lane_changes == distributed.lane_changes > 0
    assert np.any(a["role"] == 2) and np.any(a["lane"] < 0)  # platoons, and ramp vehicles
    assert distributed.collisions == 0


def test_protocol_with_a_lossy_late_channel_reproduces_the_engine() -> None:
    """Loss, bursts, a low rate, latency, jitter and radar noise: the CAV agents draw what the
    engine draws, degrade and recover at the same steps, and move bit for bit the same."""
    config = single_lane(
        duration_s=150.0,
        road_length_m=1500.0,
        record_trajectories=True,
        demand=Demand(flow_vph=2400.0, cav_share=0.8),
        v2x=V2x(
            Channel(rate_hz=5.0, latency_s=0.1, jitter_s=0.2, loss=0.3, burst_enter=0.05),
            Radar(gap_noise_m=0.5, speed_noise_mps=0.2),
            Degradation(fresh_s=0.5, recover_s=1.0),
        ),
    )
    engine = Simulation(config)
    embedded = engine.run()
    world = run_protocol(config)
    distributed = world.result()
    a, b = embedded.trajectories, distributed.trajectories
    assert a.size > 5_000 and a.tobytes() == b.tobytes()
    assert embedded.trips.tobytes() == distributed.trips.tobytes()
    assert engine.link_changes == world.link_changes
    kinds = engine.degradations()
    assert kinds.get("radar", 0) > 3 and kinds.get("cooperative", 0) > 3  # it did degrade
    books = engine.v2x_summary()["v2v"]
    assert isinstance(books, dict) and 0 < books["dropped"] < books["sent"]
    assert embedded.collisions == 0


def test_world_referees_reported_states() -> None:
    """A CAV reporting a state its own bounds cannot reach (eqs 5, 6) is caught."""
    from platoon.agents.world import implausible
    from platoon.model.params import Model

    model = Model()
    x, v = 100.0, 20.0
    assert implausible(x, v, x + v * 0.1, v, model) is None  # cruising
    assert implausible(x, v, x + v * 0.1 - 0.025, v - 0.5, model) is None  # braking at 5 m/s2
    assert "speed" in (implausible(x, v, x + 2.0, v - 1.0, model) or "")  # brakes at 10 m/s2
    assert "moved" in (implausible(x, v, x + 5.0, v, model) or "")  # teleports
    assert "moved" in (implausible(x, v, x - 0.5, v, model) or "")  # reverses
