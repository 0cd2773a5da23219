"""Eqs 9 and 11-14: the corrected controller's spacing error decays as e0 exp(-lambda t), and every
command respects the bounds; section 6's reading of eq 10 for followers holds h_des at speed."""

from __future__ import annotations

import math

import numpy as np
import printed_forms as printed
import pytest

from platoon.behaviour.controller import CONTROLLERS, TimeGapController, spacing_error_m
from platoon.behaviour.planner import MotionPlanner, integrate
from platoon.model.dynamics import max_accel_mps2, throttle_accel_mps2
from platoon.model.params import (
    Controller,
    FollowerSteadyState,
    Model,
    Platooning,
    Road,
    Vehicle,
    kmh,
)

ROAD = Road()


def follow(model: Model, e0_m: float, lead_speed_mps: float, seconds: float) -> np.ndarray:
    """One controlled follower behind a leader at constant speed; returns e(t) per step."""
    h = model.controller.time_gap_s
    planner = MotionPlanner(model)
    v = np.array([lead_speed_mps])
    x = np.array([0.0])
    lead_x = ROAD.jam_spacing_m + h * lead_speed_mps + e0_m
    errors = []
    for k in range(round(seconds / model.step_s)):
        spacing = lead_x + lead_speed_mps * k * model.step_s - x
        errors.append(float(spacing_error_m(spacing, v, ROAD.jam_spacing_m, h)[0]))
        plan = planner.accel(
            v,
            spacing,
            np.array([lead_speed_mps]),
            np.zeros(1),
            np.array([True]),
            np.array([ROAD.free_speed_mps]),
        )
        x, v, _ = integrate(x, v, plan.accel_mps2, model.step_s)
    return np.array(errors)


@pytest.mark.parametrize("gain_per_s", [0.2, 0.5, 1.0])
@pytest.mark.parametrize("e0_m", [0.5, -0.5])
def test_spacing_error_decays_exponentially(gain_per_s: float, e0_m: float) -> None:
    model = Model(controller=Controller(time_gap_s=0.6, gain_per_s=gain_per_s), step_s=0.01)
    e = follow(model, e0_m, 20.0, 8.0)
    t = np.arange(e.size) * model.step_s
    expected = e0_m * np.exp(-gain_per_s * t)
    assert np.max(np.abs(e - expected)) < 0.02 * abs(e0_m)


def test_printed_sign_makes_the_error_grow() -> None:
    """Eq 13 as printed, integrated exactly like the corrected law: e grows as exp(+lambda t)."""
    h, lam, dt = 0.6, 0.5, 0.01
    v, x, lead_speed = 20.0, 0.0, 20.0
    lead_x = ROAD.jam_spacing_m + h * lead_speed + 0.5
    for k in range(int(4.0 / dt)):
        spacing = lead_x + lead_speed * k * dt - x
        a = printed.time_gap_accel_mps2(spacing, v, lead_speed, h, lam, ROAD.jam_spacing_m)
        x, v = x + v * dt + 0.5 * a * dt * dt, v + a * dt
    e = lead_x + lead_speed * 4.0 - x - ROAD.jam_spacing_m - h * v
    assert e == pytest.approx(0.5 * math.exp(lam * 4.0), rel=0.05)


def test_corrected_law_is_eq_14_expanded() -> None:
    ctrl = Controller(time_gap_s=0.6, gain_per_s=0.4)
    s, v, vl = 30.0, 22.0, 24.0
    eq14 = (
        ctrl.gain_per_s * (s - ROAD.jam_spacing_m)
        + vl
        - (1 + ctrl.gain_per_s * ctrl.time_gap_s) * v
    ) / ctrl.time_gap_s
    law = TimeGapController(ctrl.time_gap_s, ctrl.gain_per_s, ROAD.jam_spacing_m)
    a = law.accel_mps2(np.array([s]), np.array([v]), np.array([vl]), np.zeros(1))
    assert a[0] == pytest.approx(eq14)
    # the scenario's default law is this one, with the model's parameters
    model = Model(controller=ctrl)
    assert CONTROLLERS[model.controller.law](model) == law


