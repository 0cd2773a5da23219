"""Drivetrain lag and delay: the discrete model, the virtual vehicle the guard reasons about, the
string-stable time gap (against models.md s5's independently derived table), and no collision
with random lags, delays, emergency stops and cut-ins."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from platoon.behaviour.planner import FleetPlanner, integrate
from platoon.behaviour.stability import peak_gain, stabilised, stable_time_gap_s
from platoon.engine import (
    Demand,
    Fleet,
    Incident,
    Overrides,
    SimConfig,
    Simulation,
    single_lane,
)
from platoon.model.actuation import Actuation, realise, virtual_state
from platoon.model.params import Controller, Model, Platooning, Road, Vehicle
from platoon.road.corridor import Corridor, OdFlow, OffRamp, OnRamp
from platoon.types import Role, VehicleClass

ROAD = Road()
B = 5.0


def test_the_virtual_vehicle_is_driven_by_the_delayed_commands_alone() -> None:
    """w_{k+1} = w_k + u_{k-D} dt for any command sequence (module docstring), and v <= w."""
    rng = np.random.default_rng(3)
    act, dt = Actuation(0.37, 0.2), 0.1
    alpha, d, tau_d = act.alpha(dt), act.delay_steps(dt), act.time_constant_s(dt)
    assert d == 2 and alpha == pytest.approx(1 - np.exp(-dt / 0.37))
    u = rng.uniform(-B, 2.0, 200)
    a_prev, v = 0.0, 30.0
    w_prev = v + tau_d * (a_prev + B)
    for k in range(d, 200):
        a = float(realise(np.array([a_prev]), np.array([u[k - d]]), alpha)[0])
        v = v + a * dt  # no stop: start fast enough
        w = v + tau_d * (a + B)
        assert w == pytest.approx(w_prev + u[k - d] * dt, abs=1e-9)
        assert v <= w + 1e-12
        a_prev, w_prev = a, w


def test_virtual_state_runs_the_pipeline_by_the_step_scheme() -> None:
    w, adv = virtual_state(np.array([20.0]), np.array([1.0]), np.array([[2.0, -5.0]]), 0.5, B, 0.1)
    w0 = 20.0 + 0.5 * (1.0 + B)
    w1, w2 = w0 + 0.2, w0 + 0.2 - 0.5
    assert w[0] == pytest.approx(w2)
    assert adv[0] == pytest.approx(0.5 * (w0 + w1) * 0.1 + 0.5 * (w1 + w2) * 0.1)


@pytest.mark.parametrize(
    ("lag_s", "delay_s", "expected"),
    # models.md s5's numerical minimum h (its own derivation), lambda = 0.2, 0.5, 1.0, 2.0
    [
        (0.1, 0.1, (0.41, 0.42, 0.45, 0.50)),
        (0.1, 0.2, (0.63, 0.66, 0.73, 0.92)),
        (0.3, 0.1, (0.82, 0.85, 0.89, 1.00)),
        (0.5, 0.2, (1.46, 1.56, 1.74, 2.29)),
    ],
)
def test_the_stable_time_gap_matches_models_md(
    lag_s: float, delay_s: float, expected: tuple[float, ...]
) -> None:
    for gain, h_min in zip((0.2, 0.5, 1.0, 2.0), expected, strict=True):
        h = stable_time_gap_s(gain, Actuation(lag_s, delay_s), 0.01)
        assert h == pytest.approx(h_min, abs=0.015), gain


def test_lag_only_needs_twice_the_lag_and_the_ideal_vehicle_one_step() -> None:
    for tau in (0.1, 0.25, 0.5):  # h >= 2 tau (Swaroop/Rajamani), dt -> 0
        assert stable_time_gap_s(0.5, Actuation(tau), 0.01) == pytest.approx(2 * tau, abs=0.01)
    assert stable_time_gap_s(0.5, Actuation(), 0.1) == pytest.approx(0.1, abs=0.01)  # h >= dt
    assert peak_gain(0.6, 0.5, Actuation(0.5), 0.1) > 1.2  # the amplification


def test_a_string_unstable_gap_is_raised_and_says_why() -> None:
    model = Model(vehicle=Vehicle(actuator_lag_s=0.5))
    raised, why = stabilised(model)
    assert raised.controller.time_gap_s == pytest.approx(1.0, abs=0.01)
    assert why is not None and "0.60 s" in why and "lag 0.5 s" in why
    assert stabilised(Model())[1] is None  # the ideal vehicle keeps its gap
    ok = Model(vehicle=Vehicle(actuator_lag_s=0.1))
    assert stabilised(ok) == (ok, None)  # 0.6 s is stable with 0.1 s of lag


def brake_test(lag_s: float, lag_aware: bool, n: int = 10) -> float:
    """A platoon at h = 0.6 s and 25 m/s; the leader brakes at a_min to a stop. The smallest
    bumper gap; the guard told of the drivetrain or not."""
    model = Model(vehicle=Vehicle(actuator_lag_s=lag_s), controller=Controller(time_gap_s=0.6))
    planner = FleetPlanner([model])
    dt, group = model.step_s, np.zeros(n, np.int64)
    v = np.full(n, 25.0)
    x = -np.arange(n) * (ROAD.jam_spacing_m + 0.6 * 25.0)
    act, pending = np.zeros(n), np.zeros((n, 0))
    controlled = np.arange(n) > 0
    smallest = np.inf
    for _ in range(400):
        spacing = np.concatenate(([1e9], x[:-1] - x[1:]))
        ahead_v = np.concatenate(([v[0]], v[:-1]))
        ahead_a = np.concatenate(([0.0], act[:-1]))
        u = planner.accel(
            group,
            v,
            spacing,
            ahead_v,
            ahead_a,
            controlled,
            np.full(n, 40.0),
            np.concatenate(([0.0], np.full(n - 1, np.inf))),  # the leader stops
            act if lag_aware else None,
            pending if lag_aware else None,
        ).accel_mps2
        act = planner.actuate(group, u, act, pending)
        x, v, _ = integrate(x, v, act, dt)
        smallest = min(smallest, float(np.min(x[:-1] - 4.88 - x[1:])))
    return smallest


def test_a_guard_that_knows_the_drivetrain_prevents_the_collisions_of_one_that_does_not() -> None:
    assert brake_test(0.5, lag_aware=False) < 0.0  # the finding: collisions
    assert brake_test(0.5, lag_aware=True) > 0.0
    assert brake_test(0.0, lag_aware=True) > 0.0


RANDOM_TRAFFIC = given(
    seed=st.integers(0, 2**31),
    cav_share=st.floats(0.0, 1.0),
    flow_vph=st.floats(900.0, 3200.0),
    lags=st.tuples(st.floats(0.0, 0.6), st.floats(0.0, 0.6)),
    delays=st.tuples(st.sampled_from([0.0, 0.1, 0.2]), st.sampled_from([0.0, 0.1, 0.2])),
    stops=st.lists(
        st.tuples(st.floats(10.0, 120.0), st.floats(2.0, 30.0), st.floats(0.0, 1400.0)),
        max_size=3,
    ),
)


def random_traffic_never_collides(
    seed: int,
    cav_share: float,
    flow_vph: float,
    lags: tuple[float, float],
    delays: tuple[float, float],
    stops: list[tuple[float, float, float]],
) -> None:
    fleet = Fleet(
        by_class={
            VehicleClass.HUMAN: Overrides(actuator_lag_s=lags[0], actuator_delay_s=delays[0]),
            VehicleClass.CAV: Overrides(actuator_lag_s=lags[1], actuator_delay_s=delays[1]),
        }
    )
    config = single_lane(
        road_length_m=1200.0,
        duration_s=150.0,
        seed=seed,
        demand=Demand(flow_vph=flow_vph, cav_share=cav_share),
        incidents=tuple(Incident(t, d, 0.0, x) for t, d, x in stops),  # emergency stops
        fleet=fleet,
    )
    result = Simulation(config).run()
    assert result.collisions == 0
    assert result.min_gap_m > 0.0


test_random_traffic_with_random_drivetrains_never_collides = settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)(RANDOM_TRAFFIC(random_traffic_never_collides))
test_random_traffic_with_random_drivetrains_never_collides_at_length = pytest.mark.slow(
    settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])(
        RANDOM_TRAFFIC(random_traffic_never_collides)
    )
)

CUT_INS = given(
    seed=st.integers(0, 2**31),
    lag_s=st.floats(0.0, 0.6),
    delay_s=st.sampled_from([0.0, 0.1, 0.2]),
    ramp_vph=st.floats(200.0, 900.0),
)


def cut_ins_never_collide(seed: int, lag_s: float, delay_s: float, ramp_vph: float) -> None:
    corridor = Corridor(
        link_lengths_m=(400.0,) * 5,
        lanes=3,
        on_ramps=(OnRamp("on1", 1, 200.0),),
        off_ramps=(OffRamp("off2", 2),),
    )
    config = SimConfig(
        model=Model(vehicle=Vehicle(actuator_lag_s=lag_s, actuator_delay_s=delay_s)),
        corridor=corridor,
        od=(
            OdFlow("start", "end", 3600.0),
            OdFlow("start", "off2", 600.0),
            OdFlow("on1", "end", ramp_vph),
        ),
        demand_until_s=90.0,
        duration_s=150.0,
        seed=seed,
    )
    sim = Simulation(config)
    result = sim.run()
    assert result.collisions == 0
    assert result.min_gap_m > 0.0
    assert result.lane_changes > 0


test_cut_ins_and_merges_with_lagged_drivetrains_never_collide = settings(
    max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)(CUT_INS(cut_ins_never_collide))
test_cut_ins_and_merges_with_lagged_drivetrains_never_collide_at_length = pytest.mark.slow(
    settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])(
        CUT_INS(cut_ins_never_collide)
    )
)


#: CAVs whose join timed out try again after 6.5 s (an option; the paper's rule never does),
#: so that the slowdown packs them into platoons on this short road
RETRYING = Model(platooning=Platooning(join_retry_s=6.5))


def test_lockstep_agents_with_a_drivetrain_reproduce_the_engine() -> None:
    """The CAV agent runs the same drivetrain as the engine: the protocol run equals it."""
    from test_distributed_logic import run_protocol

    config = single_lane(
        model=RETRYING,
        road_length_m=1200.0,
        duration_s=150.0,
        demand=Demand(flow_vph=2200.0, cav_share=0.7),
        incidents=(Incident(60.0, 10.0, 0.0, 700.0),),
        fleet=Fleet(
            by_class={VehicleClass.CAV: Overrides(actuator_lag_s=0.3, actuator_delay_s=0.1)}
        ),
        record_trajectories=True,
    )
    embedded = Simulation(config).run()
    distributed = run_protocol(config).result()
    a, b = embedded.trajectories, distributed.trajectories
    assert a.size > 5_000 and a.size == b.size
    for name in ("position_m", "speed_mps", "accel_mps2"):
        assert np.array_equal(a[name], b[name]), name
    assert np.any(a["role"] == Role.FOLLOWER) and embedded.collisions == 0
