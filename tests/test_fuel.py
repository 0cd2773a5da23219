"""VT-CPFM fuel (eqs 15-17 corrected), the drag fit's anchors (models.md s4) and delay (eq 18)."""

from __future__ import annotations

import numpy as np
import printed_forms as printed
import pytest

from platoon.model.fuel import (
    delay_increment_s,
    engine_power_kw,
    follower_drag_ratio,
    fuel_rate_lps,
    platoon_drag_ratio,
    rear_drag_ratio,
)
from platoon.model.params import Fuel, Road, Vehicle, kmh

CAR, ROAD, FUEL = Vehicle(), Road(), Fuel()


def test_steady_100_kmh_burns_6_1_l_per_100_km() -> None:
    """VT-CPFM-1 with the calibrated set A (models.md s3); the paper prints a '+ alpha3 v' term
    without a value, which VT-CPFM-1 does not have, so `fuel_rate_lps` takes power only."""
    power = engine_power_kw(kmh(100), 0.0, CAR, ROAD)
    litres_per_100_km = fuel_rate_lps(power, FUEL) * (100_000 / kmh(100))
    assert litres_per_100_km == pytest.approx(6.1, rel=0.05)


def test_engine_power_is_kilowatts_at_the_engine() -> None:
    # F_e = R_r 201.5 + R_a 293.9 = 495.4 N; P = F v / (1000 eta) = 495.4 * 27.78 / 920 = 14.96 kW.
    assert engine_power_kw(kmh(100), 0.0, CAR, ROAD) == pytest.approx(14.96, abs=0.01)
    # The printed P = F_e v is in W: a thousand times more "kW" than the engine has.
    assert printed.engine_power_printed(kmh(100), CAR, ROAD) > 50 * CAR.power_kw


def test_idle_and_negative_power_burn_alpha0() -> None:
    assert fuel_rate_lps(engine_power_kw(0.0, 0.0, CAR, ROAD), FUEL) == FUEL.alpha0_lps
    braking = engine_power_kw(kmh(60), -3.0, CAR, ROAD)
    assert braking < 0
    assert fuel_rate_lps(braking, FUEL) == FUEL.alpha0_lps


def test_drag_fit_anchors() -> None:
    length = CAR.length_m
    # Table of models.md s4 at d/L = 0.5, 1, 2, 10.
    assert follower_drag_ratio(np.array([0.5, 1, 2, 10]) * length, length) == pytest.approx(
        [0.64, 0.78, 0.87, 0.96], abs=0.005
    )
    assert rear_drag_ratio(np.array([0.5, 1, 2]) * length, length) == pytest.approx(
        [0.80, 0.97, 1.00], abs=0.005
    )
    # Zabat et al.: four cars at 0.5 L average a C_d ratio of 0.62.
    gap = 0.5 * length
    has_front = np.array([False, True, True, True])
    has_rear = np.array([True, True, True, False])
    ratios = platoon_drag_ratio(np.full(4, gap), has_front, np.full(4, gap), has_rear, length)
    assert ratios.mean() == pytest.approx(0.62, abs=0.01)


def test_drag_reduction_saves_a_few_percent_for_a_follower_at_100_kmh() -> None:
    """models.md s4: a follower at h = 0.5 s and 100 km/h saves 5.2 % with set A."""
    gap = ROAD.jam_spacing_m - CAR.length_m + 0.5 * kmh(100)
    ratio = follower_drag_ratio(gap, CAR.length_m)
    alone = fuel_rate_lps(engine_power_kw(kmh(100), 0.0, CAR, ROAD), FUEL)
    behind = fuel_rate_lps(engine_power_kw(kmh(100), 0.0, CAR, ROAD, ratio), FUEL)
    assert 1 - behind / alone == pytest.approx(0.052, abs=0.003)


def test_delay_is_zero_at_free_speed_and_dt_when_stopped() -> None:
    assert delay_increment_s(ROAD.free_speed_mps, ROAD.free_speed_mps, 0.1) == 0.0
    assert delay_increment_s(0.0, ROAD.free_speed_mps, 0.1) == pytest.approx(0.1)


def test_the_world_state_carries_each_vehicle_s_fuel_rate_of_the_last_step() -> None:
    """/world/state's `fuel_rate_lps` is eq 17 at the step that led to the state: the speed at
    its start and the acceleration over it (the snapshot's own), from the model's functions."""
    from platoon.agents.world import snapshot
    from platoon.engine import Simulation
    from platoon.engine.config import Demand, single_lane

    sim = Simulation(single_lane(duration_s=60.0, demand=Demand(flow_vph=1800.0, cav_share=0.5)))
    speed_before: dict[int, float] = {}
    checked = 0
    while not sim.done:
        snap = snapshot(sim)
        for vid, rate, accel in zip(
            snap.vehicle_id.tolist(),
            snap.fuel_rate_lps.tolist(),
            snap.accel_mps2.tolist(),
            strict=True,
        ):
            if vid in speed_before:
                power = engine_power_kw(speed_before[vid], accel, CAR, ROAD)
                assert rate == pytest.approx(float(fuel_rate_lps(power, FUEL)), rel=1e-9)
                checked += 1
        speed_before = dict(zip(snap.vehicle_id.tolist(), snap.speed_mps.tolist(), strict=True))
        sim.step()
    assert checked > 1000
