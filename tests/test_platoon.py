"""Whole platoons: a leader braking at its limit from 100 km/h; string stability (models.md s5)."""

from __future__ import annotations

import numpy as np
import pytest

from platoon.behaviour.planner import MotionPlanner, integrate
from platoon.engine import Demand, Incident, SimConfig, Simulation, single_lane
from platoon.model.params import Model, Road, Vehicle, kmh
from platoon.types import Role, VehicleClass

ROAD = Road()


def platoon_at_equilibrium(n: int, speed_mps: float, config: SimConfig) -> Simulation:
    sim = Simulation(config)
    spacing = ROAD.jam_spacing_m + config.model.controller.time_gap_s * speed_mps
    for i in range(n):
        sim.add_vehicle(5000.0 - i * spacing, speed_mps, VehicleClass.CAV)
    return sim


def test_leader_braking_at_its_limit_from_100_kmh_is_survived() -> None:
    """The leader brakes to a stop as hard as it can (a_min) and stays stopped; nobody collides."""
    config = single_lane(
        road_length_m=1e5,
        duration_s=40.0,
        demand=Demand(flow_vph=0.0),
        # At 5 s the leader is at 5138.9 m and the second car at 5116.7 m.
        incidents=(Incident(start_s=5.0, duration_s=60.0, speed_mps=0.0, position_m=5120.0),),
        record_trajectories=True,
    )
    sim = platoon_at_equilibrium(10, kmh(100), config)
    result = sim.run()
    traj = result.trajectories
    formed = traj[(traj["time_s"] == 4.0)]
    assert np.count_nonzero(formed["role"] == Role.FOLLOWER) == 9  # it is one platoon
    leader = traj[traj["vehicle_id"] == 1]
    braking = leader[(leader["time_s"] >= 5.0) & (leader["speed_mps"] > 0.5)]["accel_mps2"]
    assert braking.max() == pytest.approx(sim.planner.min_accel_mps2)  # at its limit
    assert result.collisions == 0
    assert result.min_gap_m > 0.0
    gaps = traj["gap_m"][np.isfinite(traj["gap_m"])]
    assert gaps.min() > 0.0
    assert np.all(traj[traj["time_s"] == traj["time_s"].max()]["speed_mps"] < 0.01)  # all stopped


def sinusoid_amplitudes(
    n: int, step_s: float, seconds: float = 120.0
) -> tuple[np.ndarray, np.ndarray]:
    """Leader speed 70 km/h +- 10 km/h at 0.2 Hz; steady amplitudes of each follower's spacing
    error and of every vehicle's speed (leader first). The analysis is of the unsaturated law:
    the leader's 3.5 m/s^2 peaks exceed a typical driver's a(gamma), so full throttle here."""
    model = Model(step_s=step_s, vehicle=Vehicle(throttle=1.0))
    planner = MotionPlanner(model)
    dt, h = model.step_s, model.controller.time_gap_s
    v0, dv, omega = kmh(70), kmh(10), 2 * np.pi * 0.2
    v = np.full(n + 1, v0)
    x = -np.arange(n + 1) * (ROAD.jam_spacing_m + h * v0)
    a = np.zeros(n + 1)
    errors, speeds = [], []
    steps = round(seconds / dt)
    for k in range(steps):
        t = k * dt
        spacing, ahead_v, ahead_a = x[:-1] - x[1:], v[:-1], a[:-1]
        plan = planner.accel(
            v[1:], spacing, ahead_v, ahead_a, np.ones(n, bool), np.full(n, ROAD.free_speed_mps)
        )
        errors.append(plan.spacing_error_m)
        lead_a = dv * omega * np.cos(omega * (t + dt / 2))  # exact mean over the step
        x_f, v_f, a_f = integrate(x[1:], v[1:], plan.accel_mps2, dt)
        x[0] += v[0] * dt + 0.5 * lead_a * dt * dt
        v[0] = v0 + dv * np.sin(omega * (t + dt))
        a[0] = lead_a
        x[1:], v[1:], a[1:] = x_f, v_f, a_f
        speeds.append(v.copy())
    e = np.array(errors)[steps // 2 :]  # after the start-up transient
    s = np.array(speeds)[steps // 2 :]
    return (e.max(axis=0) - e.min(axis=0)) / 2, (s.max(axis=0) - s.min(axis=0)) / 2


def test_spacing_error_amplitude_does_not_grow_along_the_platoon() -> None:
    error_amplitude, speed_amplitude = sinusoid_amplitudes(10, step_s=0.1)
    assert error_amplitude[0] > 0.01  # the disturbance is felt (ideally e' = -lambda e exactly)
    assert np.all(np.diff(error_amplitude) <= 0.0)
    assert np.all(speed_amplitude[1:] / speed_amplitude[:-1] < 0.85)


def test_speed_amplitude_ratio_is_the_analytic_one() -> None:
    """|V_n / V_{n-1}| = 1 / |1 + j omega h| = 0.798 at 0.2 Hz, h = 0.6 s (models.md s5), which
    the 0.1 s explicit step approximates (0.83) and a 0.01 s step reaches."""
    _, speed_amplitude = sinusoid_amplitudes(10, step_s=0.01)
    expected = 1 / abs(1 + 1j * 2 * np.pi * 0.2 * 0.6)
    ratio = speed_amplitude[1:] / speed_amplitude[:-1]
    assert ratio == pytest.approx(np.full(10, expected), abs=0.005)
