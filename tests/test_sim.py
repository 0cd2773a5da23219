"""The embedded engine: no collision in random mixed traffic, seeded determinism, bookkeeping."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from platoon.engine import Demand, Incident, Simulation, single_lane
from platoon.model.params import Controller, Model, Platooning
from platoon.types import VehicleClass


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31),
    cav_share=st.floats(0.0, 1.0),
    flow_vph=st.floats(600.0, 3200.0),
    time_gap_s=st.floats(0.3, 1.5),
    gain_per_s=st.floats(0.05, 2.0),
    max_size=st.integers(1, 30),
    incidents=st.lists(
        st.tuples(
            st.floats(0.0, 150.0),
            st.floats(1.0, 40.0),
            st.floats(0.0, 20.0),
            st.floats(0.0, 1500.0),
        ),
        max_size=3,
    ),
)
def test_random_mixed_traffic_never_collides(
    seed: int,
    cav_share: float,
    flow_vph: float,
    time_gap_s: float,
    gain_per_s: float,
    max_size: int,
    incidents: list[tuple[float, float, float, float]],
) -> None:
    model = Model(
        controller=Controller(time_gap_s=time_gap_s, gain_per_s=gain_per_s),
        platooning=Platooning(max_size=max_size),
    )
    config = single_lane(
        model=model,
        road_length_m=1500.0,
        duration_s=200.0,
        seed=seed,
        demand=Demand(flow_vph=flow_vph, cav_share=cav_share),
        incidents=tuple(Incident(*i) for i in incidents),
    )
    result = Simulation(config).run()
    assert result.collisions == 0
    assert result.min_gap_m > 0.0


def test_same_seed_same_run_and_other_seed_other_run() -> None:
    config = single_lane(duration_s=200.0, record_trajectories=True)
    a, b = Simulation(config).run(), Simulation(config).run()
    assert a.trajectories.size > 1000
    assert a.trajectories.tobytes() == b.trajectories.tobytes()
    c = Simulation(single_lane(duration_s=200.0, record_trajectories=True, seed=2)).run()
    assert c.trajectories.tobytes() != a.trajectories.tobytes()


def test_every_arrival_is_accounted_for() -> None:
    config = single_lane(duration_s=400.0, road_length_m=2000.0, demand=Demand(flow_vph=2000.0))
    sim = Simulation(config)
    result = sim.run()
    assert result.arrived == sim.arrivals.time_s.size > 180  # every planned arrival came
    assert result.trips.size + result.on_road_at_end + result.queued_at_end == result.arrived
    assert np.all(result.trips["travel_time_s"] > 0)
    # 2 km takes at least 2000 m / (1.07 v_f) = 67.3 s (joiners may catch up 7 % above v_f);
    # eq 18's delay is travel time minus the free-flow time 2000 m / v_f = 72 s (to a step or so).
    fastest_mps = config.model.platooning.catchup_speed_factor * config.model.road.free_speed_mps
    assert np.all(result.trips["travel_time_s"] >= 2000.0 / fastest_mps - 0.2)
    free_flow_s = result.trips["travel_time_s"] - result.trips["delay_s"]
    assert np.allclose(free_flow_s, 2000.0 / config.model.road.free_speed_mps, atol=1.0)


def test_market_penetration_is_honoured() -> None:
    config = single_lane(duration_s=1800.0, road_length_m=500.0, demand=Demand(2400.0, 0.3))
    trips = Simulation(config).run().trips
    share = np.mean(trips["vehicle_class"] == VehicleClass.CAV)
    assert abs(share - 0.3) < 0.05


def test_platoons_form_and_respect_the_size_limit() -> None:
    model = Model(platooning=Platooning(max_size=4))
    config = single_lane(
        model=model,
        duration_s=300.0,
        record_trajectories=True,
        demand=Demand(flow_vph=2400.0, cav_share=1.0),
        incidents=(Incident(60.0, 20.0, 0.0, 1000.0),),
    )
    traj = Simulation(config).run().trajectories
    members = traj[traj["platoon_id"] > 0]
    keys, counts = np.unique(members[["time_s", "platoon_id"]], return_counts=True)
    assert counts.max() == 4  # platoons fill up to the limit, never beyond
    assert np.any(traj["role"] == 2)  # followers exist