def test_commands_respect_the_bounds() -> None:
    model = Model()
    planner = MotionPlanner(model)
    rng = np.random.default_rng(3)
    n = 5000
    v = rng.uniform(0, ROAD.free_speed_mps, n)
    spacing = rng.uniform(ROAD.jam_spacing_m, 300.0, n)
    plan = planner.accel(
        v,
        spacing,
        rng.uniform(0, ROAD.free_speed_mps, n),
        rng.uniform(-5, 3, n),
        rng.random(n) < 0.5,
        np.full(n, 1.07 * ROAD.free_speed_mps),
    )
    assert np.all(plan.accel_mps2 <= throttle_accel_mps2(v, model.vehicle, ROAD) + 1e-12)
    assert np.all(plan.accel_mps2 >= planner.min_accel_mps2 - 1e-12)


@pytest.mark.parametrize(
    ("throttle", "expected_mps2"),
    [
        # a(gamma) at 100 km/h by hand: F = 3600 eta P / v_kmh = 3600 0.92 151 / 100 = 5001.1 N
        # (below the friction cap 5277.8 N), R = 495.4 N: (0.6 F - R) / m = 1.676 m/s^2 ...
        (0.6, (0.6 * 5001.12 - 495.4) / 1495.0),
        # ... and eq 5's a_max at gamma = 1, the paper's printed bound: 3.014 m/s^2.
        (1.0, 3.014),
    ],
)
def test_huge_spacing_errors_saturate_at_the_throttle_bound(
    throttle: float, expected_mps2: float
) -> None:
    model = Model(vehicle=Vehicle(throttle=throttle))
    far = MotionPlanner(model).accel(
        np.array([kmh(100)]),
        np.array([500.0]),
        np.array([kmh(100)]),
        np.zeros(1),
        np.array([True]),
        np.array([1.07 * ROAD.free_speed_mps]),
    )
    assert far.accel_mps2[0] == pytest.approx(expected_mps2, abs=2e-3)
    assert far.accel_mps2[0] <= max_accel_mps2(kmh(100), model.vehicle, ROAD) + 1e-12


def platoon_cruise(
    mode: FollowerSteadyState, e0_m: float, seconds: float = 120.0
) -> tuple[float, float]:
    """A controlled follower starting e0 off its desired spacing, leader at 100 km/h.

    Returns the follower's final spacing error and speed."""
    model = Model(platooning=Platooning(follower_steady_state=mode))
    planner = MotionPlanner(model)
    vl = ROAD.free_speed_mps
    x, v = np.array([0.0]), np.array([vl])
    lead_x = ROAD.jam_spacing_m + 0.6 * vl + e0_m
    for k in range(round(seconds / model.step_s)):
        spacing = lead_x + vl * k * model.step_s - x
        plan = planner.accel(
            v,
            spacing,
            np.array([vl]),
            np.zeros(1),
            np.array([True]),
            np.array([ROAD.free_speed_mps]),
        )
        x, v, _ = integrate(x, v, plan.accel_mps2, model.step_s)
    spacing = lead_x + vl * seconds - x
    return float(spacing_error_m(spacing, v, ROAD.jam_spacing_m, 0.6)[0]), float(v[0])


def test_followers_hold_h_des_at_the_speed_limit_by_default() -> None:
    error, speed = platoon_cruise(FollowerSteadyState.OFF, e0_m=-5.0)
    assert abs(error) < 0.01
    assert speed == pytest.approx(ROAD.free_speed_mps, rel=1e-4)


@pytest.mark.parametrize("mode", [FollowerSteadyState.PLATOON_QC, FollowerSteadyState.ROAD_QC])
def test_steady_state_term_holds_followers_back(mode: FollowerSteadyState) -> None:
    """With the steady-state term the follower cannot hold 0.6 s behind a leader at v_f: the Van
    Aerde spacing grows without bound as v -> v_f, so it falls back (models.md s6)."""
    error, speed = platoon_cruise(mode, e0_m=0.0)
    assert error > 20.0  # it has dropped far behind its 0.6 s slot
    assert speed < ROAD.free_speed_mps
